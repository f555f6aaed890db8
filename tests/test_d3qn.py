"""D3QN baseline: dueling and double-Q target by hand, ring buffer wrap-around, masked greedy and
epsilon-greedy choices, config round trip, and the CLI end to end on the quick preset."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.agents.d3qn import (
    D3QNConfig,
    double_q_target,
    dueling,
    epsilon_greedy,
    masked_argmax,
    replay_add,
    replay_init,
    replay_sample,
)


def test_dueling_by_hand():
    v = jnp.array([1.0, -2.0])
    adv = jnp.array([[1.0, 2.0, 3.0], [0.0, 0.0, 3.0]])
    # mean(A) = 2 and 1: Q = V + A - mean(A)
    np.testing.assert_allclose(dueling(v, adv), [[0.0, 1.0, 2.0], [-3.0, -3.0, 0.0]])


def test_double_q_target_by_hand():
    # B = 2 transitions, U = 2 UAVs, A = 3 actions
    q_online = jnp.array([[[1.0, 5.0, 3.0], [4.0, 0.0, 2.0]],
                          [[0.0, 1.0, 2.0], [9.0, 8.0, 7.0]]])
    q_target = jnp.array([[[10.0, 20.0, 30.0], [40.0, 50.0, 60.0]],
                          [[-1.0, -2.0, -3.0], [7.0, 8.0, 9.0]]])
    avail = jnp.array([[[True, False, True], [True, True, True]],
                       [[True, True, True], [False, True, True]]])
    reward = jnp.array([1.0, 2.0])
    terminated = jnp.array([False, True])
    y = double_q_target(reward, terminated, q_online, q_target, avail, 0.5)
    # env 0: UAV 0 argmax over available {0, 2} of online (1, 3) -> a* = 2 (not the masked 1), target 30
    #        UAV 1 argmax online = 0 -> target 40; y = 1 + 0.5 * (30, 40)
    # env 1: terminated -> y = r for both UAVs
    np.testing.assert_allclose(y, [[16.0, 21.0], [2.0, 2.0]])
    # the target net's value at the online argmax, not the target's own max
    y_nt = double_q_target(reward, jnp.array([False, False]), q_online, q_target, avail, 1.0)
    np.testing.assert_allclose(y_nt[1], [2.0 - 3.0, 2.0 + 8.0])


def test_ring_buffer_wraps():
    buf = replay_init({"x": jnp.zeros(2), "i": jnp.zeros((), jnp.int32)}, capacity=5)
    assert buf.capacity == 5 and int(buf.size) == 0
    add = lambda b, lo, hi: replay_add(b, {"x": jnp.stack([jnp.arange(lo, hi)] * 2, -1).astype(jnp.float32),  # noqa: E731
                                          "i": jnp.arange(lo, hi, dtype=jnp.int32)})
    buf = add(buf, 0, 3)
    assert (int(buf.pos), int(buf.size)) == (3, 3)
    np.testing.assert_array_equal(buf.data["i"], [0, 1, 2, 0, 0])
    buf = add(buf, 3, 7)  # 3, 4 fill the end, 5, 6 overwrite slots 0, 1
    assert (int(buf.pos), int(buf.size)) == (2, 5)
    np.testing.assert_array_equal(buf.data["i"], [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(buf.data["x"][:, 1], [5, 6, 2, 3, 4])
    buf = jax.jit(add, static_argnums=(1, 2))(buf, 7, 12)  # a full lap under jit
    assert (int(buf.pos), int(buf.size)) == (2, 5)
    np.testing.assert_array_equal(buf.data["i"], [10, 11, 7, 8, 9])
    with pytest.raises(ValueError):
        add(buf, 0, 6)
    # sampling only from filled slots
    small = add(replay_init({"x": jnp.zeros(2), "i": jnp.zeros((), jnp.int32)}, 8), 0, 3)
    s = replay_sample(small, jax.random.PRNGKey(0), 200)
    assert set(np.asarray(s["i"]).tolist()) == {0, 1, 2}
    np.testing.assert_array_equal(s["x"][:, 0], s["i"])


def _masks(key, shape):
    m = jax.random.bernoulli(key, 0.5, shape)
    # at least one available action per UAV (as the env guarantees)
    first = jax.nn.one_hot(jnp.argmax(jax.random.uniform(key, shape), -1), shape[-1], dtype=bool)
    return m | (~m.any(-1, keepdims=True) & first)


@jax.jit
def _greedy_checks(key):
    k1, k2, k3 = jax.random.split(key, 3)
    q = jax.random.normal(k1, (500, 3, 3)) * 1e3
    avail = _masks(k2, (500, 3, 3))
    chosen_ok = lambda a: jnp.all(jnp.take_along_axis(jnp.broadcast_to(avail, a.shape + (3,)), a[..., None], -1))  # noqa: E731
    a = masked_argmax(q, avail)
    best = jnp.max(jnp.where(avail, q, -jnp.inf), -1)
    is_best = jnp.all(jnp.take_along_axis(q, a[..., None], -1)[..., 0] == best)
    # an unavailable action is never chosen even when its Q is the largest
    q_big = jnp.where(avail, q, 1e12)
    many = lambda q, eps: jax.vmap(lambda k: epsilon_greedy(k, q, avail, eps))(jax.random.split(k3, 20))  # noqa: E731
    eps_ok = jnp.stack([chosen_ok(many(q_big, e)) for e in (0.0, 0.5, 1.0)])
    explored = jnp.stack([jnp.any(many(q, 1.0) == i) for i in range(3)])  # eps = 1 tries every action
    return chosen_ok(a), is_best, chosen_ok(masked_argmax(q_big, avail)), eps_ok, explored


def test_masked_greedy_never_picks_unavailable():
    avail_ok, is_best, big_ok, eps_ok, explored = _greedy_checks(jax.random.PRNGKey(3))
    assert bool(avail_ok) and bool(is_best) and bool(big_ok)
    assert np.all(eps_ok) and np.all(explored)


def test_config_json_and_epsilon():
    c = D3QNConfig()
    assert D3QNConfig.from_dict(json.loads(c.to_json())) == c
    assert (c.gamma, c.buffer_capacity, c.target_update_every, c.lr) == (0.99, 10000, 100, 1e-3)
    np.testing.assert_allclose(c.epsilon(0), 0.9)
    np.testing.assert_allclose(c.epsilon(2), 0.9 * 0.81, rtol=1e-6)
    np.testing.assert_allclose(c.epsilon(100), 0.005)
    with pytest.raises(ValueError, match="epsilon_min"):
        D3QNConfig(epsilon_min=0.95)
    with pytest.raises(ValueError, match="loss"):
        D3QNConfig(loss="l1")
    with pytest.raises(ValueError, match="unknown"):
        D3QNConfig.from_dict({"nope": 1})


def test_cli_end_to_end(tmp_path):
    from oc_mappo_jax.cli.main import main

    out = tmp_path / "run"
    # Fig. 10's long D3QN run at `--scale smoke` (experiments/fig_common.py's SMOKE_TRAIN, fig10's D3QN
    # flags), so that test_experiments_smoke and this test share its programs; 32 envs so that the buffer
    # passes learning_starts within the 4 updates
    rc = main(["train", "--preset", "quick", "--num-seeds", "1", "--num-updates", "4", "--log-every", "1",
               "--max-steps", "12", "--num-envs", "8", "--rollout-steps", "12", "--num-minibatches", "2",
               "--eval-envs", "4", "--eval-walks", "20", "--hidden", "16", "--algo", "d3qn", "--num-envs", "32",
               "--out", str(out), "--no-progress"])
    assert rc == 0
    for f in ("config.json", "metrics.jsonl", "summary.json", "plan.json"):
        assert (out / f).is_file(), f
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["train"]["algo"] == "d3qn" and cfg["d3qn"] == D3QNConfig().to_dict()
    recs = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["update"] for r in recs] == [0, 1, 2, 3]
    for r in recs:
        for k in ("detection_prob_predicted", "loss", "epsilon", "env_steps_per_s"):
            assert k in r
    np.testing.assert_allclose([r["epsilon"][0] for r in recs], [0.9 * 0.9**k for k in range(4)], rtol=1e-6)
    assert recs[-1]["grad_steps"][0] > 0 and np.isfinite(recs[-1]["loss"][0])
    summary = json.loads((out / "summary.json").read_text())
    for k in ("detection_prob_predicted", "detection_prob_monte_carlo", "stderr", "separation_violations",
              "wall_s", "env_steps", "env_steps_per_s"):
        assert k in summary
    assert summary["policy"] == "d3qn" and summary["env_steps"] == 4 * 32 * 12
    plan = json.loads((out / "plan.json").read_text())
    assert np.asarray(plan["actions"]).shape == (12, 2)

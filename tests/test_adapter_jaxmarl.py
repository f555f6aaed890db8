"""The JaxMARL adapter: JaxMARL's own environment API checks (tests/test_envs_implement_base_api.py
and tests/test_jaxmarl_api.py of its repository, written here for this env), its LogWrapper, a
few updates of a JaxMARL-style IPPO, and agreement with the native env."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jaxmarl.environments import MultiAgentEnv
from jaxmarl.environments.spaces import Box, Discrete, Space
from jaxmarl.wrappers.baselines import LogWrapper

from jaxmarl_ippo import make_train
from oc_mappo_jax.adapters.jaxmarl import make
from oc_mappo_jax.env import get_preset, rollout

QUICK = get_preset("quick").env
ENV = make("quick")  # one instance shared by the tests: JaxMARL's jitted methods compile per instance
VARIANTS = {"image": ENV, "flat": make("quick", flat_obs=True), "world-state": make("quick", world_state_obs=True)}


@pytest.fixture(scope="module", params=list(VARIANTS))
def env(request):
    return VARIANTS[request.param]


def _random_actions(env, key):
    keys = jax.random.split(key, env.num_agents)
    return {a: env.action_space(a).sample(keys[i]) for i, a in enumerate(env.agents)}


def test_base_api(env):
    """JaxMARL's checks: subclass, spaces, reset obs in its space, step's 5-tuple of dicts."""
    assert isinstance(env, MultiAgentEnv)
    for agent in env.observation_spaces:
        assert env.observation_spaces[agent] == env.observation_space(agent)
        assert isinstance(env.observation_spaces[agent], Space)
    for agent in env.action_spaces:
        assert env.action_spaces[agent] == env.action_space(agent)
        assert isinstance(env.action_spaces[agent], Discrete) and env.action_space(agent).n == 3
    obs, state = env.reset(jax.random.PRNGKey(0))
    for agent in env.observation_spaces:
        assert env.observation_spaces[agent].contains(obs[agent])
    result = env.step(jax.random.PRNGKey(1), state, _random_actions(env, jax.random.PRNGKey(2)))
    assert isinstance(result, tuple) and len(result) == 5
    obs, state, reward, done, info = result
    for agent in env.observation_spaces:
        assert env.observation_spaces[agent].contains(obs[agent])
    assert isinstance(reward, dict) and isinstance(done, dict) and "__all__" in done and isinstance(info, dict)
    assert set(reward) == set(env.agents) and set(done) == set(env.agents) | {"__all__"}


def test_shapes_of_each_variant(env):
    obs, state = env.reset(jax.random.PRNGKey(0))
    p = env.params
    image = (p.height, p.width, 5 + 3 + p.num_uavs)
    want = (int(np.prod(image)),) if env.flat_obs else image
    assert env.observation_space("uav_0").shape == want and obs["uav_0"].shape == want
    assert isinstance(env.observation_space("uav_0"), Box)
    ws = env.world_state(state)
    assert ws.shape == env.world_state_space().shape
    assert env.world_state_space().contains(ws)
    if env.world_state_obs:
        assert obs["world_state"].shape == (p.num_uavs,) + ws.shape
    avail = env.get_avail_actions(state)
    assert set(avail) == set(env.agents) and avail["uav_0"].dtype == jnp.bool_ and avail["uav_0"].shape == (3,)


def test_auto_reset_to_a_given_state():
    """As JaxMARL's test_auto_reset_to_specific_state: at the time limit step() returns reset_state."""
    env = ENV
    _, state1 = env.reset(jax.random.PRNGKey(1))
    _, state2 = env.reset(jax.random.PRNGKey(2))
    acts = _random_actions(env, jax.random.PRNGKey(3))
    _, nxt, _, dones, _ = env.step(jax.random.PRNGKey(4), state1, acts, reset_state=state2)
    assert not dones["__all__"]
    assert not jnp.array_equal(state2.env_state.pos, nxt.env_state.pos)
    last = state1.replace(step=env.max_steps - 1, env_state=state1.env_state.replace(t=env.max_steps - 1))
    _, nxt, _, dones, _ = env.step(jax.random.PRNGKey(5), last, acts, reset_state=state2)
    assert dones["__all__"] and all(bool(dones[a]) for a in env.agents)
    jax.tree.map(lambda x, y: np.testing.assert_array_equal(x, y), state2, nxt)


def test_step_is_the_base_class_step():
    """The adapter's step (one observation per step) returns what MultiAgentEnv.step would."""
    env = VARIANTS["world-state"]
    _, state = env.reset(jax.random.PRNGKey(0))
    acts = _random_actions(env, jax.random.PRNGKey(1))
    last = state.replace(step=env.max_steps - 1, env_state=state.env_state.replace(t=env.max_steps - 1))
    for s in (state, last):  # a plain step, and one that auto-resets
        ours = env.step(jax.random.PRNGKey(2), s, acts)
        base = MultiAgentEnv.step(env, jax.random.PRNGKey(2), s, acts)
        jax.tree.map(lambda x, y: np.testing.assert_allclose(x, y, atol=1e-6), ours, base)


def test_agrees_with_the_native_rollout_under_log_wrapper():
    plan = jnp.asarray(np.random.default_rng(0).integers(0, 3, (QUICK.max_steps, 2)), jnp.int32)
    traj = jax.jit(rollout)(QUICK, plan)
    env = LogWrapper(ENV)
    _, state = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    rewards = []
    for t in range(QUICK.max_steps):
        pos_before = state.env_state.env_state.pos
        _, state, reward, done, info = step(jax.random.PRNGKey(t), state, {"uav_0": plan[t, 0], "uav_1": plan[t, 1]})
        rewards.append(float(reward["uav_0"]))
        np.testing.assert_array_equal(pos_before, traj.pos[t])
    np.testing.assert_allclose(rewards, traj.reward, rtol=1e-5, atol=1e-6)
    assert bool(done["__all__"])
    np.testing.assert_allclose(info["returned_episode_returns"], [float(traj.reward.sum())] * 2, rtol=1e-5)
    np.testing.assert_array_equal(info["returned_episode_lengths"], [QUICK.max_steps] * 2)
    p = 1.0 - np.prod(1.0 - np.asarray(traj.up, np.float64))
    np.testing.assert_allclose(info["detection_prob"], [p, p], rtol=1e-5)
    assert int(state.env_state.step) == 0  # auto-reset


def test_vmaps_and_draws_the_training_distribution():
    env = make("quick", target_spread=3)
    obs, state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 64))
    starts = np.asarray(state.target_start)
    assert starts.shape == (64, 2) and len({tuple(s) for s in starts}) > 5
    assert np.all(np.abs(starts - np.array([9, 9])) <= 3)
    acts = {a: jnp.ones(64, jnp.int32) for a in env.agents}
    keys = jax.random.split(jax.random.PRNGKey(1), 64)
    obs, state, reward, done, info = jax.jit(jax.vmap(env.step))(keys, state, acts)
    assert reward["uav_0"].shape == (64,) and info["up"].shape == (64, 2)


def test_ippo_trains_a_few_updates():
    env = make("quick", flat_obs=True)
    train = jax.jit(make_train(env, num_envs=8, num_steps=24, num_updates=3, update_epochs=1, num_minibatches=1))
    (state, *_), metrics, params0 = train(jax.random.PRNGKey(0))
    m = jax.device_get(metrics)
    assert np.all(np.isfinite(m["loss"]))
    np.testing.assert_array_equal(m["episodes"], [8, 8, 8])  # 24 steps per update = one episode per env
    np.testing.assert_array_equal(m["episode_length"], [24, 24, 24])
    assert np.all((m["detection_prob"] > 0.05) & (m["detection_prob"] < 1.0))
    moved = jax.tree.map(lambda a, b: float(jnp.max(jnp.abs(a - b))), state.params, params0)
    assert max(jax.tree.leaves(moved)) > 1e-4  # the updates changed the network


def test_bad_overrides():
    with pytest.raises(ValueError, match="unknown EnvParams field"):
        make("quick", flat=True)
    with pytest.raises(ValueError, match="target_spread"):
        make("quick", target_spread=-1)


def test_step_cost_bench_runs(capsys):
    """bench adapters' `measure` (`oc-mappo bench adapters`, tiny sizes): every figure is measured and printed."""
    from oc_mappo_jax.bench import adapters as bench

    r = bench.measure("quick", steps=3, num_envs=4, rollout=2)
    assert "PettingZoo" in capsys.readouterr().out
    assert all(v > 0 for v in r["one_env_us_per_step"].values())
    assert r["batch"]["native_env_steps_per_s"] > 0 and r["batch"]["jaxmarl_env_steps_per_s"] > 0
    assert r["pettingzoo_over_native"] == pytest.approx(r["one_env_us_per_step"]["pettingzoo"]
                                                        / r["one_env_us_per_step"]["native_step"])

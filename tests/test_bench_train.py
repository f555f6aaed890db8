"""`oc-mappo bench train` and `bench hostloop` end to end on tiny sizes: they time the trainer's own
functions, the FLOP bookkeeping adds up, and the host-loop trainer learns with the same maths.
No timing is asserted."""

import dataclasses
import json
import math

import jax
import numpy as np

from oc_mappo_jax.agents.config import default_config
from oc_mappo_jax.bench.hostloop import make_host_trainer
from oc_mappo_jax.cli.main import main
from oc_mappo_jax.reference.batch import NumpyBatchEnv

from helpers import TINY_ENV, TINY_FLAGS

ENV_FLAGS = TINY_FLAGS[:TINY_FLAGS.index("--num-envs")]  # the tests' 8x8 scenario: the shortest timed calls


def test_bench_train_tiny(tmp_path, capsys):
    out = tmp_path / "train.json"
    rc = main(["bench", "train", "--preset", "quick", *ENV_FLAGS, "--num-envs", "4", "--rollout-steps", "8",
               "--num-minibatches", "2", "--repeats", "1", "--matmul-size", "64", "--compile-cache",
               "--json", str(out)])
    assert rc == 0
    assert "f32 64^2 matmul" in capsys.readouterr().out
    tr = json.loads(out.read_text())["train"]
    assert (tr["num_envs"], tr["rollout_steps"], tr["samples_per_update"], tr["minibatch"]) == (4, 8, 32, 16)
    # the update's time less learn's, or None where learn alone timed longer than the update
    assert tr["collect_s"] is None or 0.0 < tr["collect_s"] < tr["update_s"]
    for k in ("update_s", "learn_s", "env_steps_per_s", "flops_per_update", "matmul_flop_per_s",
              "flops_share_of_matmul"):
        assert math.isfinite(tr[k]) and tr[k] > 0, k
    assert math.isclose(tr["flops_per_update"], tr["flops_rollout"] + tr["flops_learn"])
    assert math.isclose(tr["flops_share_of_matmul"],
                        tr["flops_per_update"] / tr["update_s"] / tr["matmul_flop_per_s"], rel_tol=1e-9)
    # learning (4 epochs of forward + backward) costs more than the rollout's forwards
    assert tr["flops_learn"] > tr["flops_rollout"]
    layers = {x["layer"] for x in tr["layers"]}
    assert "ego" in layers and any(x.startswith("critic/") for x in layers)
    assert all(x["flops"] > 0 and x["s"] > 0 for x in tr["layers"])


def test_host_loop_trainer_collects_the_fused_layout_and_learns():
    m = TINY_ENV.max_steps
    config = dataclasses.replace(default_config("quick"), env=TINY_ENV, num_envs=2, rollout_steps=m - 2,
                                 num_minibatches=2, update_epochs=1)
    trainer, collect, learn = make_host_trainer(config)
    rs = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    env = NumpyBatchEnv(config.env, 2)
    env.reset()
    state = env.reset_state()
    data, state2 = collect(rs, env, state, 0)
    # m - 2 steps into an m-step episode: every env's clock advanced, none reset
    assert list(state2["t"]) == [m - 2, m - 2]
    # the same flat [T * N, ...] layout as the fused trainer's collect
    _, (fused, adv, ret) = jax.jit(trainer.collect_batch)(rs)
    fused_data = (fused._replace(info={}), adv, ret)  # the NumPy env reports no info
    assert jax.tree.map(lambda x: (x.shape, x.dtype), data) == jax.tree.map(lambda x: (x.shape, x.dtype), fused_data)
    rs2, _ = learn(rs, data)
    assert int(rs2.update) == 1
    moved = [bool(np.any(np.asarray(a) != np.asarray(b)))
             for a, b in zip(jax.tree.leaves(rs.params.actor), jax.tree.leaves(rs2.params.actor))]
    assert any(moved)
    _, state3 = collect(rs2, env, state2, m - 2)  # crosses the episode end: resets, t = 2m - 4 - m
    assert list(state3["t"]) == [m - 4, m - 4]


def test_bench_hostloop_tiny(tmp_path):
    out = tmp_path / "h.json"
    rc = main(["bench", "hostloop", "--preset", "quick", *ENV_FLAGS, "--num-envs", "4", "--rollout-steps", "8",
               "--num-minibatches", "2", "--host-envs", "2", "--updates", "1", "--updates-to-target", "7",
               "--compile-cache", "--json", str(out)])
    assert rc == 0
    h = json.loads(out.read_text())["hostloop"]
    assert (h["samples_per_update"], h["fused_envs"], h["host_envs"]) == (32, 4, 2)
    assert math.isclose(h["time_to_target_ratio"], h["host_time_to_target_s"] / h["fused_time_to_target_s"])
    assert math.isclose(h["host_time_to_target_s"], 7 * h["host_update_s"])
    assert math.isclose(h["host_update_s"] - h["host_collect_s"], h["fused_update_s"] - h["fused_collect_s"])

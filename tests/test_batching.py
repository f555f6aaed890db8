"""jit + vmap over a batch of DIFFERENT scenarios equals the unbatched calls, env by env.

A batch of scenarios is one EnvParams whose scenario leaves (target_start, time_since_lost,
uav_starts, uav_headings, p_detect, ...) carry a leading batch axis. Integer results must match
exactly; floats to a few float32 ulps (vmap may fuse and order the arithmetic differently).
"""

import jax
import numpy as np
import pytest

from oc_mappo_jax.env import EnvParams, reset, rollout, step

from random_scenarios import random_scenario, random_static, stack_params

B, T = 4, 10
STEPS = 4  # step-by-step comparisons (rollout covers the full T)
CONFIGS = [
    dict(bayes="exact", boundary="reflect", reward_mode="oc", num_uavs=3, sensor_radius=1),
    dict(bayes="paper", boundary="absorb", reward_mode="sparse", num_uavs=2, sensor_radius=2),
]

reset_j, step_j, rollout_j = jax.jit(reset), jax.jit(step), jax.jit(rollout)
reset_v = jax.jit(jax.vmap(reset))
step_v = jax.jit(jax.vmap(step))
rollout_v = jax.jit(jax.vmap(rollout))


def same(batched, single, b, what):
    """Every leaf of `single` equals row b of the matching leaf of `batched`."""
    for (path, x), y in zip(jax.tree_util.tree_leaves_with_path(batched), jax.tree.leaves(single)):
        x, y = np.asarray(x)[b], np.asarray(y)
        name = f"{what}{jax.tree_util.keystr(path)} env {b}"
        if np.issubdtype(y.dtype, np.floating):
            np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-7, err_msg=name)
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)


def batch(cfg, seed=0):
    rng = np.random.default_rng(seed)
    static = random_static(rng, height=9, width=10, min_separation=1, **cfg)
    scen = [EnvParams(**random_scenario(rng, static)) for _ in range(B)]
    # the scenarios really differ in every field the brief names
    for f in ("target_start", "uav_starts", "uav_headings", "p_detect"):
        assert len({str(getattr(p, f)) for p in scen}) > 1, f
    return scen, stack_params(scen), rng  # NumPy leaves: no small compiles


@pytest.mark.parametrize("cfg", CONFIGS, ids=lambda c: "-".join(map(str, c.values())))
def test_vmapped_reset_and_step_equal_unbatched(cfg):
    scen, params_b, rng = batch(cfg)
    all_keys = np.asarray(jax.random.split(jax.random.PRNGKey(0), (STEPS + 1) * B)).reshape(STEPS + 1, B, 2)
    keys = all_keys[0]
    obs_b, state_b = reset_v(keys, params_b)
    singles = [reset_j(keys[b], p) for b, p in enumerate(scen)]
    for b, single in enumerate(singles):
        same((obs_b, state_b), single, b, "reset")
    states = [s for _, s in singles]
    for t in range(STEPS):
        keys = all_keys[t + 1]
        actions = rng.integers(0, 3, (B, cfg["num_uavs"])).astype(np.int32)
        out_b = step_v(keys, state_b, actions, params_b)
        state_b = out_b[1]
        for b, p in enumerate(scen):
            out = step_j(keys[b], states[b], actions[b], p)
            same(out_b, out, b, f"step {t}")
            states[b] = out[1]


@pytest.mark.parametrize("cfg", CONFIGS, ids=lambda c: "-".join(map(str, c.values())))
def test_vmapped_rollout_equals_unbatched(cfg):
    scen, params_b, rng = batch(cfg, seed=1)
    actions = rng.integers(0, 3, (B, T, cfg["num_uavs"])).astype(np.int32)
    traj_b = rollout_v(params_b, actions)
    for b, p in enumerate(scen):
        same(traj_b, rollout_j(p, actions[b]), b, "rollout")

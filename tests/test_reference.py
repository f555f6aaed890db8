"""The JAX env against the independent NumPy reference (oc_mappo_jax.reference), on random configs.

Tolerances. The env computes in float32, the reference in float64. Every TPM cell and every up_u
is a probability (<= 1; in `paper` mode up can reach a few units, since that update lets the map's
mass grow), and each step does O(10) roundings per value (diffusion sum, footprint products,
normalisation), so over a 12-step plan the float32 error is below ~12 * 10 * eps32 ~ 1.5e-5
relative. Values near 0 (cells the mass has barely reached; up_u taken from partial products of the
normaliser) carry an absolute error of a few eps32, hence atol 1e-6. The reward
-scale * sum_u ln(1 - up_u) turns an error d in up_u into scale * d / (1 - up_u), so its atol is that
propagation of up's atol (`reward_atol`). A semantic mismatch (a wrong
border rule, order of updates, footprint) moves values by orders of magnitude more. Integer state
(positions, headings, violation counts, available-action masks) must match exactly.
"""

import zlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.env import EnvParams, available_actions, reset, rollout, step
from oc_mappo_jax.env.core import EnvState
from oc_mappo_jax.reference import NumpyBatchEnv, np_available_actions, np_reset, np_rollout, np_step
from oc_mappo_jax.reference.numpy_env import UP_MAX

from random_scenarios import random_scenario, random_static, stack_params

RTOL, ATOL = 1e-5, 1e-6
T = 12
N_CONFIGS = 8
SCENARIOS_PER_CONFIG = 3

# jit once; a new static config (grid, UAVs, modes) compiles once and is reused by its scenarios
rollout_j = jax.jit(rollout)
step_j = jax.jit(step)
reset_j = jax.jit(reset)
avail_j = jax.jit(jax.vmap(available_actions, in_axes=(0, None)))


def static_config(i: int) -> dict:
    """Config i: covers both Bayes modes x both borders (i % 4), sensor radius 0..2 (i % 3) and
    1..4 UAVs (i % 4, shifted); the grid, separation, turn size and TPM init are random."""
    rng = np.random.default_rng(1000 + i)
    return random_static(
        rng,
        bayes=("exact", "paper")[i % 2],
        boundary=("reflect", "absorb")[(i // 2) % 2],
        sensor_radius=i % 3,
        num_uavs=1 + (i + i // 4) % 4,
    )


CONFIGS = [static_config(i) for i in range(N_CONFIGS)]


def ids(cfg):
    return "{bayes}-{boundary}-r{sensor_radius}-u{num_uavs}-{height}x{width}".format(**cfg)


def close(got, want, what, atol=ATOL):
    np.testing.assert_allclose(np.asarray(got, np.float64), want, rtol=RTOL, atol=atol, err_msg=what)


def reward_atol(params, up):
    """ATOL on each up_u propagated through -scale * sum_u ln(1 - up_u) (worst step); up [..., U]."""
    up = np.clip(np.asarray(up, np.float64), 0.0, UP_MAX)
    return float(params.reward_scale) * float(np.max(np.sum(ATOL / (1.0 - up), axis=-1)))


@pytest.mark.parametrize("cfg", CONFIGS, ids=ids)
def test_rollout_matches_reference(cfg):
    rng = np.random.default_rng(zlib.crc32(ids(cfg).encode()))
    for _ in range(SCENARIOS_PER_CONFIG):
        params = EnvParams(**random_scenario(rng, cfg))
        actions = rng.integers(0, 3, (T, params.num_uavs))
        ref = np_rollout(params, actions)
        got = rollout_j(params, jnp.asarray(actions, jnp.int32))
        tag = f"{params.to_dict()} actions={actions.tolist()}"
        np.testing.assert_array_equal(got.pos, ref["pos"], err_msg="pos " + tag)
        np.testing.assert_array_equal(got.heading, ref["heading"], err_msg="heading " + tag)
        np.testing.assert_array_equal(got.violations, ref["violations"], err_msg="violations " + tag)
        close(got.tpm, ref["tpm"], "tpm " + tag)
        close(got.up, ref["up"], "up " + tag)
        close(got.reward, ref["reward"], "reward " + tag, atol=reward_atol(params, ref["up"]))
        # the available-actions mask after each step, from the trajectory's UAV states
        states = EnvState(
            tpm=got.tpm[1:], off_mass=jnp.zeros(T), pos=got.pos[1:], heading=got.heading[1:],
            t=jnp.zeros(T, jnp.int32), target=jnp.zeros((T, 2), jnp.int32),
        )
        np.testing.assert_array_equal(avail_j(states, params), ref["avail"], err_msg="avail " + tag)


@pytest.mark.parametrize("cfg", CONFIGS[:4], ids=ids)
def test_step_matches_reference(cfg):
    """`step` (with its info dict) step by step; the first 4 configs cover every Bayes x border."""
    rng = np.random.default_rng(7 + zlib.crc32(ids(cfg).encode()))
    params = EnvParams(**random_scenario(rng, cfg))
    key = jax.random.PRNGKey(0)
    _, state = reset_j(key, params)
    ref = np_reset(params)
    close(state.tpm, ref["tpm"], "reset tpm")
    close(state.off_mass, ref["off_mass"], "reset off_mass")
    for t in range(T):
        a = rng.integers(0, 3, params.num_uavs)
        _, state, reward, _, _, info = step_j(key, state, jnp.asarray(a, jnp.int32), params)
        ref, ref_reward, ref_info = np_step(ref, a, params)
        tag = f"t={t} {params.to_dict()}"
        np.testing.assert_array_equal(state.pos, ref["pos"], err_msg=tag)
        np.testing.assert_array_equal(state.heading, ref["heading"], err_msg=tag)
        np.testing.assert_array_equal(info["avail"], ref_info["avail"], err_msg="avail " + tag)
        assert int(info["violations"]) == ref_info["violations"], tag
        assert int(state.t) == ref["t"] == t + 1
        close(state.tpm, ref["tpm"], "tpm " + tag)
        close(state.off_mass, ref["off_mass"], "off_mass " + tag)
        close(info["up"], ref_info["up"], "up " + tag)
        close(reward, ref_reward, "reward " + tag, atol=reward_atol(params, ref_info["up"]))


def test_avail_mask_by_hand():
    """turn_steps 2. UAV 0 at (0, 0) heading 4 (west): left -> 6 (south, off the grid), straight
    -> 4 (west, off), right -> 2 (north, on). UAV 1 at the top-right corner (4, 4) heading 1 (NE):
    left -> 3 (NW, off), straight (off), right -> 7 (SE, off): no legal move, so all three."""
    params = EnvParams(
        height=5, width=5, num_uavs=2, sensor_radius=0, min_separation=1, turn_steps=2,
        target_start=(2, 2), uav_starts=((0, 0), (4, 4)), uav_headings=(4, 1),
    )
    _, state = reset_j(jax.random.PRNGKey(0), params)
    got = np.asarray(available_actions(state, params))
    np.testing.assert_array_equal(got, [[False, False, True], [True, True, True]])


@pytest.mark.parametrize("cfg", CONFIGS, ids=ids)
def test_numpy_batch_env_matches_reference(cfg):
    """The vectorised NumPy comparator, B different scenarios at once, against np_rollout one by one."""
    rng = np.random.default_rng(3)
    scen = [EnvParams(**random_scenario(rng, cfg)) for _ in range(4)]
    actions = rng.integers(0, 3, (len(scen), T, cfg["num_uavs"]))
    batch = NumpyBatchEnv(stack_params(scen), dtype=np.float64).rollout(actions)
    for b, params in enumerate(scen):
        ref = np_rollout(params, actions[b])
        for k in ("pos", "heading", "violations", "avail"):
            np.testing.assert_array_equal(batch[k][b], ref[k], err_msg=k)
        for k in ("tpm", "off_mass", "up", "reward"):
            np.testing.assert_allclose(batch[k][b], ref[k], rtol=1e-10, atol=1e-12, err_msg=k)


def test_numpy_batch_env_gym_style():
    """The benchmark interface: reset() / step(a) -> avail, auto-reset at max_steps, float32."""
    rng = np.random.default_rng(4)
    cfg = random_static(rng, max_steps=5, num_uavs=2)
    scen = [EnvParams(**random_scenario(rng, cfg)) for _ in range(3)]
    env = NumpyBatchEnv(stack_params(scen))
    avail = env.reset()
    refs = [np_reset(p) for p in scen]
    for t in range(7):
        a = rng.integers(0, 3, (3, 2))
        avail = env.step(a)
        assert env.state["tpm"].dtype == np.float32
        for b, p in enumerate(scen):
            refs[b], r, info = np_step(refs[b], a[b], p)
            assert np.isclose(env.reward[b], r, rtol=1e-4, atol=1e-4)
            if refs[b]["t"] >= p.max_steps:
                refs[b] = np_reset(p)
                info["avail"] = np_available_actions(refs[b]["pos"], refs[b]["heading"], p)
            np.testing.assert_array_equal(avail[b], info["avail"])
            np.testing.assert_array_equal(env.state["pos"][b], refs[b]["pos"])
            np.testing.assert_allclose(env.state["tpm"][b], refs[b]["tpm"], atol=1e-5)


@pytest.mark.parametrize("separation", ["shield", "shield-ahead"])
@pytest.mark.parametrize("u", [2, 3])
def test_shield_matches_reference(u, separation):
    """Either shield rule: plans drawn to crowd the UAVs (small grid, separation 2), rolled out by
    the env and the reference; the flown actions, the shield flags, positions, breaches and rewards
    (the penalty counts the proposal's breaches) agree exactly or to float32."""
    rng = np.random.default_rng(20 + u)
    cfg = random_static(rng, height=6, width=6, num_uavs=u, min_separation=2, separation=separation)
    shielded = 0
    for _ in range(SCENARIOS_PER_CONFIG):
        params = EnvParams(**random_scenario(rng, cfg, separation_penalty=1.5))
        actions = rng.integers(0, 3, (T, u))
        ref = np_rollout(params, actions)
        got = rollout_j(params, jnp.asarray(actions, jnp.int32))
        tag = f"{params.to_dict()} actions={actions.tolist()}"
        for k in ("actions", "shielded", "pos", "heading", "violations"):
            np.testing.assert_array_equal(getattr(got, k), ref[k], err_msg=f"{k} {tag}")
        close(got.reward, ref["reward"], "reward " + tag, atol=reward_atol(params, ref["up"]))
        close(got.up, ref["up"], "up " + tag)
        shielded += int(ref["shielded"].sum())
    assert shielded > 0  # the draw did exercise the shield

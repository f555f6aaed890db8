"""A smaller env padded into larger static shapes (EnvParams' size leaves) is the smaller env: a 6x6
area with 2 UAVs inside an 8x8 grid with 3, the middle UAV masked out, flies the same episode as
the native 6x6 env with 2 (and as the NumPy reference of it), whatever the masked UAV is told."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.env import EnvParams, detection_probability, reset, step
from oc_mappo_jax.env import dynamics as dyn
from oc_mappo_jax.reference import np_rollout

from random_scenarios import random_scenario, random_static, stack_params

T, S = 16, 6  # a whole episode of each of S scenarios
NATIVE = dict(height=6, width=6, num_uavs=2, max_steps=T, sensor_radius=1, min_separation=2)
PAD = dict(height=8, width=8, num_uavs=3, max_steps=T + 3)  # and valid 6x6, UAV 1 masked, horizon T
ACTIVE = np.array([0, 2])  # the padded env's UAVs that are the native env's 0 and 1

# bayes x boundary, each once under each separation rule and initial map
MODES = [("exact", "reflect", "shield", "onehot"), ("exact", "absorb", "penalty", "gaussian"),
         ("paper", "reflect", "penalty", "gaussian"), ("paper", "absorb", "shield", "onehot")]


def padded(native: EnvParams, parked) -> EnvParams:
    """The native scenario inside PAD: UAV 1 masked and parked at `parked` (closer than
    min_separation to UAV 0 at the start, or in the padding)."""
    starts = np.asarray(native.uav_starts)
    heads = np.asarray(native.uav_headings)
    return native.replace(**PAD, uav_starts=tuple(map(tuple, np.stack([starts[0], parked, starts[1]]).tolist())),
                          uav_headings=(int(heads[0]), 3, int(heads[1])), active=(True, False, True),
                          valid_height=6, valid_width=6, horizon=T)


def episode(params, actions):
    """reset, then `step` along actions [T, U]: the first observation and every step's outputs."""
    key = jax.random.PRNGKey(0)
    obs, state = reset(key, params)

    def body(state, a):
        obs, state, reward, _, truncated, info = step(key, state, a, params)
        out = dict(obs=obs, tpm=state.tpm, pos=state.pos, reward=reward, truncated=truncated, up=info["up"],
                   flown=info["actions"], shielded=info["shielded"], violations=info["violations"],
                   avail=info["avail"])
        return state, out

    return obs, jax.lax.scan(body, state, actions)[1]


@jax.jit
def three_episodes(native, pad, native_actions, pad_actions, other_actions):
    """The native batch; the padded batch, then again with other actions (one vmap: one program)."""
    twice = jax.tree.map(lambda x: jnp.concatenate([x, x]), pad)
    obs0, out = jax.vmap(episode)(twice, jnp.concatenate([pad_actions, other_actions]))
    first, second = (jax.tree.map(lambda x: x[i * len(pad_actions):(i + 1) * len(pad_actions)], (obs0, out))
                     for i in range(2))
    return jax.vmap(episode)(native, native_actions), first, second


@pytest.mark.parametrize("mode", MODES, ids="-".join)
def test_padded_env_flies_the_native_episode(mode):
    bayes, boundary, separation, tpm_init = mode
    rng = np.random.default_rng(sum(map(len, mode)))
    cfg = random_static(rng, **NATIVE, bayes=bayes, boundary=boundary, tpm_init=tpm_init, separation=separation)
    natives = [EnvParams(**random_scenario(rng, cfg, time_since_lost=int(rng.integers(0, 3)))) for _ in range(S)]
    parked = [np.asarray(n.uav_starts)[0] if i % 2 else (7, 7) for i, n in enumerate(natives)]
    pads = [padded(n, c) for n, c in zip(natives, parked)]
    a_native = rng.integers(0, 3, (S, T, 2))
    a_pad = np.zeros((S, T, 3), np.int64)
    a_pad[..., ACTIVE] = a_native
    a_pad[..., 1] = rng.integers(0, 3, (S, T))
    a_other = a_pad.copy()
    a_other[..., 1] = (a_pad[..., 1] + 1 + rng.integers(0, 2, (S, T))) % 3  # other orders to the masked UAV
    (obs0_n, nat), (obs0_p, pad), (_, other) = three_episodes(
        stack_params(natives), stack_params(pads), *(jnp.asarray(a, jnp.int32) for a in (a_native, a_pad, a_other)))

    # P over the whole episode, to 1e-6; the masked UAV scans nothing
    p_nat, p_pad = detection_probability(nat["up"]), detection_probability(pad["up"][..., ACTIVE])
    np.testing.assert_allclose(p_pad, p_nat, rtol=0, atol=1e-6)
    assert np.all(np.asarray(pad["up"])[..., 1] == 0.0)
    assert float(jnp.min(p_nat)) > 0.05  # the UAVs found mass: a real comparison
    np.testing.assert_allclose(pad["up"][..., ACTIVE], nat["up"], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(pad["reward"], nat["reward"], rtol=1e-5, atol=1e-4)
    # the belief lives in the valid area, the same there as the native map
    np.testing.assert_allclose(pad["tpm"][..., :6, :6], nat["tpm"], rtol=1e-5, atol=1e-6)
    assert np.all(np.asarray(pad["tpm"])[..., 6:, :] == 0) and np.all(np.asarray(pad["tpm"])[..., 6:] == 0)
    # the UAVs fly the same tracks (moves limited to the valid area), the shield decides the same
    for k in ("pos", "flown", "avail"):
        np.testing.assert_array_equal(pad[k][:, :, ACTIVE], nat[k], err_msg=k)
    for k in ("shielded", "violations", "truncated"):
        np.testing.assert_array_equal(pad[k], nat[k], err_msg=k)
    assert bool(np.all(np.asarray(nat["truncated"])[:, -1])) and not np.any(np.asarray(nat["truncated"])[:, :-1])
    np.testing.assert_array_equal(pad["pos"][:, :, 1], np.broadcast_to(np.asarray(parked)[:, None], (S, T, 2)))
    assert np.all(np.asarray(pad["avail"])[:, :, 1])  # the masked UAV: every action, each does nothing
    # the observations: the global and own planes of the active UAVs, 0 outside the valid area
    for o_pad, o_nat in ((obs0_p, obs0_n), (pad["obs"], nat["obs"])):
        o_pad, o_nat = np.asarray(o_pad)[..., ACTIVE, :, :, :8], np.asarray(o_nat)[..., :8]
        np.testing.assert_allclose(o_pad[..., :6, :6, :], o_nat, rtol=1e-5, atol=1e-6)
        assert np.all(o_pad[..., 6:, :, :] == 0) and np.all(o_pad[..., 6:, :] == 0)
    # whatever the masked UAV is told, nothing changes (but the action it is recorded to fly)
    for k in pad:
        keep = (Ellipsis, ACTIVE) if k == "flown" else Ellipsis
        np.testing.assert_array_equal(other[k][keep], pad[k][keep], err_msg=k)
    np.testing.assert_array_equal(pad["flown"][..., 1], a_pad[..., 1])
    if separation == "shield":
        assert np.any(np.asarray(nat["shielded"]))
    # the NumPy reference of the native env
    for i in range(S):
        ref = np_rollout(natives[i], a_native[i])
        np.testing.assert_allclose(pad["up"][i][:, ACTIVE], ref["up"], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(pad["tpm"][i][:, :6, :6], ref["tpm"][1:], rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(pad["pos"][i][:, ACTIVE], ref["pos"][1:])
        np.testing.assert_array_equal(pad["flown"][i][:, ACTIVE], ref["actions"])


SHIELDED = EnvParams(height=8, width=8, num_uavs=3, max_steps=8, min_separation=2, target_start=(5, 5),
                     uav_starts=((3, 0), (3, 2), (4, 1)), uav_headings=(0, 4, 2), separation="shield",
                     active=(True, True, False))


@pytest.mark.parametrize("separation", ["shield", "shield-ahead"])
def test_shield_and_separation_count_ignore_masked_uavs(separation):
    params = SHIELDED.replace(separation=separation)
    pos, heading = jnp.asarray(params.uav_starts), jnp.asarray(params.uav_headings)
    # UAV 2 sits next to both others: the count sees it only where it is active
    assert int(dyn.separation_violations(pos, 2)) == 2
    assert int(dyn.separation_violations(pos, 2, dyn.active_mask(params))) == 0
    # every proposal, the masked UAV's action included: the shield decides as with UAVs 0 and 1 alone
    native = params.replace(num_uavs=2, uav_starts=params.uav_starts[:2], uav_headings=(0, 4), active=None)
    proposals = jnp.asarray(dyn.joint_actions(3))
    both = jax.jit(lambda: (jax.vmap(lambda a: dyn.shield(pos, heading, a, params))(proposals),
                            jax.vmap(lambda a: dyn.shield(pos[:2], heading[:2], a, native))(proposals[:, :2])))
    (flown, shielded, breaches), (want_flown, want_shielded, want_breaches) = both()
    np.testing.assert_array_equal(flown[:, :2], want_flown)
    np.testing.assert_array_equal(flown[:, 2], proposals[:, 2])
    np.testing.assert_array_equal(shielded, want_shielded)
    np.testing.assert_array_equal(breaches, want_breaches)
    assert np.any(np.asarray(shielded)) and not np.all(np.asarray(shielded))


def test_target_walks_in_the_valid_area():
    """The hidden target's walk on the padded grid is the native one, from the same uniforms."""
    cells = jnp.stack(jnp.meshgrid(jnp.arange(6), jnp.arange(6), indexing="ij"), -1).reshape(-1, 1, 2)
    targets = jnp.broadcast_to(cells, (36, 40, 2)).reshape(-1, 2)
    u = jax.random.uniform(jax.random.PRNGKey(3), targets.shape)
    for boundary in ("reflect", "absorb"):
        native = EnvParams(**NATIVE, boundary=boundary, target_start=(0, 0), uav_starts=((0, 0), (0, 2)),
                           uav_headings=(1, 1))
        pad = padded(native, (7, 7))
        uavs = jnp.array([[2, 2], [3, 3], [4, 4]])

        @jax.jit
        def walk_and_miss(u, targets):
            got, want = (dyn.walk_target_uniform(u, targets, p) for p in (pad, native))
            one = jax.vmap(dyn.target_miss_prob, in_axes=(0, None, None))  # the sparse reward's test
            miss = (dyn.targets_miss_prob(got, uavs, pad), one(got, uavs, pad))
            return got, want, miss, (dyn.targets_miss_prob(got, uavs[ACTIVE], native), one(got, uavs[ACTIVE], native))

        got, want, miss, want_miss = walk_and_miss(u, targets)
        np.testing.assert_array_equal(got, want)
        assert bool(jnp.all(got < 6))
        assert bool(jnp.any(got == dyn.OFF_GRID)) == (boundary == "absorb")
        # and is missed as by the native fleet: the masked UAV parked among them sees nothing
        np.testing.assert_array_equal(miss, want_miss)
        assert bool(jnp.any(miss[0] < 1))


@pytest.mark.parametrize("field, value, match", [
    ("valid_height", 9, "valid_height"), ("valid_width", 2, "valid_width"), ("horizon", 20, "horizon"),
    ("active", (True, False), "active"), ("active", (False, False, False), "active"),
    ("target_start", (6, 1), "target_start"), ("uav_starts", ((0, 0), (7, 7), (6, 2)), "uav_starts"),
])
def test_bad_size_leaves_name_the_field(field, value, match):
    good = dict(PAD, valid_height=6, valid_width=6, horizon=T, active=(True, False, True), target_start=(3, 3),
                uav_starts=((0, 0), (0, 1), (0, 3)), uav_headings=(1, 1, 1))
    EnvParams(**good)  # UAV 1 is masked: its breach of min_separation is none
    with pytest.raises(ValueError, match=f"EnvParams.{match}"):
        EnvParams(**{**good, field: value})

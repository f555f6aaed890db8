"""Network inputs beyond the paper (agents/features.py) and the KL guard."""

import jax
import jax.numpy as jnp
import numpy as np

from oc_mappo_jax.agents.config import HParams, TrainConfig
from oc_mappo_jax.agents.features import critic_state, ego_view, rotate_to_heading
from oc_mappo_jax.agents.mappo import make_trainer
from oc_mappo_jax.env import EnvParams, global_state, reset
from oc_mappo_jax.env.dynamics import HEADING_DELTAS

from helpers import TINY_ENV


def test_every_heading_points_the_same_way_in_its_crop():
    r = 3
    for k in range(8):
        crop = np.zeros((1, 2 * r + 1, 2 * r + 1, 1), np.float32)
        d_row, d_col = HEADING_DELTAS[k]
        crop[0, r + d_row, r + d_col, 0] = 1.0  # the cell the UAV flies into next
        out = np.asarray(rotate_to_heading(jnp.asarray(crop), jnp.array([k])))
        want = (r + 1, r + 1) if k % 2 else (r, r + 1)
        assert tuple(np.argwhere(out[0, :, :, 0])[0]) == want, k


def test_ego_crop_is_centred_and_marks_the_border():
    params = EnvParams(height=12, width=12, num_uavs=2, max_steps=10, target_start=(2, 3), time_since_lost=0,
                       uav_starts=((2, 3), (0, 0)), uav_headings=(2, 1))  # UAV 0 on the target, heading north
    _, state = jax.jit(reset, static_argnums=1)(jax.random.PRNGKey(0), params)  # (op by op: seconds)
    crops, scalars = jax.jit(ego_view, static_argnums=(1, 2))(state, params, 4)
    assert crops.shape == (2, 9, 9, 3) and scalars.shape[0] == 2
    c = np.asarray(crops)
    assert c[0, 4, 4, 0] == 1.0  # the one-hot belief sits under UAV 0, at the centre
    assert c[1, 4, 4, 1] == 1.0 and c[1, :, :, 1].sum() == 25  # UAV 1 in the corner: a 5x5 in-grid block
    assert c[0, :, :, 2].sum() == 1.0 and c[0, 4, 4, 2] == 0.0  # UAV 0 sees UAV 1, not itself
    np.testing.assert_allclose(np.asarray(scalars)[:, 0], 1.0)  # the whole episode left


def _ego_crops_by_definition(state, params, radius):
    """Crop each UAV's (2r+1)^2 window of [belief, in-grid, other UAVs] maps, then turn it."""
    h, w, side = params.height, params.width, 2 * radius + 1
    tpm = np.asarray(state.tpm)
    maps = np.zeros((params.num_uavs, h + 2 * radius, w + 2 * radius, 3), np.float32)
    maps[:, radius:-radius, radius:-radius, 0] = tpm / max(tpm.max(), 1e-30)
    maps[:, radius:-radius, radius:-radius, 1] = 1.0
    pos = np.asarray(state.pos)
    for u in range(params.num_uavs):
        for v in range(params.num_uavs):
            if v != u:
                maps[u, pos[v, 0] + radius, pos[v, 1] + radius, 2] += 1.0
    crops = np.stack([maps[u, r:r + side, c:c + side] for u, (r, c) in enumerate(pos)])
    return np.asarray(rotate_to_heading(jnp.asarray(crops), state.heading))


def test_ego_view_is_the_turned_crop():
    """ego_view reads the turned crop straight from the grid: the same numbers as cropping the
    maps, then turning, for every heading, near borders and with UAVs sharing a cell."""
    params = EnvParams(height=10, width=9, num_uavs=3, max_steps=10, target_start=(5, 4), time_since_lost=3,
                       uav_starts=((0, 0), (4, 8), (5, 3)), uav_headings=(0, 1, 2))
    _, s0 = reset(jax.random.PRNGKey(0), params)
    view = jax.jit(lambda s: ego_view(s, params, 3)[0])
    rng = np.random.default_rng(0)
    for trial in range(12):
        pos = np.stack([rng.integers(0, params.height, 3), rng.integers(0, params.width, 3)], -1)
        if trial == 0:
            pos[1] = pos[2]  # two UAVs on one cell
        state = s0.replace(pos=jnp.asarray(pos, jnp.int32), heading=jnp.asarray(rng.integers(0, 8, 3), jnp.int32))
        got, want = np.asarray(view(state)), _ego_crops_by_definition(state, params, 3)
        np.testing.assert_array_equal(got[..., 1:], want[..., 1:])  # in-grid, other UAVs: exact
        np.testing.assert_allclose(got[..., 0], want[..., 0], rtol=1e-6, atol=0)  # belief: XLA's division


def test_critic_state_tells_the_uavs_apart():
    params = TINY_ENV
    _, state = reset(jax.random.PRNGKey(0), params)
    swapped = state.replace(pos=state.pos[::-1], heading=state.heading[::-1])
    np.testing.assert_array_equal(np.asarray(global_state(state, params)), np.asarray(global_state(swapped, params)))
    assert not np.array_equal(np.asarray(critic_state(state, params)), np.asarray(critic_state(swapped, params)))
    assert critic_state(state, params).shape == (8, 8, 2 + 3 * params.num_uavs)


def test_kl_guard_skips_the_rest_of_an_update():
    base = dict(env=TINY_ENV, preset="tiny", num_envs=4, rollout_steps=8, num_updates=1, num_minibatches=2,
                conv_features=(8, 8), conv_patches=(2, 2), hidden=16, ego_radius=2, critic_input="per_uav")
    config = TrainConfig(**base)
    trainer = make_trainer(config)
    # target_kl is a traced setting: one program for both
    run = jax.jit(lambda hp: trainer.update(trainer.init(jax.random.PRNGKey(0), hp))[1])
    m_free, m_kl = run(HParams.from_config(config)), run(HParams.from_config(config, target_kl=1e-12))
    assert float(m_free["policy_steps"]) == 1.0
    # the first minibatch sees the collecting policy (KL 0) and steps; every later one is skipped
    assert float(m_kl["policy_steps"]) == 1.0 / (4 * 2)

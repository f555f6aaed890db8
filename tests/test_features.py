"""Network inputs beyond the paper (agents/features.py) and the KL guard."""

import jax
import jax.numpy as jnp
import numpy as np

from oc_mappo_jax.agents.config import TrainConfig
from oc_mappo_jax.agents.features import critic_state, ego_view, rotate_to_heading
from oc_mappo_jax.agents.mappo import make_train
from oc_mappo_jax.env import EnvParams, global_state, reset
from oc_mappo_jax.env.dynamics import HEADING_DELTAS

from test_mappo import TINY_ENV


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
    _, state = reset(jax.random.PRNGKey(0), params)
    crops, scalars = ego_view(state, params, radius=4)
    assert crops.shape == (2, 9, 9, 3) and scalars.shape[0] == 2
    c = np.asarray(crops)
    assert c[0, 4, 4, 0] == 1.0  # the one-hot belief sits under UAV 0, at the centre
    assert c[1, 4, 4, 1] == 1.0 and c[1, :, :, 1].sum() == 25  # UAV 1 in the corner: a 5x5 in-grid block
    assert c[0, :, :, 2].sum() == 1.0 and c[0, 4, 4, 2] == 0.0  # UAV 0 sees UAV 1, not itself
    np.testing.assert_allclose(np.asarray(scalars)[:, 0], 1.0)  # the whole episode left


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
    _, m_free = jax.jit(make_train(TrainConfig(**base)))(jax.random.PRNGKey(0))
    _, m_kl = jax.jit(make_train(TrainConfig(**base, target_kl=1e-12)))(jax.random.PRNGKey(0))
    assert float(m_free["policy_steps"][0]) == 1.0
    # the first minibatch sees the collecting policy (KL 0) and steps; every later one is skipped
    assert float(m_kl["policy_steps"][0]) == 1.0 / (4 * 2)

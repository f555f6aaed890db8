"""Classic closed-loop policies: end to end, only available actions, lawnmower coverage, greedy
beats random, run_policy's plan re-scores exactly."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.env import dynamics as dyn
from oc_mappo_jax.env import get_preset, rollout
from oc_mappo_jax.planners import get_policy, run_policy
from oc_mappo_jax.planners.classic import lawnmower_lanes, lawnmower_strips

QUICK = get_preset("quick").env
REWARD = jax.jit(lambda a: rollout(QUICK, a).reward)


def _all_available(params, actions, traj) -> bool:
    """Every action was allowed by the mask of the state it was taken in (traj index t)."""
    avail = jax.vmap(lambda p, h: dyn.available_actions(p, h, params))(traj.pos[:-1], traj.heading[:-1])
    taken = jnp.take_along_axis(avail, actions[..., None], axis=-1)
    return bool(jnp.all(taken))


@pytest.mark.parametrize("name", ["random", "lawnmower", "greedy"])
def test_runs_and_only_available_actions(name):
    actions, traj = run_policy(get_policy(name, QUICK), QUICK, jax.random.PRNGKey(0))
    assert actions.shape == (QUICK.max_steps, QUICK.num_uavs) and actions.dtype == jnp.int32
    np.testing.assert_allclose(np.asarray(traj.reward), np.asarray(REWARD(actions)), atol=1e-5)
    assert _all_available(QUICK, actions, traj)


@pytest.mark.parametrize("name", ["lawnmower", "greedy", "random"])
def test_available_on_long_and_odd_scenarios(name):
    # long enough to hit every border and the lawnmower's return; 90-degree turns; 3 UAVs
    p = dataclasses.replace(QUICK, max_steps=90, turn_steps=2, num_uavs=3, uav_starts=((0, 0), (0, 3), (3, 0)),
                            uav_headings=(1, 2, 0))
    actions, traj = run_policy(get_policy(name, p), p, jax.random.PRNGKey(2))
    assert _all_available(p, actions, traj)


RANDOM = get_policy("random", QUICK)


@pytest.fixture(scope="module")
def random_runs():
    return jax.jit(jax.vmap(lambda k: run_policy(RANDOM, QUICK, k)))(jax.random.split(jax.random.PRNGKey(0), 16))


def test_vmappable_over_keys(random_runs):
    acts, traj = random_runs
    assert acts.shape == (16, QUICK.max_steps, QUICK.num_uavs)
    assert len({tuple(np.asarray(a).ravel()) for a in acts}) > 1
    assert all(_all_available(QUICK, a, jax.tree.map(lambda x: x[i], traj)) for i, a in enumerate(acts[:3]))


def test_lawnmower_visits_its_lanes():
    p = dataclasses.replace(QUICK, max_steps=80)
    lanes = lawnmower_lanes(p)
    lo, cnt = lawnmower_strips(p)
    np.testing.assert_array_equal(lanes, [1, 4, 7, 10, 13])  # band centres of a 3x3 footprint
    actions, traj = run_policy(get_policy("lawnmower", p), p, jax.random.PRNGKey(0))
    pos = np.asarray(traj.pos)
    assert int(np.asarray(traj.violations).sum()) == 0
    # rank by row - col of the start: UAV 1 (0, 2) gets the lowest strip, UAV 0 (0, 0) the next
    for u, rank in ((1, 0), (0, 1)):
        mine = lanes[lo[rank]: lo[rank] + cnt[rank]]
        for y in mine:
            on = pos[:, u, 0] == y
            # swept: at least width - 2 distinct columns visited along the lane row
            assert len(set(pos[on, u, 1].tolist())) >= p.width - 2, (u, y)
    # the strips together cover every lane
    assert sorted(set(lanes[lo[0]:lo[0] + cnt[0]]) | set(lanes[lo[1]:lo[1] + cnt[1]])) == lanes.tolist()


def test_greedy_beats_random(random_runs):
    g_actions, g_traj = run_policy(get_policy("greedy", QUICK), QUICK, jax.random.PRNGKey(0))
    r_j = np.asarray(jnp.sum(random_runs[1].reward, axis=-1))
    assert float(jnp.sum(g_traj.reward)) > r_j.max()
    assert int(np.asarray(g_traj.violations).sum()) == 0


def test_greedy_horizon_and_unknown_names():
    p1 = get_policy("greedy", QUICK, k=1)
    a, _ = run_policy(p1, QUICK, jax.random.PRNGKey(0))
    assert a.shape == (QUICK.max_steps, QUICK.num_uavs)
    with pytest.raises(ValueError, match="unknown policy"):
        get_policy("nope", QUICK)
    with pytest.raises(ValueError, match="greedy"):
        get_policy("greedy", QUICK, k=0)
    with pytest.raises(ValueError, match="lawnmower"):
        get_policy("lawnmower", QUICK, k=2)

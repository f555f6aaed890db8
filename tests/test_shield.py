"""The separation shield end to end: a plan evaluated under the shield is recorded as flown, so
`rollout` of the recorded plan gives its predicted P back under either separation setting."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.env import EnvParams, detection_probability, rollout
from oc_mappo_jax.evaluate import evaluate_policy

# two UAVs side by side, both turning right into each other's path at once
CROWDED = EnvParams(height=8, width=8, num_uavs=2, max_steps=8, min_separation=2, target_start=(5, 5),
                    time_since_lost=1, uav_starts=((3, 0), (3, 2)), uav_headings=(0, 4), separation="shield")


def straight(key, state, params):
    return jnp.ones(params.num_uavs, jnp.int32)


def test_recorded_plan_is_the_flown_one():
    ev = evaluate_policy([CROWDED], lambda args, argmax: straight, None, num_episodes=1, num_walks=10,
                         key=jax.random.PRNGKey(0), with_mc=False)
    flown = ev.actions[0]
    assert ev.shielded[0] > 0 and ev.violations[0] == 0
    assert not np.all(flown == 1)  # the shield turned someone
    for sep in ("shield", "penalty"):
        traj = jax.jit(rollout)(CROWDED.replace(separation=sep), jnp.asarray(flown))
        assert int(traj.violations.sum()) == 0
        assert float(detection_probability(traj.up)) == pytest.approx(float(ev.predicted[0]), abs=1e-6)


def test_bad_separation_names_the_field():
    with pytest.raises(ValueError, match="EnvParams.separation"):
        EnvParams(separation="wall")

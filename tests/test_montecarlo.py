"""Predicted detection probability (from the OC reward) against simulated target walks.

The plan: two UAVs fly straight across a 9x9 grid, one along the target's row, one up its column;
they meet over the target's start at step 4 (footprints overlap, so cells are updated twice). With
p = 0.4 the plan detects the target with P ~ 0.66 (reflect) / 0.63 (absorb): far from 0 and 1.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.env import EnvParams, monte_carlo_detection, predicted_detection, predicted_detection_of_plan, rollout
from oc_mappo_jax.reference import np_monte_carlo, np_rollout

WALKS = 20_000
ACTIONS = jnp.ones((8, 2), jnp.int32)

# jitted once per static config; p_detect and the rest of the scenario are traced leaves
mc_j = jax.jit(monte_carlo_detection, static_argnums=3)
pred_j = jax.jit(predicted_detection_of_plan)
rollout_j = jax.jit(rollout)


def scenario(**kw):
    d = dict(
        height=9, width=9, num_uavs=2, sensor_radius=1, min_separation=0, separation_penalty=0.0,
        p_detect=0.4, target_start=(4, 4), time_since_lost=2, uav_starts=((4, 0), (0, 4)),
        uav_headings=(0, 2), max_steps=8,
    )
    d.update(kw)
    return EnvParams(**d)


@pytest.mark.parametrize("boundary", ["reflect", "absorb"])
def test_exact_prediction_matches_monte_carlo(boundary):
    params = scenario(boundary=boundary, bayes="exact")
    p_pred = float(pred_j(params, ACTIONS))
    assert 0.3 < p_pred < 0.9
    # the same number from the return (no penalties here) and from the NumPy reference
    ret = float(rollout_j(params, ACTIONS).reward.sum())
    assert abs(float(predicted_detection(ret, 10.0)) - p_pred) < 1e-5
    ref_up = np_rollout(params, np.asarray(ACTIONS))["up"]
    assert abs((1.0 - np.prod(1.0 - ref_up)) - p_pred) < 1e-5

    p_jax, se_jax = (float(x) for x in mc_j(params, ACTIONS, jax.random.PRNGKey(1), WALKS))
    p_np, se_np = np_monte_carlo(params, np.asarray(ACTIONS), np.random.default_rng(1), WALKS)
    print(f"\n[{boundary}/exact] predicted {p_pred:.4f}  JAX MC {p_jax:.4f} +- {se_jax:.4f}"
          f"  NumPy MC {p_np:.4f} +- {se_np:.4f}")
    assert abs(p_jax - p_pred) < 4 * se_jax
    assert abs(p_np - p_pred) < 4 * se_np
    assert abs(p_jax - p_np) < 4 * np.hypot(se_jax, se_np)


@pytest.mark.parametrize("boundary", ["reflect", "absorb"])
def test_paper_mode_gap_is_measured(boundary):
    """`paper` Bayes is an approximation: print how far its prediction is from Monte Carlo (the
    walks do not depend on the Bayes mode). Only validity is asserted; the gap is the finding."""
    rows = []
    for p in (0.3, 0.6, 0.9):
        exact = scenario(boundary=boundary, bayes="exact", p_detect=p)
        paper = scenario(boundary=boundary, bayes="paper", p_detect=p)
        p_exact = float(pred_j(exact, ACTIONS))
        p_paper = float(pred_j(paper, ACTIONS))
        p_mc, se = (float(x) for x in mc_j(paper, ACTIONS, jax.random.PRNGKey(2), WALKS))
        for x in (p_exact, p_paper, p_mc):
            assert 0.0 <= x <= 1.0
        rows.append(f"  p={p:.1f}: paper-predicted {p_paper:.4f}  exact-predicted {p_exact:.4f}  "
                    f"MC {p_mc:.4f} +- {se:.4f}  gap(paper - MC) {p_paper - p_mc:+.4f}")
    print(f"\n[{boundary}] paper-mode Bayes vs Monte Carlo, {WALKS} walks:\n" + "\n".join(rows))

"""Beam search: unmerged with a width that keeps every history it equals exhaustive enumeration
(scored independently, by rollout); its P is its plan's re-scored P; its plans keep separation;
`oc-mappo eval --policy beam` writes re-scorable plans and refuses a bad width in one line."""

from __future__ import annotations

import itertools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax import files as runs
from oc_mappo_jax.cli.main import main
from oc_mappo_jax.env import EnvParams, detection_probability, rollout
from oc_mappo_jax.env import dynamics as dyn
from oc_mappo_jax.scenarios import stack
from oc_mappo_jax.planners.beam import beam_search_batch

# 8x8, 2 UAVs two cells apart (the least min_separation allows), 4 steps: 9^4 = 6561 plans, and a
# width of 9^3 keeps every history of the first three steps, so the last step sees all of them
TINY = EnvParams(height=8, width=8, num_uavs=2, max_steps=4, target_start=(4, 4), time_since_lost=1,
                 uav_starts=((2, 2), (2, 4)), uav_headings=(1, 2))
SCENARIOS = [TINY, TINY.replace(target_start=(3, 3), uav_starts=((3, 1), (3, 5)), uav_headings=(0, 4))]
FULL = 9**3
FLAGS = ["--height", "8", "--width", "8", "--num-uavs", "2", "--max-steps", "4", "--target-start", "4,4",
         "--time-since-lost", "1", "--uav-starts", "2,2;2,4", "--uav-headings", "1,2"]


@pytest.fixture(scope="module")
def searched():
    batch = stack(SCENARIOS)
    return batch, beam_search_batch(batch, width=FULL, merge=False)


@jax.jit
def _rescore(params: EnvParams, plan):
    """-> (P, separation violations) of a plan, by rollout."""
    traj = rollout(params, plan)
    return detection_probability(traj), jnp.sum(traj.violations)


@jax.jit
def _exhaustive(params: EnvParams):
    """Every plan's (unsafe steps, P) by rollout: a step is unsafe if a UAV's action was unavailable
    or the pair came closer than min_separation."""
    plans = jnp.asarray(list(itertools.product(itertools.product(range(3), repeat=2), repeat=params.max_steps)),
                        jnp.int32)  # [9^T, T, U]
    traj = jax.vmap(lambda a: rollout(params, a))(plans)
    avail = jax.vmap(jax.vmap(lambda p, h: dyn.available_actions(p, h, params)))(traj.pos[:, :-1], traj.heading[:, :-1])
    ok = jnp.all(jnp.take_along_axis(avail, plans[..., None], -1)[..., 0], -1)  # [N, T]
    unsafe = jnp.sum(~ok | (traj.violations > 0), -1)
    return plans, unsafe, detection_probability(traj)


def test_unmerged_full_width_equals_exhaustive_and_rescores(searched):
    _, (plans, found) = searched
    for s, params in enumerate(SCENARIOS):
        all_plans, unsafe, p = (np.asarray(x) for x in _exhaustive(params))
        assert unsafe.min() == 0  # a safe plan exists, and the tie-break below is then moot
        best = p[unsafe == 0].max()
        assert float(found[s]) == pytest.approx(best, abs=1e-6)
        # the reported P is the plan's P re-scored by rollout, and the plan is safe
        p_plan, violations = _rescore(params, plans[s])
        assert float(p_plan) == pytest.approx(float(found[s]), abs=1e-6)
        i = int(np.flatnonzero((all_plans == np.asarray(plans[s])).all((1, 2)))[0])
        assert unsafe[i] == 0 and int(violations) == 0
    assert not np.array_equal(np.asarray(plans[0]), np.asarray(plans[1]))  # each scenario its own search


def test_eval_cli_plans_rescore_keep_separation_and_stay_below_the_optimum(searched, tmp_path):
    _, (_, full) = searched
    scen = tmp_path / "two.json"
    scen.write_text(json.dumps([{"target_start": [4, 4]}, {k: SCENARIOS[1].to_dict()[k] for k in
                                                           ("target_start", "uav_starts", "uav_headings")}]))
    out = tmp_path / "beam"
    assert main(["eval", "--policy", "beam", "--beam-width", "4", *FLAGS, "--scenarios", str(scen), "--num-walks", "20",
                 "--num-episodes", "2", "--out", str(out)]) == 0
    lines = runs.read_plans(out / "plans.jsonl")
    assert [EnvParams.from_dict(line["scenario"]) for line in lines] == SCENARIOS
    for s, line in enumerate(lines):
        p_plan, violations = _rescore(SCENARIOS[s], jnp.asarray(line["actions"], jnp.int32))
        assert int(violations) == 0
        assert float(p_plan) == pytest.approx(line["detection_prob_predicted"], abs=1e-6)
        assert line["detection_prob_predicted"] <= float(full[s]) + 1e-6
    assert runs.read_json(out / "summary.json")["beam_width"] == 4


def test_bad_width_is_one_line(tmp_path, capsys):
    assert main(["eval", "--policy", "beam", "--beam-width", "0", *FLAGS, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert "width must be a positive int" in err and len(err.splitlines()) == 1

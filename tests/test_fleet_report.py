"""The final report of a run over sizes, cell by cell (training/report.report_over_sizes): every
cell of the run and of its space's evaluation set flown at its own size, beside greedy and the beam
(up to 3 UAVs); `eval --run` gives the same table. On tiny cells: (8, 2) and (10, 2) against the
fleet space's committed set, then a run over (8, 2) reported against a stand-in for that set
holding 2 scenarios of (8, 2) and 1 of a size never trained, (6, 2)."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax import scenarios
from oc_mappo_jax.agents.config import TrainConfig
from oc_mappo_jax.env import envelope, fleet_params, get_preset
from oc_mappo_jax.scenarios import cell_env, report_cells
from oc_mappo_jax.agents.nets import masked_logits
from oc_mappo_jax.env import available_actions
from oc_mappo_jax.training import report as report_mod
from oc_mappo_jax.training.report import report_over_sizes, yardsticks
from oc_mappo_jax.viz import tracks

CELLS = ((8, 2), (10, 2))
STATIC = envelope(CELLS, get_preset("fleet").env)  # 10x10, 2 UAVs, 19 steps
TINY = dict(network="fleet", hidden=16, conv_features=(8, 8), conv_patches=(2, 2), ego_radius=2)
SET_ENTRIES = {(8, 2): [{"target_start": [3, 4], "time_since_lost": 2}, {"target_start": [6, 2], "time_since_lost": 0}],
               (6, 2): [{"target_start": [4, 4], "time_since_lost": 1}]}


def test_report_cells_are_the_runs_then_the_sets_other_sizes():
    """The fleet space's committed set: a trained cell it lacks is its base scenario alone; the fleet
    networks add every cell of the set, the untrained sizes marked; the fixed networks only their own."""
    fixed = report_cells(STATIC, "fleet", CELLS, "fixed")
    assert [(r["cell"], r["trained"], len(s)) for r, s in fixed] == [("8x8_u2", True, 1), ("10x10_u2", True, 1)]
    assert fixed[0][1][0] == fleet_params(8, 2, STATIC) and "base scenario" in fixed[0][0]["scenarios"]
    anywhere = report_cells(STATIC, "fleet", CELLS, "fleet")
    rows = {r["cell"]: (r, s) for r, s in anywhere}
    assert len(anywhere) == 2 + 15 and [r["cell"] for r, _ in anywhere[:2]] == ["8x8_u2", "10x10_u2"]
    rec, scen = rows["48x48_u5"]
    assert not rec["trained"] and len(scen) == 64 and "fleet_eval.json" in rec["scenarios"]
    assert {(s.height, s.num_uavs, s.max_steps) for s in scen} == {(48, 5, 90)}
    assert report_cells(get_preset("paper").env, "spread") == []  # a run of one size: no cells


@pytest.fixture
def tiny_set(tmp_path, monkeypatch):
    """The fleet space's evaluation set replaced by a tiny set over sizes."""
    cells = [{"side": s, "num_uavs": u, "trained": (s, u) in CELLS, "env": cell_env(fleet_params(s, u, STATIC)),
              "scenarios": e} for (s, u), e in SET_ENTRIES.items()]
    path = tmp_path / "tiny_eval.json"
    path.write_text(json.dumps({"space": "fleet", "cells": cells}))
    real = scenarios.space_eval_file
    monkeypatch.setattr(scenarios, "space_eval_file", lambda space: path if space == "fleet" else real(space))
    return path


def fixed_heading_policy(w, state, env):
    """A policy of no network: every UAV's logits w [3], its unavailable actions masked."""
    return masked_logits(jnp.broadcast_to(w, (env.num_uavs, 3)), available_actions(state, env))


def test_a_run_over_sizes_reports_every_cell_and_eval_gives_the_same_table(tiny_set, tmp_path, monkeypatch, capsys):
    """Two members (straight on, always left) stand in for a run trained on (8, 2): the report and
    `eval --run` of its directory fly the same cells with the same key (tracks.png left out: 2 s a
    plot, test_viz's)."""
    from oc_mappo_jax.cli.main import main
    from oc_mappo_jax.cli.train_cmd import print_summary
    from oc_mappo_jax.training import loop
    from oc_mappo_jax.training.programs import Algorithm

    monkeypatch.setattr(tracks, "plot_tracks", lambda path, *a, **k: path.touch())
    config = TrainConfig(env=fleet_params(8, 2, STATIC), scenario_space="fleet", train_cells=CELLS[:1], num_seeds=2,
                         eval_envs=2, eval_walks=20, **TINY)
    algo = Algorithm(init_seeds=None, update=None, logits_fn=fixed_heading_policy, policy_params=lambda s: s,
                     sampled_eval=False, extra={}).with_maker()
    state = jnp.asarray([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    best = {"params": state, "update": np.zeros(2, np.int32)}
    labels = [{"seed_index": 0}, {"seed_index": 1}]
    run = tmp_path / "run"
    run.mkdir()
    monkeypatch.setattr(report_mod, "BEAM_MAX_UAVS", 1)  # no beam: its figures are test_report's
    summary = report_over_sizes(config, algo, state, best, run, 3, labels)  # seed 3: eval's key below
    rows = summary["cells"]
    assert [(r["cell"], r["trained"], r["num_scenarios"]) for r in rows] == [("8x8_u2", True, 2), ("6x6_u2", False, 1)]
    assert summary["headline_cell"] == "8x8_u2"  # the run's padded shapes' own cell: the top level
    assert summary["detection_prob_predicted"] == rows[0]["detection_prob_predicted"]
    assert (run / "plans.jsonl").is_file() and (run / "cells" / "6x6_u2" / "tracks.png").is_file()
    assert summary["yardsticks"]["num_scenarios"] == 2 and "beam" not in summary["yardsticks"]
    for r in rows:
        assert 0 < r["detection_prob_predicted"] < 1 and r["separation_violations"] >= 0 and r["beam"] is None
        assert r["detection_prob_predicted"] == r["per_seed_predicted"][0] != r["per_seed_predicted"][1]
    # each cell at its own size: greedy on the cell's own scenarios, the policy's P its own episodes'
    scen8 = [scenarios.apply_overrides(fleet_params(8, 2, STATIC), e, "t") for e in SET_ENTRIES[(8, 2)]]
    assert rows[0]["greedy"] == yardsticks(scen8, beam=False)["greedy"]["detection_prob_predicted"]
    plans = [json.loads(x) for x in (run / "plans.jsonl").read_text().splitlines()]
    assert len(plans) == 2 and np.mean([p["detection_prob_predicted"] for p in plans]) == pytest.approx(
        rows[0]["detection_prob_predicted"], abs=1e-6)
    assert len(plans[0]["actions"]) == 15  # the 8x8 cell's own horizon
    untrained = json.loads((run / "cells" / "6x6_u2" / "plans.jsonl").read_text())
    assert len(untrained["actions"]) == 11 and np.shape(untrained["actions"])[1] == 2
    summary.update(env_steps=0, wall_s=0.0)
    print_summary(summary, "done")
    table = capsys.readouterr().out
    assert "cell by cell" in table and "6x6_u2" in table and table.count(" yes ") == 1

    (run / "config.json").write_text(json.dumps({"train": config.to_dict(), "seed": 3}))
    meta = {"labels": labels, "seed": 3, "update": 0}
    monkeypatch.setattr(loop, "load_run", lambda d: (config, algo, (state, best), meta))
    assert main(["eval", "--run", str(run), "--out", str(tmp_path / "ev")]) == 0
    assert "6x6_u2" in capsys.readouterr().out
    again = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert again["cells"] == rows and again["headline_cell"] == "8x8_u2"


def test_bench_train_takes_the_network():
    from oc_mappo_jax.cli.bench_cmd import train_config
    from oc_mappo_jax.cli.main import build_parser

    args = build_parser().parse_args(["bench", "train", "--preset", "quick", "--network", "fleet"])
    assert train_config(args).network == "fleet"
    args = build_parser().parse_args(["bench", "train", "--preset", "quick"])
    assert train_config(args).network == "fixed"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["bench", "hostloop", "--network", "fleet"])

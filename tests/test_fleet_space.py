"""The `fleet` scenario space: its formation (the paper's L for 3 UAVs) and horizon, its committed
sets (what their recorded seeds draw, every cell full and stratified), `eval` over a set over sizes
cell by cell, and what `--lookahead end` flies for a fleet."""

import json

import jax.numpy as jnp
import pytest

from oc_mappo_jax.cli.main import main
from oc_mappo_jax.env import EnvParams, detection_probability, get_preset, rollout
from oc_mappo_jax.env.presets import (ACCEPTED_SIDES, ACCEPTED_UAVS, FLEET_UNTRAINED, check_fleet_size, fleet_cells,
                                      fleet_formation, fleet_horizon, fleet_params)
from oc_mappo_jax.planners.lookahead import BY_AGENT, resolve_end
from oc_mappo_jax.scenarios import (FLEET_PER_STRATUM, cell_env, cell_seed, draw_strata, load_cells, load_scenarios,
                                    space_eval_file, space_validation_file, stratum_of)

SETS = {"eval": space_eval_file("fleet"), "validation": space_validation_file("fleet")}


def test_formation_is_a_line_along_the_edge_with_the_last_uav_stepped_in():
    assert fleet_formation(3) == (EnvParams().uav_starts, EnvParams().uav_headings)  # the paper's L
    assert fleet_formation(2)[0] == ((0, 0), (0, 2))
    assert fleet_formation(5)[0] == ((0, 0), (0, 2), (0, 4), (0, 6), (2, 0))
    assert [fleet_horizon(s) for s in (16, 20, 28, 32, 40, 48)] == [30, 38, 53, 60, 75, 90]  # half up
    assert fleet_params(32, 3) == get_preset("anywhere").env == get_preset("fleet").env
    p = fleet_params(48, 5)
    assert (p.height, p.width, p.num_uavs, p.max_steps) == (48, 48, 5, 90)
    assert [(s, u) for s, u in fleet_cells()] == [(s, u) for s in (20, 24, 32, 40) for u in (2, 3, 4)]
    for side, u in [*fleet_cells(), *FLEET_UNTRAINED]:
        check_fleet_size(side, side, u)  # every evaluated size is accepted
    for h, w, u, flag in ((ACCEPTED_SIDES[1] + 1, 32, 3, "--height"), (32, ACCEPTED_SIDES[0] - 1, 3, "--width"),
                          (32, 32, ACCEPTED_UAVS[1] + 1, "--num-uavs"), (32, 32, 1, "--num-uavs")):
        with pytest.raises(ValueError, match=f"^{flag}.*accepted range"):
            check_fleet_size(h, w, u)


def _formation_ok(entry: dict, side: int, u: int) -> bool:
    """A corner draw (diagonal headings) is the formation mirrored; an edge draw has its line of
    UAVs (all but the stepped-in one) on one edge, 2 apart, every UAV headed straight in."""
    starts, heads = entry["uav_starts"], entry["uav_headings"]
    line = starts[:-1] if u >= 3 else starts
    if heads[0] % 2 == 1:
        rows, cols = {r for r, _ in starts}, {c for _, c in starts}
        return rows <= {0, 2, side - 1, side - 3} and cols <= {0, 2, 4, 6, side - 1, side - 3, side - 5, side - 7}
    for axis in (0, 1):
        fixed = {p[axis] for p in line}
        moving = sorted(p[1 - axis] for p in line)
        if fixed <= {0, side - 1} and len(fixed) == 1 and all(b - a == 2 for a, b in zip(moving, moving[1:])):
            return len(set(heads)) == 1
    return False


@pytest.mark.parametrize("which", ["eval", "validation"])
def test_committed_sets_hold_every_cell_stratified(which):
    obj = json.loads(SETS[which].read_text())
    per = FLEET_PER_STRATUM[which]
    assert [(c["side"], c["num_uavs"]) for c in obj["cells"]] == fleet_cells(untrained=True)
    for c in obj["cells"]:
        side, u = c["side"], c["num_uavs"]
        base = fleet_params(side, u)
        assert c["trained"] == ((side, u) not in FLEET_UNTRAINED)
        assert c["env"] == cell_env(base) and c["seed"] == cell_seed(obj["seed"], side, u)
        got = [stratum_of(e, base) for e in c["scenarios"]]
        assert got == [i for i in range(4) for _ in range(per)]  # 4 strata, in order
        assert all(_formation_ok(e, side, u) for e in c["scenarios"]), (side, u)
        assert all(0 <= e["time_since_lost"] <= 12 for e in c["scenarios"])
    cells = load_cells(SETS[which], get_preset("fleet").env)  # every scenario a valid EnvParams of its cell
    assert [len(s) for _, s in cells] == [4 * per] * len(obj["cells"])
    assert all(s.separation == "shield" and s.height == c["side"] for c, ss in cells for s in ss)


def test_committed_sets_are_their_recorded_draws_and_disjoint():
    e, v = (json.loads(SETS[w].read_text()) for w in ("eval", "validation"))
    assert e["seed"] != v["seed"]
    for obj, which, (side, u) in ((e, "eval", (16, 2)), (v, "validation", (20, 2))):  # the cheapest to draw again
        c = next(c for c in obj["cells"] if (c["side"], c["num_uavs"]) == (side, u))
        drawn = draw_strata(fleet_params(side, u), "fleet", FLEET_PER_STRATUM[which], c["seed"],
                            f"fleet_params({side}, {u})")
        assert {k: c[k] for k in drawn if k in c} == {k: drawn[k] for k in drawn if k in c}
        assert c["drawn_by"] == drawn["drawn_by"] and c["scenarios"] == drawn["scenarios"]
    for ce, cv in zip(e["cells"], v["cells"]):
        assert not {json.dumps(x) for x in ce["scenarios"]} & {json.dumps(x) for x in cv["scenarios"]}


def test_a_base_of_one_size_reads_its_own_cell():
    scen = load_scenarios(SETS["eval"], fleet_params(16, 2))
    assert len(scen) == 64 and scen[0].height == 16 and scen[0].max_steps == 30
    paper = load_scenarios(SETS["eval"], EnvParams())  # the (32, 3) cell, on the penalty separation
    assert len(paper) == 64 and paper[0].separation == "penalty" and paper[0].num_uavs == 3
    with pytest.raises(ValueError, match="no cell of the base's 8x8") as e:
        load_scenarios(SETS["eval"], EnvParams(height=8, width=8, target_start=(5, 5)))
    assert "\n" not in str(e.value)


def test_end_rollout_is_agent_by_agent_above_three_uavs():
    assert [resolve_end("end", 0, u) for u in (2, 3, 4, 5)] == ["end", "end", BY_AGENT, BY_AGENT]
    assert resolve_end("end", 9, 4) == "end"  # picked candidates are rolled as given
    assert resolve_end("end-joint", 0, 5) == "end" and resolve_end(BY_AGENT, 0, 2) == BY_AGENT
    assert resolve_end(2, 0, 5) == 2


def _tiny_cells(path):
    """A set over sizes of two tiny cells (8x8 with 2 UAVs, 10x10 with 3; 6 steps), two scenarios each."""
    cells = []
    for side, u, scen in ((8, 2, [{"target_start": [5, 5]}, {"target_start": [2, 6], "time_since_lost": 2}]),
                          (10, 3, [{"target_start": [6, 6]}, {"target_start": [7, 2], "time_since_lost": 1}])):
        cells.append({"side": side, "num_uavs": u, "trained": side == 8,
                      "env": {**cell_env(fleet_params(side, u)), "max_steps": 6}, "scenarios": scen})
    path.write_text(json.dumps({"space": "tiny", "cells": cells}))
    return path


def test_eval_flies_a_cell_at_its_own_size(tmp_path, capsys):
    path = _tiny_cells(tmp_path / "cells.json")
    out = tmp_path / "e"
    assert main(["eval", "--policy", "greedy", "--lookahead", "1", "--scenarios", str(path), "--cells", "10,3",
                 "--num-walks", "10", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    (row,) = summary["cells"]
    assert (row["cell"], row["trained"], row["num_scenarios"]) == ("10x10_u3", False, 2)
    lines = [json.loads(x) for x in (out / "cells" / "10x10_u3" / "plans.jsonl").read_text().splitlines()]
    ps = []
    for line in lines:  # the cell's plans, re-scored at the cell's own size
        params = EnvParams.from_dict(line["scenario"])
        assert (params.height, params.num_uavs, params.max_steps) == (10, 3, 6)
        ps.append(float(detection_probability(rollout(params, jnp.asarray(line["actions"], jnp.int32)))))
    assert sum(ps) / len(ps) == pytest.approx(row["detection_prob_predicted"], abs=1e-5)
    assert summary["detection_prob_predicted"] == row["detection_prob_predicted"]
    assert "10x10_u3 (untrained)" in capsys.readouterr().out


def test_eval_reads_a_set_over_sizes_cell_by_cell(tmp_path, capsys, monkeypatch):
    """Each cell goes to the planner's evaluation at its own sizes, in order, and the rows pool by
    scenario count (a stand-in evaluation: the compiles are the test above's)."""
    from oc_mappo_jax.cli import eval_cmd
    from oc_mappo_jax.cli.common import env_from_args
    from oc_mappo_jax.training import runs

    seen = []

    def fake(ns, held):
        out = held.enter_context(runs.claimed_out_dir(ns.out))
        params, spread = env_from_args(ns)
        scen, _ = eval_cmd._scenarios(ns, params, spread, "fleet")
        seen.append((params.height, params.num_uavs, params.max_steps, len(scen), scen[-1].time_since_lost))
        fig = {"detection_prob_predicted": params.height / 100, "detection_prob_monte_carlo": params.height / 100,
               "stderr": 0.01 * params.num_uavs, "separation_violations": 0.0, "shielded_steps": 0.0,
               "num_scenarios": len(scen)}
        return out, fig, {"policy": ns.policy}, 1, "stand-in planner"

    monkeypatch.setattr(eval_cmd, "_eval_policy", fake)
    path = _tiny_cells(tmp_path / "cells.json")
    assert main(["eval", "--policy", "greedy", "--scenarios", str(path), "--cells", "10,3;8,2",
                 "--out", str(tmp_path / "a")]) == 0
    assert seen == [(10, 3, 6, 2, 1), (8, 2, 6, 2, 2)]  # in --cells' order, each at its sizes
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert [r["cell"] for r in summary["cells"]] == ["10x10_u3", "8x8_u2"]
    assert summary["detection_prob_predicted"] == pytest.approx(0.09)
    assert summary["stderr"] == pytest.approx(((2 * 0.03) ** 2 + (2 * 0.02) ** 2) ** 0.5 / 4)
    seen.clear()
    assert main(["eval", "--policy", "greedy", "--preset", "fleet", "--cells", "48,5;16,2",
                 "--out", str(tmp_path / "b")]) == 0  # the preset's space's committed set
    assert [x[:4] for x in seen] == [(48, 5, 90, 64), (16, 2, 30, 64)]


def test_eval_over_sizes_refuses_in_one_line(tmp_path, capsys):
    path = _tiny_cells(tmp_path / "cells.json")
    # one-line errors: a cell the set lacks, a size flag beside a set over sizes, --cells without a set
    for extra, msg in ((["--scenarios", str(path), "--cells", "12,2"], "--cells: " + str(path) + " holds no cell"),
                       (["--scenarios", str(path), "--height", "8"], "--height: a set over sizes"),
                       (["--cells", "8,2"], "--cells: picks cells of a set over sizes")):
        assert main(["eval", "--policy", "lawnmower", *extra, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1, err
    with pytest.raises(SystemExit):
        main(["eval", "--policy", "lawnmower", "--scenarios", str(path), "--cells", "8;2", "--out", str(tmp_path)])
    assert "expected 'SIDE,U;SIDE,U'" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()

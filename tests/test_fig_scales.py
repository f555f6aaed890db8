"""The figure scripts' scales and run cache (experiments/fig_common.py) without training: the
paper-cpu scale is the paper's scenario, a cached run is found by its settings whatever their
order, and Figs. 11-12's scenario lists hold what their panels read."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from oc_mappo_jax.env import get_preset

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "experiments"))

import fig_common as fc  # noqa: E402


def test_canonical_ignores_order_and_where_the_progress_goes():
    a = ["train", "--preset", "paper", "--num-seeds", "3", "--no-progress", "--log-every", "5"]
    b = ["train", "--log-every", "5", "--num-seeds", "3", "--preset", "paper"]
    assert fc.canonical(a) == fc.canonical(b)
    assert fc.canonical(b) != fc.canonical([*b, "--reward-mode", "sparse"])
    assert fc.canonical([*b, "--log-every", "7"]) == fc.canonical(["train", "--log-every", "7", "--num-seeds", "3",
                                                                   "--preset", "paper"])  # the last value counts


def test_cached_reuses_a_finished_run_of_the_same_settings_and_never_a_half_written_one(tmp_path, monkeypatch):
    calls = []

    def fake_oc(argv):
        out = Path(argv[argv.index("--out") + 1])
        out.mkdir(parents=True)
        (out / "summary.json").write_text("{}")
        calls.append(argv)

    monkeypatch.setattr(fc, "oc", fake_oc)
    first = fc.cached(tmp_path, "a", ["eval", "--policy", "greedy", "--preset", "paper"])
    assert fc.cached(tmp_path, "b", ["eval", "--preset", "paper", "--policy", "greedy", "--no-progress"]) == first
    assert len(calls) == 1
    half = tmp_path / "c"
    half.mkdir()
    (half / "command.json").write_text('["eval", "--policy", "beam", "--preset", "paper"]')  # no summary.json
    assert fc.cached(tmp_path, "d", ["eval", "--policy", "beam", "--preset", "paper"]) == tmp_path / "d"
    assert len(calls) == 2


@pytest.mark.parametrize("name", ["fig06_oc_vs_sparse", "fig08_envs_fixed", "fig09_envs_various",
                                  "fig10_d3qn_vs_mappo"])
def test_paper_cpu_is_the_papers_scenario_at_three_seeds(name):
    import importlib

    sc = importlib.import_module(name).SCALES["paper-cpu"]
    env = get_preset(sc["preset"]).env
    assert (env.height, env.width, env.num_uavs, env.max_steps) == (32, 32, 3, 60)
    assert sc["seeds"] == 3 and sc["expect"]


def test_a_script_without_the_scale_refuses_it_in_one_line(capsys):
    import fig_beyond_paper

    with pytest.raises(SystemExit) as e:
        fig_beyond_paper.main(["--scale", "paper-cpu"])
    assert e.value.code == 2 and "invalid choice: 'paper-cpu'" in capsys.readouterr().err


def test_fig8_equalised_learner_has_the_small_learners_gradient_steps_on_the_same_data():
    import fig08_envs_fixed as f8

    sc = f8.SCALES["paper-cpu"]
    assert f8.learners(sc) == ("large", "small", "large_eq", "large_upd")
    (envs_l, rounds_l, upd_l), (envs_s, rounds_s, upd_s) = sc["large"], sc["small"]
    t = get_preset("paper").env.max_steps
    assert abs(envs_l * rounds_l * upd_l - envs_s * rounds_s * upd_s) / (envs_s * rounds_s * upd_s) < 0.01  # env-steps
    steps_eq, steps_small = upd_l * 4 * sc["equalised"], upd_s * 4 * 8
    assert abs(steps_eq - steps_small) / steps_small < 0.05
    # minibatches of about the same size
    mb_eq, mb_small = envs_l * rounds_l * t / sc["equalised"], envs_s * rounds_s * t / 8
    assert abs(mb_eq - mb_small) / mb_small < 0.05


def test_fig11_12_scenario_lists_hold_the_heatmap_then_the_time_panel():
    import fig11_12_offsets_heatmap as f11

    base = get_preset("various").env
    sc = f11.SCALES["paper-cpu"]
    axis, heat, entries = f11.scenario_lists(base, sc)
    assert axis == list(range(-8, 9, 2)) and len(heat) == 81  # (20, 20) +-8 stays on the 32x32 grid
    assert entries[:81] == [{"target_start": [r, c]} for _, _, r, c in heat]
    panel = f11.time_panel(base, sc, heat, entries)
    assert sorted(panel) == list(sc["times"]) and len(entries) == 81 + 9 * (len(sc["times"]) - 1)
    for t, idx in panel.items():
        starts = {tuple(entries[i]["target_start"]) for i in idx}
        assert len(idx) == 9 and starts == {(20 + dr, 20 + dc) for dr in (-8, 0, 8) for dc in (-8, 0, 8)}
        assert all(entries[i].get("time_since_lost", base.time_since_lost) == t for i in idx)
    assert len(set(map(str, entries))) == len(entries)  # no scenario twice


def test_fig11_12_gain_is_the_ratio_of_the_means_beside_the_per_scenario_ratios():
    import fig11_12_offsets_heatmap as f11

    g = f11.gains(np.array([0.9, 0.6]), np.array([0.6, 0.6]))
    assert g["pct"] == pytest.approx(25.0) and g["points"] == pytest.approx(0.15)
    g = f11.gains(np.array([0.5, 0.1]), np.array([0.6, 0.01]))  # one near-zero denominator swings the other
    assert g["pct"] < 0 < g["pct_per_scenario"]


def test_fig8_continued_learner_is_a_copy_resumed_to_more_updates_and_reused(tmp_path, monkeypatch):
    import json

    import fig08_envs_fixed as f8

    run = tmp_path / "paper_n768x1"
    (run / "checkpoints").mkdir(parents=True)
    for name, text in (("config.json", '{"train": {"num_updates": 12}}'), ("summary.json", "{}"),
                       ("writer.lock", "1"), ("command.json", '["train"]'), ("checkpoints/12", "weights")):
        (run / name).write_text(text)
    calls = []

    def fake_oc(argv):  # what `train --resume DIR --num-updates N` leaves: its config, then summary.json
        out = Path(argv[argv.index("--resume") + 1])
        assert not (out / "summary.json").exists() and not (out / "writer.lock").exists()
        assert (out / "checkpoints" / "12").read_text() == "weights"
        (out / "config.json").write_text(json.dumps({"train": {"num_updates": int(argv[-1])}}))
        (out / "summary.json").write_text("{}")
        calls.append(argv)

    monkeypatch.setattr(fc, "oc", fake_oc)
    out = f8.continued(run, 23)
    assert out == tmp_path / "paper_n768x1_to23" and calls == [["train", "--resume", str(out), "--num-updates", "23"]]
    assert json.loads((out / "command.json").read_text())[0] == "continue"  # never taken for a `train` run
    assert f8.continued(run, 23) == out and len(calls) == 1  # finished: reused
    (out / "summary.json").unlink()  # a half-written continuation is made again
    assert f8.continued(run, 23) == out and len(calls) == 2


def test_square_starts_are_the_lattice_of_starts_on_the_grid_row_major():
    base = get_preset("paper").env.replace(target_start=(2, 30))  # near a corner of the 32x32 grid
    lattice = [(r, c) for r in range(2 - 8, 2 + 9, 2) for c in range(30 - 8, 30 + 9, 2) if 0 <= r < 32 and 0 <= c < 32]
    assert fc.square_starts(base, 8, 2) == lattice
    assert fc.square_starts(base.replace(target_start=(0, 31)), 1) == [(0, 30), (0, 31), (1, 30), (1, 31)]


def test_the_results_writer_records_paths_relative_to_the_repo_and_refuses_others_there(tmp_path):
    inside = str(fc.ROOT / "runs" / "x")
    data = {"run": inside, "command": f"python experiments/s.py --run {inside} --reuse a={inside}", "p": "1/2"}
    assert fc.repo_relative(data) == {"run": "runs/x", "p": "1/2",
                                      "command": "python experiments/s.py --run runs/x --reuse a=runs/x"}
    outside = {"run": str(tmp_path / "run")}
    with pytest.raises(SystemExit, match="outside the repository"):
        fc.write_results(fc.RESULTS / "never_written.json", outside)
    assert not (fc.RESULTS / "never_written.json").exists()
    fc.write_results(tmp_path / "r.json", outside)  # scratch results elsewhere keep their paths
    assert json.loads((tmp_path / "r.json").read_text()) == outside

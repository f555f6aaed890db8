"""Every figure script of experiments/ runs end to end on the tiny `--scale smoke` budget, writes
its PNG and its JSON (configs, seeds, command, claims), and the results page is generated from
that JSON. The scripts share one work directory, so a training run with the same command is made
once (the smoke scale gives them all the same shapes: four scripts use one trained run)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from oc_mappo_jax.env import get_preset

EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"
sys.path.insert(0, str(EXPERIMENTS))

# in this order: later scripts reuse the runs of earlier ones
SCRIPTS = ["fig06_oc_vs_sparse", "fig08_envs_fixed", "fig09_envs_various", "fig07_predicted_vs_mc",
           "fig11_12_offsets_heatmap", "fig10_d3qn_vs_mappo", "fig_beyond_paper"]


@pytest.fixture(scope="module")
def dirs(tmp_path_factory):
    root = tmp_path_factory.mktemp("experiments")
    return root / "work", root / "results"


def _module(name):
    import importlib

    return importlib.import_module(name)


@pytest.mark.parametrize("name", SCRIPTS)
def test_help(name, capsys):
    with pytest.raises(SystemExit) as e:
        _module(name).main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "--scale" in out and "default budget" in out


@pytest.mark.slow
@pytest.mark.timeout(900)  # one test, so the scripts share their runs: ~3 trainings and ~8 evaluations in all
def test_each_script_writes_its_figure_and_json(dirs):
    work, results = dirs
    for name in SCRIPTS:
        assert _module(name).main(["--scale", "smoke", "--work", str(work), "--out-dir", str(results)]) == 0, name
        png, js = results / f"{name}.png", results / f"{name}.json"
        assert png.is_file() and png.read_bytes()[:4] == b"\x89PNG", name
        d = json.loads(js.read_text())
        assert d["figure"] == name and d["scale"] == "smoke"
        assert d["command"].startswith(f"python experiments/{name}.py")
        assert d["claims"] and all({"claim", "paper", "ours", "agree", "by"} <= set(c) for c in d["claims"]), name
        assert any(k in d for k in ("configs", "agent_config")), name
    # Fig. 10's MAPPO is Fig. 6's run, and Figs. 8 and 9 share theirs at this scale: trained once
    trained = [p.parent for p in work.glob("**/command.json") if json.loads(p.read_text())[0] == "train"]
    assert len(trained) == 4, trained  # OC (shared, also beyond_paper's default), sparse, D3QN short and long
    f11 = json.loads((results / "fig11_12_offsets_heatmap.json").read_text())
    assert set(f11["per_scenario"]) == {"mappo", "lookahead", "specialist", "ga_once", "greedy", "ga_replanned",
                                        "beam", "lawnmower", "best_known"}
    assert set(f11["breaches_per_episode"]) == set(f11["per_scenario"])
    assert all(len(v) == len(f11["scenarios"]) for v in f11["per_scenario"].values())
    # the best-known plan is the best planner's, scenario by scenario
    best = np.max([f11["per_scenario"][m] for m in ("greedy", "beam", "ga_replanned")], 0)
    assert f11["per_scenario"]["best_known"] == best.tolist() and f11["vs_best_known"]["best_known"] == 0
    assert all(f11["vs_best_known"][m] <= 0 for m in ("greedy", "beam", "ga_replanned", "lawnmower", "ga_once"))
    # the time panel: the scale's times, each on the same starts
    panel = f11["time_panel"]
    assert sorted(map(int, panel)) == [0, 4] and len({len(v) for v in panel.values()}) == 1
    assert all(f11["scenarios"][i]["time_since_lost"] == int(t) for t, idx in panel.items() for i in idx)
    i0 = f11["scenarios"].index({"target_start": list(get_preset("quick").env.target_start)})
    # at the unshifted start the GA planned once flies the re-planned GA's own plan: the same P
    assert f11["per_scenario"]["ga_once"][i0] == f11["per_scenario"]["ga_replanned"][i0]

    import make_readme

    page = results.parent / "README.md"
    assert make_readme.main(["--results", str(results), "--out", str(page)]) == 0
    text = page.read_text()
    for name in SCRIPTS:
        assert f"results/{name}.png" in text and f"python experiments/{name}.py" in text
    for other in ("baselines_table.py", "learning_curves.py", "sweeps/", "probes/"):
        assert other in text
    # every other script in experiments/ is listed too, whoever added it
    for p in EXPERIMENTS.iterdir():
        if p.suffix in (".py", ".sh") and not p.name.startswith(("fig", "_")) and p.name != "make_readme.py":
            assert f"`{p.name}`" in text, p.name


def test_readme_lists_a_missing_figure_with_its_command(tmp_path):
    import make_readme

    text = make_readme.page(tmp_path)
    assert "not produced yet" in text.lower() and "python experiments/fig07_predicted_vs_mc.py" in text


def test_committed_page_is_generated_from_the_committed_json():
    import make_readme

    # the figures' part (the list of other scripts follows the directory, which others may extend)
    cut = "## Our figures against the paper's claims"
    committed = (EXPERIMENTS / "README.md").read_text()
    assert cut in committed
    assert committed.split(cut)[1] == make_readme.page(EXPERIMENTS / "results").split(cut)[1]

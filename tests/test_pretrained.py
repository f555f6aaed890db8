"""The policies shipped in pretrained/ load with no training and fly what their reports say:
load_policy's plan on the recorded scenario scores the recorded P, `eval --run` takes them with
a scenario file, and `render` draws them."""

import json
from pathlib import Path

import jax
import pytest

from oc_mappo_jax import load_policy
from oc_mappo_jax.cli.main import main
from oc_mappo_jax.env import EnvParams, detection_probability
from oc_mappo_jax.planners import run_policy
from oc_mappo_jax.training import runs

PRETRAINED = Path(__file__).resolve().parent.parent / "pretrained"
SHIPPED = sorted(p for p in PRETRAINED.iterdir() if (p / "config.json").is_file())


def test_the_paper_policy_is_shipped():
    assert "paper" in {p.name for p in SHIPPED}


@pytest.mark.parametrize("run", SHIPPED, ids=lambda p: p.name)
def test_load_policy_flies_the_recorded_figure(run):
    summary, plan = runs.read_json(run / "summary.json"), runs.read_json(run / "plan.json")
    assert runs.is_complete(run) and summary["separation_violations"] == 0
    params = EnvParams.from_dict(plan["scenario"])
    policy = load_policy(run)
    actions, traj = jax.jit(lambda k: run_policy(policy, params, k))(jax.random.PRNGKey(0))
    assert actions.tolist() == plan["actions"]
    assert float(detection_probability(traj)) == pytest.approx(plan["detection_prob_predicted"], abs=1e-5)
    assert plan["detection_prob_predicted"] == pytest.approx(runs.read_plans(run / "plans.jsonl")[0][
        "detection_prob_predicted"])


def test_eval_and_render_take_the_paper_policy(tmp_path):
    run = PRETRAINED / "paper"
    scen = tmp_path / "two.json"
    scen.write_text(json.dumps([{"target_start": [20, 20]}, {"target_start": [16, 24], "time_since_lost": 4}]))
    out = tmp_path / "eval"
    assert main(["eval", "--run", str(run), "--scenarios", str(scen), "--num-walks", "50", "--out", str(out)]) == 0
    lines = runs.read_plans(out / "plans.jsonl")
    assert [x["scenario"]["target_start"] for x in lines] == [[20, 20], [16, 24]]
    assert lines[0]["actions"] == runs.read_json(run / "plan.json")["actions"]  # the same policy, the same plan
    png = tmp_path / "last.png"
    assert main(["render", str(out), "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"

"""Evaluation that cannot flatter: scenario lists (overrides, --scenarios, the +-spread square),
plans.jsonl re-scored by rollout, the same list for every method, train summary == eval --run,
stderr over members and scenarios, and resume with changed options."""

import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.training import runs
from oc_mappo_jax.cli.main import main
from oc_mappo_jax.env import EnvParams, detection_probability, rollout
from oc_mappo_jax.evaluate import mean_stderr
from oc_mappo_jax.scenarios import default_scenarios, spread_starts

from helpers import TINY_FLAGS

# the tiny scenario alone (no training flags): 8x8, 2 UAVs, 8 steps
ENV_FLAGS = TINY_FLAGS[:TINY_FLAGS.index("--num-envs")]
TWO = [{"target_start": [2, 6]}, {"target_start": [6, 3], "time_since_lost": 3}]


def _rescore(lines):
    """Every plans.jsonl line re-scored with rollout: its P comes back."""
    for line in lines:
        params = EnvParams.from_dict(line["scenario"])
        p = float(detection_probability(rollout(params, jnp.asarray(line["actions"], jnp.int32))))
        assert p == pytest.approx(line["detection_prob_predicted"], abs=1e-5)


@pytest.fixture()
def trained(two_seed_run):
    return two_seed_run  # conftest.py's: one tiny two-seed run trained on the +-1 square (9 starts)


@pytest.fixture()
def two_file(tmp_path):
    path = tmp_path / "two.json"
    path.write_text(json.dumps(TWO))
    return path


def test_spread_square_is_every_start_once():
    p = EnvParams()  # target (20, 20) on 32 x 32
    starts = spread_starts(p, 6)
    assert len(starts) == 169 and starts[0] == (20, 20)
    assert set(starts) == {(r, c) for r in range(14, 27) for c in range(14, 27)}
    scen = default_scenarios(p, 6)
    assert [tuple(s.target_start) for s in scen] == starts and scen[5].time_since_lost == p.time_since_lost
    corner = spread_starts(p.replace(target_start=(2, 30)), 6)  # clipped to the grid, no duplicates
    assert len(corner) == len(set(corner)) == 9 * 8 and corner[0] == (2, 30)
    assert set(corner) == {(r, c) for r in range(0, 9) for c in range(24, 32)}
    assert default_scenarios(p, 0) == [p]


def test_stderr_counts_scenarios_and_members():
    rng = np.random.default_rng(0)
    x = rng.uniform(0.2, 0.9, (1, 50))
    v = np.full((1, 50), 1e-4)
    assert mean_stderr(x, v) == pytest.approx(np.sqrt(x.var(ddof=1) / 50))  # scenario spread dominates
    assert mean_stderr(np.full((1, 50), 0.5), v) == pytest.approx(np.sqrt(v.sum()) / 50)  # walk noise only
    assert mean_stderr(np.full((1, 1), 0.5), np.full((1, 1), 4e-4)) == pytest.approx(0.02)
    # crossed members x scenarios: the estimate matches the real spread of the grand mean
    k, n, reps = 4, 30, 3000
    a = rng.normal(0, 0.05, (reps, k, 1))
    b = rng.normal(0, 0.10, (reps, 1, n))  # the same scenarios for every member, drawn anew per replicate
    x = 0.5 + a + b + rng.normal(0, 0.03, (reps, k, n))
    est = np.mean([mean_stderr(t) ** 2 for t in x])
    assert est == pytest.approx(x.mean((1, 2)).var(), rel=0.1)


def test_bad_scenarios_are_one_line_errors(tmp_path, capsys, trained):
    cases = [("missing.json", None, "cannot read"), ("bad.json", "[{", "not valid JSON"),
             ("dict.json", '{"target_start": [1, 1]}', "non-empty JSON list"),
             ("unknown.json", '[{"target_start": [1, 1], "colour": 3}]', "colour"),
             ("off.json", '[{"target_start": [1, 1]}, {"target_start": [9, 1]}]', "entry 1: EnvParams.target_start"),
             ("static.json", '[{"max_steps": 5}]', "EnvParams.max_steps")]
    for name, text, msg in cases:
        path = tmp_path / name
        if text is not None:
            path.write_text(text)
        assert main(["eval", "--policy", "random", *ENV_FLAGS, "--scenarios", str(path),
                     "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1, err
    # a trained network's input shapes cannot change; what keeps them can
    assert main(["eval", "--run", str(trained), "--height", "16", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "EnvParams.height" in err and err.count("\n") == 1
    assert main(["eval", "--run", str(trained), "--num-uavs", "3", "--uav-starts", "0,0;0,3;0,6",
                 "--uav-headings", "1,1,1", "--out", str(tmp_path / "x")]) == 2
    assert "num_uavs" in capsys.readouterr().err
    # a size outside the accepted range is refused first, in one line; so is a set over sizes with no
    # cell the networks fly, and a cell of another size
    for flags, msg in ((["--height", "64"], "--height 64: outside the accepted range"),
                       (["--num-uavs", "6"], "--num-uavs 6: outside the accepted range"),
                       (["--scenarios", "fleet"], "the set over sizes has no such cell"),
                       (["--scenarios", "fleet", "--cells", "16,2"], "EnvParams.height")):
        assert main(["eval", "--run", str(trained), *flags, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1, err
    assert not (tmp_path / "x").exists()  # nothing half-written


def test_train_summary_and_eval_run_agree(tmp_path, trained):
    summary = runs.read_json(trained / "summary.json")
    assert summary["num_scenarios"] == 9 and summary["episodes_per_scenario"] == 1  # the +-1 square, once each
    train_lines = runs.read_plans(trained / "plans.jsonl")
    assert [tuple(x["scenario"]["target_start"]) for x in train_lines] == spread_starts(
        EnvParams.from_dict(train_lines[0]["scenario"]), 1)
    _rescore(train_lines)
    # the training loop kept its best policy by the same figure the report gives it
    rec = runs.MetricsLog(trained / "metrics.jsonl").read()
    evals = np.asarray([r["eval_detection_prob_predicted"] for r in rec])
    for i, m in enumerate(summary["per_seed"]):
        assert m["best"]["detection_prob_predicted"] == pytest.approx(evals[:, i].max(), abs=1e-5)
        assert m["detection_prob_predicted"] == pytest.approx(evals[-1, i], abs=1e-5)
    over = summary["over_seeds"]
    p = [m["detection_prob_monte_carlo"] for m in summary["per_seed"]]
    f = over["detection_prob_monte_carlo_last"]
    assert (f["mean"], f["min"], f["max"]) == pytest.approx((np.mean(p), min(p), max(p)))
    assert f["stderr"] > 0 and "per_episode" not in summary["per_seed"][0]

    ev = tmp_path / "eval"
    assert main(["eval", "--run", str(trained), "--out", str(ev)]) == 0
    again = runs.read_json(ev / "summary.json")
    assert runs.read_plans(ev / "plans.jsonl") == train_lines
    for key in ("detection_prob_predicted", "detection_prob_monte_carlo", "stderr", "separation_violations",
                "num_scenarios"):
        assert again[key] == summary[key], key
        for a, b in zip(again["per_seed"], summary["per_seed"]):
            assert a[key] == b[key] and a["best"][key] == b["best"][key] and a["stochastic"] == b["stochastic"]
    assert again["over_seeds"] == over

    # another member's best checkpoint, with a longer time since lost (outside the training set)
    ev2 = tmp_path / "eval2"
    assert main(["eval", "--run", str(trained), "--member", "1", "--checkpoint", "best", "--time-since-lost", "4",
                 "--out", str(ev2)]) == 0
    s2 = runs.read_json(ev2 / "summary.json")
    lines = runs.read_plans(ev2 / "plans.jsonl")
    assert {x["scenario"]["time_since_lost"] for x in lines} == {4} and len(lines) == 9
    _rescore(lines)
    assert s2["checkpoint"] == "best" and s2["seed_index"] == 1
    assert s2["detection_prob_predicted"] == s2["per_seed"][1]["best"]["detection_prob_predicted"]


def test_eval_run_lookahead_flies_the_argmax_at_k0_and_replans_safely_at_k2(tmp_path, capsys, trained):
    """`eval --run --lookahead K`: K = 0 is the run's own argmax plan, scenario for scenario; K = 2 over
    3 candidates writes plans that rollout re-scores and breaks no separation where the argmax does."""
    base, k0, k2 = (tmp_path / n for n in ("argmax", "k0", "k2"))
    assert main(["eval", "--run", str(trained), "--num-walks", "20", "--out", str(base)]) == 0
    assert main(["eval", "--run", str(trained), "--lookahead", "0", "--num-walks", "20", "--out", str(k0)]) == 0
    argmax = runs.read_plans(base / "plans.jsonl")
    plans0 = runs.read_plans(k0 / "plans.jsonl")
    assert [x["actions"] for x in plans0] == [x["actions"] for x in argmax] and len(plans0) == 9
    assert main(["eval", "--run", str(trained), "--lookahead", "2", "--candidates", "3", "--num-walks", "20",
                 "--out", str(k2)]) == 0
    s = runs.read_json(k2 / "summary.json")
    assert s["num_scenarios"] == 9
    assert (s["lookahead"], s["candidates"]) == (2, 3) and s["separation_violations"] == 0
    assert runs.read_json(base / "summary.json")["separation_violations"] > 0
    plans2 = runs.read_plans(k2 / "plans.jsonl")
    _rescore(plans2)
    assert [x["scenario"] for x in plans2] == [x["scenario"] for x in argmax]
    # greedy's joint action as one more candidate: its plans re-score too, and break nothing
    kp = tmp_path / "kp"
    assert main(["eval", "--run", str(trained), "--lookahead", "2", "--candidates", "1", "--propose", "greedy",
                 "--num-walks", "20", "--out", str(kp)]) == 0
    sp = runs.read_json(kp / "summary.json")
    assert sp["propose"] == "greedy" and sp["separation_violations"] == 0
    _rescore(runs.read_plans(kp / "plans.jsonl"))
    # the rollout to the end over every joint action: no critic, and it still breaks nothing
    ke = tmp_path / "ke"
    assert main(["eval", "--run", str(trained), "--lookahead", "end", "--num-walks", "20", "--out", str(ke)]) == 0
    se = runs.read_json(ke / "summary.json")
    assert (se["lookahead"], se["candidates"], se["separation_violations"]) == ("end", 9, 0)
    plans_end = runs.read_plans(ke / "plans.jsonl")
    _rescore(plans_end)
    # the same rollout in one's own code: load_policy flies the CLI's plan
    from oc_mappo_jax import load_policy
    from oc_mappo_jax.planners import run_policy

    policy = load_policy(trained, lookahead="end")
    params = EnvParams.from_dict(plans_end[0]["scenario"])
    actions, _ = jax.jit(lambda key: run_policy(policy, params, key))(jax.random.PRNGKey(0))
    assert actions.tolist() == plans_end[0]["actions"]
    with pytest.raises(ValueError, match="needs a MAPPO run's last checkpoint"):
        load_policy(trained, checkpoint="best", lookahead=2)
    # agent by agent: 2 + 2U = 6 joint actions rolled per decision, nothing broken; load_policy takes
    # it through the same check (the same policy as the CLI's, as for "end" above)
    kb = tmp_path / "kb"
    assert main(["eval", "--run", str(trained), "--lookahead", "end-by-agent", "--num-walks", "20",
                 "--out", str(kb)]) == 0
    sb = runs.read_json(kb / "summary.json")
    assert (sb["lookahead"], sb["candidates"], sb["separation_violations"]) == ("end-by-agent", 6, 0)
    _rescore(runs.read_plans(kb / "plans.jsonl"))
    with pytest.raises(ValueError, match="end-by-agent chooses its own candidates"):
        load_policy(trained, lookahead="end-by-agent", candidates=3)
    capsys.readouterr()
    for argv, msg in ((["--lookahead", "-1"], "--lookahead: must be an int >= 0"),
                      (["--propose", "greedy"], "--propose: only with --run and --lookahead K"),
                      (["--lookahead", "1", "--candidates", "10"], "--candidates: must be 0 (all 9 joint actions)"),
                      (["--lookahead", "1", "--checkpoint", "best"], "keeps no critic"),
                      (["--lookahead", "end-by-agent", "--candidates", "3"], "end-by-agent chooses its own")):
        assert main(["eval", "--run", str(trained), *argv, "--out", str(tmp_path / "bad")]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1, err
    with pytest.raises(SystemExit) as stop:  # argparse's own check of the value
        main(["eval", "--run", str(trained), "--lookahead", "far", "--out", str(tmp_path / "bad")])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1
    assert "--lookahead: must be an int, 'end', 'end-by-agent' or 'end-joint', got 'far'" in err
    assert not (tmp_path / "bad").exists()


def test_export_makes_one_member_a_run_that_eval_and_load_policy_read(tmp_path, capsys, trained):
    """`oc-mappo export`: member 1 of the two-member run becomes a one-member run whose report is
    that member's, `eval --run` of it is `eval --run --member 1` of the original, and
    load_policy flies its plans."""
    from oc_mappo_jax import load_policy
    from oc_mappo_jax.planners import run_policy

    out = tmp_path / "member1"
    assert main(["export", "--run", str(trained), "--member", "1", "--out", str(out)]) == 0
    assert runs.is_complete(out) and runs.read_json(out / "config.json")["train"]["num_seeds"] == 1
    s, orig = runs.read_json(out / "summary.json"), runs.read_json(trained / "summary.json")["per_seed"][1]
    for key in ("detection_prob_predicted", "detection_prob_monte_carlo", "separation_violations"):
        assert s[key] == orig[key] and s["best"][key] == orig["best"][key], key
    assert s["exported_from"]["member"] == 1 and len(runs.MetricsLog(out / "metrics.jsonl").read()) == 2
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["eval", "--run", str(out), "--num-walks", "20", "--out", str(a)]) == 0
    assert main(["eval", "--run", str(trained), "--member", "1", "--num-walks", "20", "--out", str(b)]) == 0
    plans = runs.read_plans(a / "plans.jsonl")
    assert plans == runs.read_plans(b / "plans.jsonl") and len(plans) == 9
    policy = load_policy(out)
    for line in plans[:3]:
        actions, _ = run_policy(policy, EnvParams.from_dict(line["scenario"]), jax.random.PRNGKey(0))
        assert np.asarray(actions).tolist() == line["actions"]
    capsys.readouterr()
    for argv, msg in ((["--run", str(trained), "--member", "2"], "--member: the run has members 0..1, got 2"),
                      (["--run", str(tmp_path / "nowhere")], "not a finished training run"),
                      (["--run", str(a)], "an eval directory, not a training run"),
                      (["--run", str(trained)], "exists and is not empty")):
        target = out if "not empty" in msg else tmp_path / "bad"
        assert main(["export", *argv, "--out", str(target)]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1, err
    assert not (tmp_path / "bad").exists()


def test_every_method_scores_the_same_list(tmp_path, two_file):
    """--scenarios (two entries) on top of a global override, for the GA and the classic planners."""
    scen = {}
    for name, argv in (("ga", ["ga", "--iterations", "3", "--population", "8", "--parents", "4", "--elites", "2"]),
                       ("lawnmower", ["eval", "--policy", "lawnmower"]), ("random", ["eval", "--policy", "random"])):
        out = tmp_path / name
        assert main([*argv, *ENV_FLAGS, "--p-detect", "0.8", "--scenarios", str(two_file), "--num-walks", "30",
                     "--out", str(out)]) == 0
        lines = runs.read_plans(out / "plans.jsonl")
        assert [x["scenario"]["target_start"] for x in lines] == [[2, 6], [6, 3]]  # input order
        assert [x["scenario"]["time_since_lost"] for x in lines] == [2, 3]  # the base's (quick: 2), then the entry's
        assert all(x["scenario"]["p_detect"] == 0.8 and x["scenario"]["height"] == 8 for x in lines)
        assert np.asarray(lines[0]["actions"]).shape == (8, 2)
        assert runs.read_json(out / "plan.json") == lines[0]
        _rescore(lines)
        scen[name] = [x["scenario"] for x in lines]
        s = runs.read_json(out / "summary.json")
        assert s["num_scenarios"] == 2
        if name != "random":  # one plan per scenario (random: 32 episodes each, the first one in the line)
            mean_p = np.mean([x["detection_prob_predicted"] for x in lines])
            assert s["detection_prob_predicted"] == pytest.approx(mean_p)
        assert s["stderr"] >= s["stderr_walks"] > 0
    assert scen["ga"] == scen["lawnmower"] == scen["random"]
    ga = runs.read_json(tmp_path / "ga" / "summary.json")
    assert len(ga["best_fitness_per_scenario"]) == 2
    assert len(json.loads((tmp_path / "ga" / "metrics.jsonl").read_text().splitlines()[0])
               ["best_fitness_per_scenario"]) == 2
    # a deterministic plan is played once with the walks of the whole budget; a stochastic policy
    # plays the 64-episode budget for real
    assert runs.read_json(tmp_path / "lawnmower" / "summary.json")["episodes_per_scenario"] == 1
    assert runs.read_json(tmp_path / "random" / "summary.json")["episodes_per_scenario"] == 32


def test_resume_applies_safe_options_and_names_the_rest(tmp_path, capsys, trained):
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    assert main(["train", "--resume", str(run), "--no-progress"]) == 2  # complete, nothing more to do
    assert "complete" in capsys.readouterr().err
    assert main(["train", "--resume", str(run), "--hidden", "32", "--ent-coef", "0.1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "hidden (16 -> 32)" in err and "ent_coef" in err and err.count("\n") == 1
    assert main(["train", "--resume", str(run), "--height", "9", "--no-progress"]) == 2
    assert "env.height" in capsys.readouterr().err
    assert main(["train", "--resume", str(run), "--num-updates", "3", "--no-progress"]) == 0
    assert "applied num_updates 2 -> 3" in capsys.readouterr().err
    assert [r["update"] for r in runs.MetricsLog(run / "metrics.jsonl").read()] == [0, 1, 2]
    saved = runs.read_json(run / "config.json")
    assert saved["train"]["num_updates"] == 3 and saved["resumed"][0]["at_update"] == 2
    assert runs.read_json(run / "summary.json")["updates"] == 3

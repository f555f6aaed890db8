"""Experiment mode and the train/eval CLI: run directories, resume, clear errors."""

import dataclasses
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from oc_mappo_jax.training import runs
from oc_mappo_jax.agents.config import TrainConfig
from oc_mappo_jax.cli.main import main
from oc_mappo_jax.training.loop import train_run


def test_train_cli_writes_a_complete_run_directory(tmp_path, two_seed_run):
    out = two_seed_run  # conftest.py's: `oc-mappo train` of the tiny flags, 2 updates, 2 seeds
    for name in ("config.json", "metrics.jsonl", "summary.json", "plan.json", "tracks.png"):
        assert (out / name).is_file(), name
    summary = runs.read_json(out / "summary.json")
    for key in ("detection_prob_predicted", "detection_prob_monte_carlo", "stderr", "separation_violations",
                "wall_s", "env_steps", "env_steps_per_s"):
        assert key in summary
    assert len(summary["per_seed"]) == 2
    assert 0.0 <= summary["detection_prob_monte_carlo"] <= 1.0
    rec = runs.MetricsLog(out / "metrics.jsonl").read()
    assert [r["update"] for r in rec] == [0, 1] and len(rec[0]["entropy"]) == 2  # per seed
    config = TrainConfig.from_dict(runs.read_json(out / "config.json")["train"])
    assert config.num_seeds == 2 and config.env.height == 8
    plan = runs.read_json(out / "plan.json")
    assert np.asarray(plan["actions"]).shape == (8, 2)

    # eval of the run's last checkpoint reproduces the train-time deterministic figure
    ev = tmp_path / "eval"
    assert main(["eval", "--run", str(out), "--out", str(ev), "--num-scenarios", "2", "--num-walks", "20"]) == 0
    assert runs.read_json(ev / "plan.json")["actions"] == plan["actions"]

    # beside the policy, greedy's and the width-64 beam's P on the run's scenario (plan.json's), printed too
    from oc_mappo_jax.planners import beam_search

    from oc_mappo_jax.scenarios import default_scenarios

    yard = summary["yardsticks"]
    scenarios = default_scenarios(config.env, config.target_spread, config.scenario_space)
    assert yard["num_scenarios"] == summary["num_scenarios"] == len(scenarios) == 9
    beam_p = np.mean([float(beam_search(s, width=64)[1]) for s in scenarios])  # its own P, not re-scored
    assert yard["beam"]["detection_prob_predicted"] == pytest.approx(float(beam_p), abs=1e-6)
    greedy_p = yard["greedy"]["detection_prob_predicted"]
    assert 0.0 < greedy_p <= 1.0 and yard["greedy"]["lookahead"] == 3
    assert f"greedy {greedy_p:.3f}, width-64 beam {float(beam_p):.3f}" in (out.parent / "train_stdout.txt").read_text()



def test_the_yardsticks_are_computed_once_per_machine_and_a_damaged_copy_again(tmp_path, monkeypatch):
    from oc_mappo_jax.env import EnvParams
    from oc_mappo_jax.training import report

    monkeypatch.setattr(report, "_compilation_cache_dir", lambda: str(tmp_path / "xla"))
    scenarios = [EnvParams(height=6, width=6, num_uavs=1, uav_starts=((0, 0),), uav_headings=(1,), max_steps=4,
                           target_start=(3, t)) for t in (2, 4)]
    computed = []
    compute = report._compute_yardsticks
    monkeypatch.setattr(report, "_compute_yardsticks", lambda s: computed.append(1) or compute(s))
    first = report.yardsticks(scenarios)
    stored = list((tmp_path / "xla-yardsticks").glob("*.json"))
    assert len(stored) == 1 and json.loads(stored[0].read_text()) == first and computed == [1]
    report._YARDSTICKS.clear()  # another process: read from disk, not computed
    assert report.yardsticks(scenarios) == first and computed == [1]
    report._YARDSTICKS.clear()
    stored[0].write_text('{"greedy": 1')  # torn: computed again and replaced
    assert report.yardsticks(scenarios) == first and computed == [1, 1]
    assert json.loads(stored[0].read_text()) == first
    report._YARDSTICKS.clear()
    key = json.dumps([s.to_dict() for s in scenarios[:1]], sort_keys=True)
    assert report._stored(key) != stored[0]  # other scenarios, other figures

def test_cli_errors_are_clear(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["train", "--no-such-option", "1", "--out", str(tmp_path / "x")])
    assert e.value.code == 2 and "--no-such-option" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "--num-envs", "many", "--out", str(tmp_path / "x")])
    assert "--num-envs" in capsys.readouterr().err

    assert main(["train", "--num-envs", "0", "--out", str(tmp_path / "x")]) == 2
    assert "error: --num-envs: must be a positive int" in capsys.readouterr().err  # the flag, not the field
    assert main(["train", "--p-detect", "1.5", "--out", str(tmp_path / "x")]) == 2
    assert "error: --p-detect:" in capsys.readouterr().err
    assert main(["train", "--num-minibatches", "7", "--out", str(tmp_path / "x")]) == 2
    assert "error: --num-minibatches: must divide" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()  # nothing half-written

    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "something").write_text("keep me")
    assert main(["train", "--out", str(busy)]) == 2
    assert "not empty" in capsys.readouterr().err
    assert main(["eval", "--run", str(tmp_path / "nowhere"), "--out", str(tmp_path / "e")]) == 2
    assert "config.json" in capsys.readouterr().err


def test_resume_rejects_a_checkpoint_of_another_config(tmp_path, two_seed_run):
    run = tmp_path / "run"
    shutil.copytree(two_seed_run, run)
    (run / "summary.json").unlink()  # unfinished: a resume goes on to read the checkpoint
    cfg_path = run / "config.json"
    saved = runs.read_json(cfg_path)
    config = TrainConfig.from_dict(saved["train"])
    saved["train"]["hidden"] = 48  # other network shapes than the checkpoint holds
    cfg_path.write_text(json.dumps(saved))
    with pytest.raises(ValueError, match="does not match"):
        train_run(None, run, resume=True, progress=False)
    with pytest.raises(ValueError, match="differ"):
        train_run(dataclasses.replace(config, hidden=64), run, resume=True, progress=False)


def test_help_documents_every_option(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = capsys.readouterr().out
    for f in dataclasses.fields(TrainConfig):
        if f.name not in ("env", "preset", "target_spread", "scenario_space", "train_cells"):  # the preset's
            assert "--" + f.name.replace("_", "-") in text, f.name
    for flag in ("--preset", "--seed", "--out", "--resume", "--target-start", "--bayes"):
        assert flag in text


def test_compile_cache_keeps_jax_own_threshold_when_it_is_set(tmp_path):
    """compile_cache.enable stores programs slower than its min_compile_secs (1 s), unless JAX's own
    JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS says otherwise (how the tests' children cache more)."""
    code = ("import jax; from oc_mappo_jax.training import compile_cache; compile_cache.enable(); "
            "print(jax.config.jax_compilation_cache_dir, jax.config.jax_persistent_cache_min_compile_time_secs)")
    env = {k: v for k, v in os.environ.items() if k != "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"}
    env["OC_MAPPO_COMPILE_CACHE"] = str(tmp_path / "xla")
    run = lambda e: subprocess.run([sys.executable, "-c", code], env=e, capture_output=True, text=True,  # noqa: E731
                                   check=True)
    default, lowered = run(env), run({**env, "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0.3"})
    assert default.stdout.split() == [str(tmp_path / "xla"), "1.0"]
    assert lowered.stdout.split() == [str(tmp_path / "xla"), "0.3"]

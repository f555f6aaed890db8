"""Tracking: TensorBoard scalars beside metrics.jsonl, read back with TensorBoard's own
EventAccumulator; the W&B sink against a recording stand-in of the wandb module (W&B itself needs
an account and is not installed by the test extra)."""

import sys
import types

import numpy as np
import pytest

from oc_mappo_jax.training import runs
from oc_mappo_jax.cli.main import main
from oc_mappo_jax.training.tracking import TrackingOptions, read_tensorboard, track


def _record(u, seeds=2):
    return {"update": u, "env_steps": (u + 1) * 100, "wall_s": 1.0 + u, "env_steps_per_s": 50.0,
            "episode_return": [u + 0.5 * s for s in range(seeds)], "actor_loss": [-0.1 * u] * seeds,
            "value_mean": [2.0 * u] * seeds, "tag": "not a number"}


def test_tensorboard_scalars_per_seed_with_cleanrl_names(tmp_path):
    log = runs.MetricsLog(tmp_path / "metrics.jsonl")
    with track(tmp_path, TrackingOptions(tensorboard=True)):
        for u in range(3):
            log.write(_record(u))
    assert not runs.SINKS  # unregistered on leaving the block
    seed1 = read_tensorboard(tmp_path / "tensorboard" / "seed_1")
    assert set(seed1) == {"charts/episodic_return", "charts/SPS", "losses/policy_loss", "metrics/value_mean"}
    assert [(s, round(v, 6)) for s, v in seed1["charts/episodic_return"]] == [(100, 0.5), (200, 1.5), (300, 2.5)]
    seed0 = read_tensorboard(tmp_path / "tensorboard" / "seed_0")
    assert [v for _, v in seed0["charts/episodic_return"]] == [0.0, 1.0, 2.0]
    assert len(log.read()) == 3  # metrics.jsonl is written as before


def test_a_resume_replaces_what_it_redoes(tmp_path):
    log = runs.MetricsLog(tmp_path / "metrics.jsonl")
    with track(tmp_path, TrackingOptions(tensorboard=True)):
        for u in range(4):
            log.write(_record(u, seeds=1))
    with track(tmp_path, TrackingOptions(tensorboard=True)):  # a second process resumes after update 1
        log.truncate_after(1)
        for u in (2, 3):
            rec = _record(u, seeds=1)
            rec["episode_return"] = [10.0 + u]
            log.write(rec)
    ret = read_tensorboard(tmp_path / "tensorboard" / "seed_0")["charts/episodic_return"]
    assert [(s, v) for s, v in ret] == [(100, 0.0), (200, 1.0), (300, 12.0), (400, 13.0)]


def test_no_tracking_writes_nothing_else(tmp_path):
    with track(tmp_path, TrackingOptions()):
        runs.MetricsLog(tmp_path / "metrics.jsonl").write(_record(0))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.jsonl"]


class _RecordingWandb(types.ModuleType):
    """Records what the sink asks of the wandb module."""

    def __init__(self):
        super().__init__("wandb")
        self.inits, self.logs, self.finished = [], [], 0
        self.util = types.SimpleNamespace(generate_id=lambda: "run123")

    def init(self, **kw):
        self.inits.append(kw)
        outer = self

        class Run:
            def log(self, data, step):
                outer.logs.append((step, data))

            def finish(self):
                outer.finished += 1

        return Run()


def test_wandb_sink(tmp_path, monkeypatch):
    fake = _RecordingWandb()
    monkeypatch.setitem(sys.modules, "wandb", fake)
    runs.write_json(tmp_path / "config.json", {"train": {"num_envs": 4}, "seed": 3})
    log = runs.MetricsLog(tmp_path / "metrics.jsonl")
    opts = TrackingOptions(wandb=True, wandb_project="proj", wandb_mode="offline")
    with track(tmp_path, opts):
        log.write(_record(0))
        log.write(_record(1))
    (init,) = fake.inits
    assert init["project"] == "proj" and init["config"] == {"train": {"num_envs": 4}, "seed": 3}
    assert init["id"] == "run123" and init["resume"] == "allow" and init["mode"] == "offline"
    assert (tmp_path / "wandb_run_id").read_text().strip() == "run123"
    assert [s for s, _ in fake.logs] == [100, 200]
    assert fake.logs[1][1]["charts/episodic_return"] == pytest.approx(1.25)  # the seed mean
    assert fake.finished == 1
    with track(tmp_path, opts):  # a resume continues the same W&B run
        log.write(_record(2))
    assert fake.inits[1]["id"] == "run123"


def test_wandb_missing_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "wandb", None)  # import wandb -> ImportError
    assert main(["train", "--preset", "quick", "--out", str(tmp_path / "r"), "--track"]) == 2
    assert "pip install 'oc_mappo_jax[wandb]'" in capsys.readouterr().err


def test_train_flag_routes_the_runs_metrics(tmp_path, monkeypatch):
    """`oc-mappo train --tensorboard`: whatever the trainer logs through runs.MetricsLog into its
    run directory reaches TensorBoard. (The trainer is replaced by one that logs two records, so
    that this test compiles nothing; the experiment tests cover train_run itself.)"""
    import oc_mappo_jax.training.loop as experiment

    def fake_train_run(config, out, seed=0, progress=True, **kw):
        log = runs.MetricsLog(runs.prepare_out_dir(out) / "metrics.jsonl")
        for u in range(2):
            log.write({**_record(u, seeds=1), "eval_detection_prob_predicted": [0.3 + 0.1 * u]})
        return {"detection_prob_predicted": 0.4, "detection_prob_monte_carlo": 0.4, "stderr": 0.01,
                "env_steps": 200, "wall_s": 1.0,
                "yardsticks": {"greedy": {"detection_prob_predicted": 0.5}, "beam": {"detection_prob_predicted": 0.6,
                                                                                      "width": 64}, "num_scenarios": 1}}

    monkeypatch.setattr(experiment, "train_run", fake_train_run)
    monkeypatch.chdir(tmp_path)
    assert main(["train", "--preset", "quick", "--out", "run", "--tensorboard", "--no-progress"]) == 0
    tb = read_tensorboard(tmp_path / "run" / "tensorboard" / "seed_0")
    np.testing.assert_allclose([v for _, v in tb["eval/detection_prob_argmax"]], [0.3, 0.4], rtol=1e-6)
    assert main(["train", "--preset", "quick", "--out", "run2", "--no-progress"]) == 0
    assert not (tmp_path / "run2" / "tensorboard").exists()

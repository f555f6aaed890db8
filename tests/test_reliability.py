"""Crash safety, signals, numerical safety and determinism of a training run (issue 10).

Every kill test compares the killed-then-resumed run with one uninterrupted run of the same config
and seed (the `reference` fixture): metrics.jsonl record for record (timing fields aside), every
update exactly once, and the same final figures.
"""

import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.training import guards, loop as experiment, programs, runs
from oc_mappo_jax.training.checkpoint import Checkpoints
from oc_mappo_jax.cli.main import main

from helpers import RELIABILITY_FLAGS, RELIABILITY_UPDATES, TIMING, records

HERE = Path(__file__).parent
UPDATES = RELIABILITY_UPDATES
FLAGS = RELIABILITY_FLAGS
FIGURES = ("detection_prob_predicted", "detection_prob_monte_carlo", "separation_violations", "per_seed")


def figures(run_dir):
    summary = runs.read_json(run_dir / "summary.json")
    return {k: summary[k] for k in FIGURES}


@pytest.fixture()
def reference(reliability_run):
    return reliability_run  # conftest.py's: FLAGS trained once, without interruption


def child(mode: str, out: Path, *extra: str, seed: int = 0) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(HERE / "crash_child.py"), mode, str(seed), "train", *FLAGS,
                             "--out", str(out), *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def assert_same_run(run_dir: Path, reference: Path) -> None:
    got = records(run_dir)
    assert [r["update"] for r in got] == list(range(UPDATES))  # every update exactly once, in order
    assert got == records(reference)
    assert figures(run_dir) == figures(reference)
    assert runs.read_json(run_dir / "plan.json") == runs.read_json(reference / "plan.json")


def test_metrics_log_skips_a_torn_last_line_and_resume_rewrites_it(tmp_path):
    log = runs.MetricsLog(tmp_path / "metrics.jsonl")
    for u in range(3):
        log.write({"update": u, "x": [0.5 * u]})
    with open(log.path, "a") as f:
        f.write('{"update": 3, "x": [0.')  # a write cut short by a kill
    assert [r["update"] for r in log.read()] == [0, 1, 2] and log.torn()
    log.truncate_after(1)
    assert log.path.read_text().endswith("\n") and not log.torn()
    assert [r["update"] for r in log.read()] == [0, 1]
    log.path.write_text('{"update": 0}\n{"upd\n{"update": 2}\n')  # damage mid-file is not a torn write
    with pytest.raises(ValueError, match="line 2"):
        log.read()


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["before-first-checkpoint", "mid-block", "mid-checkpoint", "mid-metrics-write",
                                  "before-cleanup", "random"])
def test_a_run_killed_at_any_moment_resumes_to_the_uninterrupted_run(tmp_path, reference, mode, caplog):
    out = tmp_path / "run"
    proc = child(mode, out, seed=int(time.time()) if mode == "random" else 0)
    _, err = proc.communicate(timeout=240)
    if mode != "random":  # a random moment may fall after the end (then there is nothing to resume)
        assert proc.returncode == -signal.SIGKILL, err
    if mode == "random" and (proc.returncode == 0 or runs.is_complete(out)):
        pytest.skip("the random kill came after the run had finished")
    assert not runs.is_complete(out)
    if mode == "mid-metrics-write":
        assert runs.MetricsLog(out / "metrics.jsonl").torn()
    if mode == "before-cleanup":  # the last step is in, the one it replaces not yet deleted
        assert sorted(int(p.name) for p in (out / "checkpoints").iterdir()) == [UPDATES - 4, UPDATES - 2, UPDATES]
    with caplog.at_level(logging.WARNING):
        assert main(["train", "--resume", str(out), "--no-progress"]) == 0
    assert "for deletion" not in caplog.text  # Orbax found every step it was asked to delete
    assert_same_run(out, reference)
    assert sorted(int(p.name) for p in (out / "checkpoints").iterdir()) == [UPDATES - 2, UPDATES]


def assert_stopped_resumable(out: Path, err: str, reference: Path) -> None:
    """The block was saved, the line says how to resume, and the resumed run is the uninterrupted one."""
    assert "Traceback" not in err and f"oc-mappo train --resume {out}" in err
    done = Checkpoints(out / "checkpoints").latest_step()
    assert done is not None and done < UPDATES and not runs.is_complete(out)
    assert [r["update"] for r in runs.MetricsLog(out / "metrics.jsonl").read()] == list(range(done))  # saved there
    assert main(["train", "--resume", str(out), "--no-progress"]) == 0
    assert_same_run(out, reference)


@pytest.mark.slow
def test_sigterm_saves_the_block_says_how_to_resume_and_exits_nonzero(tmp_path, reference):
    """A real process, signalled at whatever point of the first blocks it has reached."""
    out = tmp_path / "run"
    proc = child("none", out)
    log = out / "metrics.jsonl"
    deadline = time.monotonic() + 240
    while not (log.exists() and log.read_text().count("\n") >= 1) and time.monotonic() < deadline:
        time.sleep(0.02)  # training has begun: the first block's metrics are out
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert_stopped_resumable(out, err, reference)


def test_sigint_saves_the_block_says_how_to_resume_and_exits_nonzero(tmp_path, reference, monkeypatch, capsys):
    """Ctrl-C in this process (its programs are the reference's), sent while the first block's metrics
    are written: the SystemExit that ends the process carries status 128 + SIGINT."""
    assert threading.current_thread() is threading.main_thread()  # where Python runs signal handlers
    out = tmp_path / "run"
    real = runs.MetricsLog.write

    def write(self, record):
        real(self, record)
        if record["update"] == 0:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(runs.MetricsLog, "write", write)
    with pytest.raises(SystemExit) as stop:
        main(["train", *FLAGS, "--out", str(out)])
    monkeypatch.undo()
    assert stop.value.code == 128 + signal.SIGINT
    assert_stopped_resumable(out, capsys.readouterr().err, reference)


@pytest.mark.slow
def test_the_same_seed_and_config_twice_give_identical_metrics(tmp_path, reference):
    out = tmp_path / "again"
    assert main(["train", *FLAGS, "--out", str(out)]) == 0
    lines = lambda d: [json.dumps({k: v for k, v in json.loads(s).items() if k not in TIMING})  # noqa: E731
                       for s in (d / "metrics.jsonl").read_text().splitlines()]
    assert lines(out) == lines(reference)  # byte for byte, the two timing fields aside
    assert figures(out) == figures(reference)


def _poisoned(at_update: int):
    """build_algorithm whose update turns the actor's parameters to NaN once `at_update` updates are done."""
    real = programs.build_algorithm

    def build(config, extra=None):
        algo = real(config, extra)

        def update(rs):
            rs, m = algo.update(rs)
            bad = rs.update == at_update + 1
            actor = jax.tree.map(lambda p: jnp.where(bad, jnp.nan, p), rs.params.actor)
            return rs.replace(params=rs.params._replace(actor=actor)), m

        return algo._replace(update=update)

    return build


def test_a_nonfinite_update_stops_the_run_naming_it_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch,
                                                                                        capsys):
    monkeypatch.setattr(programs, "build_algorithm", _poisoned(at_update=3))
    monkeypatch.setattr(programs, "PROGRAMS", programs.ProgramCache())  # programs of its own, not the clean ones
    out = tmp_path / "run"
    assert main(["train", *FLAGS, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "update 3: non-finite state.params" in err and "update 2" in err, err
    assert Checkpoints(out / "checkpoints").latest_step() == 2  # the block of updates 2-3 was not saved
    assert not runs.is_complete(out)
    got = runs.MetricsLog(out / "metrics.jsonl").read()
    assert [r["update"] for r in got] == [0, 1, 2, 3]  # up to the bad update, to show what it did
    # the checkpoint kept is the good one: resumed without the fault, the run is the same as ever
    monkeypatch.undo()
    assert main(["train", "--resume", str(out), "--no-progress"]) == 0
    assert [r["update"] for r in runs.MetricsLog(out / "metrics.jsonl").read()] == list(range(UPDATES))


def test_a_batch_of_settings_reports_a_diverged_member_and_trains_on(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(programs, "build_algorithm", _poisoned(at_update=1))
    monkeypatch.setattr(programs, "PROGRAMS", programs.ProgramCache())
    from helpers import tiny_config

    config = tiny_config(num_updates=2, log_every=2)
    summary = experiment.train_run(config, tmp_path / "run", progress=False, hparams=[{"ent_coef": 0.01}])
    assert summary and "went non-finite at update 1 (state.params)" in capsys.readouterr().err


def _env(**kw):
    from oc_mappo_jax.env import EnvParams

    base = dict(height=8, width=8, num_uavs=2, max_steps=8, target_start=(5, 5), time_since_lost=1,
                uav_starts=((0, 0), (0, 2)), uav_headings=(1, 1))
    return EnvParams(**{**base, **kw})


ONE_UAV = dict(num_uavs=1, uav_starts=((0, 0),), uav_headings=(0,), sensor_radius=0, min_separation=0)
EXTREME = {
    "p_detect 1 over a point mass": dict(p_detect=1.0, time_since_lost=0, uav_starts=((5, 5), (0, 2))),
    "a footprint covering the whole point mass, p_detect 1": dict(p_detect=1.0, time_since_lost=0, sensor_radius=3,
                                                                 height=7, width=7, target_start=(3, 3),
                                                                 uav_starts=((3, 3), (0, 0)), min_separation=0),
    "a 1-cell grid": dict(ONE_UAV, height=1, width=1, target_start=(0, 0), p_detect=1.0, time_since_lost=0),
    "absorb borders that lose almost all mass": dict(ONE_UAV, height=3, width=3, target_start=(1, 1),
                                                     boundary="absorb", time_since_lost=200, max_steps=20),
    "a very long horizon": dict(max_steps=3000),
}


@pytest.mark.parametrize("name", list(EXTREME))
def test_extreme_but_valid_scenarios_keep_the_map_and_the_reward_finite(name):
    from oc_mappo_jax.env import rollout

    params = _env(**EXTREME[name])
    plan = jax.random.randint(jax.random.PRNGKey(1), (params.max_steps, params.num_uavs), 0, 3)
    tr = jax.jit(rollout)(params, plan)
    tpm, reward = np.asarray(tr.tpm), np.asarray(tr.reward)
    assert np.isfinite(tpm).all() and np.isfinite(reward).all()
    assert tpm.min() >= 0 and tpm.sum(axis=(1, 2)).max() <= 1 + 1e-5


@pytest.mark.slow
def test_training_on_a_map_that_lost_almost_all_its_mass_stays_finite():
    from oc_mappo_jax.agents.mappo import make_trainer
    from helpers import tiny_config

    env = _env(**{**EXTREME["absorb borders that lose almost all mass"], "height": 4, "width": 4,
                  "target_start": (1, 1), "max_steps": 6})
    trainer = make_trainer(tiny_config(env=env, ego_radius=1))
    rs = jax.jit(trainer.init_seeds)(jax.random.split(jax.random.PRNGKey(0), 1))
    rs, m = jax.jit(jax.vmap(trainer.update))(rs)
    flags = guards.finite_flags(rs, m)
    assert all(bool(v) for v in flags.values()), [k for k, v in flags.items() if not bool(v)]

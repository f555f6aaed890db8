"""`oc-mappo sweep`: Optuna rounds over vmapped batches, on an 8x8 grid and 2 updates per trial.

What is checked: the files a sweep writes; a sweep killed inside Optuna's ask, or mid-round, and
resumed ends with exactly --trials trials, redoes no finished trial and continues the killed batch
from its checkpoint (and leaves it alone while another process writes it); a diverging trial (lr
1e30 makes the losses NaN) is FAIL and the sweep goes on; the best trial rerun alone with `train
--config` reproduces its recorded objective; a dead worker's trials are queued again and a live
one's kept; bad space files and storage URLs are one-line errors (exit 2). Two processes on one
study, one of them killed: tests/test_sweep_postgres.py."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from oc_mappo_jax.training import runs
from oc_mappo_jax import sweep
from oc_mappo_jax.sweep import loop as sweep_loop
from oc_mappo_jax.agents.config import TrainConfig
from oc_mappo_jax.cli.main import build_parser, main
from oc_mappo_jax.cli.sweep_cmd import base_config

# the scenario of tests/test_mappo.py's tiny_config, as flags
SCENARIO = ["--height", "8", "--width", "8", "--num-uavs", "2", "--uav-starts", "0,0;0,2", "--uav-headings", "1,1",
            "--target-start", "5,5", "--max-steps", "8"]
# the trainer sizes of tests/test_experiment.py's TINY_FLAGS, as fixed values of the space
TINY = {"num_envs": 4, "rollout_steps": 8, "num_minibatches": 2, "conv_features": [8, 8], "conv_patches": [2, 2],
        "hidden": 16, "eval_envs": 2, "eval_walks": 20, "log_every": 1}
ABSURD_LR = 1e30


def _write(path: Path, obj) -> Path:
    path.write_text(json.dumps(obj) if not isinstance(obj, str) else obj)
    return path


def _flags(out, space_file, *extra):
    return ["sweep", *SCENARIO, "--num-updates", "2", "--space", str(space_file), "--out", str(out),
            "--no-progress", *extra]


def _study(out: Path, storage: str | None = None):
    import optuna

    return optuna.load_study(study_name=sweep.DEFAULT_STUDY, storage=storage or f"sqlite:///{out / 'study.db'}")


def _trials_jsonl(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_killed_sweep_resumes_fails_diverged_trials_and_its_best_reruns(tmp_path, monkeypatch, capsys):
    out = tmp_path / "sweep"
    space = {**TINY, "actor_lr": {"type": "categorical", "choices": [1e-3, ABSURD_LR]},
             "ent_coef": {"type": "categorical", "choices": [0.0, 0.01]}}
    space_file = _write(tmp_path / "space.json", space)
    argv = _flags(out, space_file, "--trials", "4", "--batch", "2", "--sampler", "grid")

    # 1. a sweep killed inside the ask of trial 3, after its first batch: trial 2 is asked and
    # labelled, trial 3 made by Optuna but not yet this sweep's (with SIGKILL, it stayed RUNNING for
    # ever and took a place in --trials)
    import optuna

    real_ask = optuna.study.Study.ask

    class Killed(BaseException):
        pass

    def ask_then_die(self, *a, **kw):
        trial = real_ask(self, *a, **kw)
        if trial.number == 3:
            raise Killed
        return trial

    monkeypatch.setattr(optuna.study.Study, "ask", ask_then_die)
    args = build_parser().parse_args(argv)
    with pytest.raises(Killed):
        sweep.run_sweep(base_config(args), out, trials=4, batch=2, space=space, sampler="grid", progress=False)
    monkeypatch.setattr(optuna.study.Study, "ask", real_ask)
    states = {t.number: t.state.name for t in _study(out).get_trials()}
    assert states[2] == states[3] == "RUNNING" and len(states) == 4 and _study(out).get_trials()[2].params, states
    # ... resumed and killed again in the middle of its batch (after that batch's first update):
    # trial 3 is nobody's, so it is FAIL and comes back as trial 4, trained with trial 2
    first = sweep.run_sweep(base_config(args), out, trials=4, batch=2, space=space, sampler="grid", progress=False,
                            resume=True, stop_after=0)
    assert first["stopped"]
    study = _study(out)
    states = {t.number: t.state.name for t in study.get_trials()}
    assert [states[n] for n in (2, 3, 4)] == ["RUNNING", "FAIL", "RUNNING"] and len(states) == 5, states
    assert study.get_trials()[4].system_attrs["retry_history"] == [3]
    assert runs.read_json(out / "rounds" / "2.json")["trials"] == [2, 4]
    assert runs.is_complete(out / "rounds" / "0") and not runs.is_complete(out / "rounds" / "2")
    finished_summary = (out / "rounds" / "0" / "summary.json").stat().st_mtime_ns

    # 1b. while a `train --resume` of the killed batch's run directory holds it, the sweep cannot
    # resume: one line naming that process, the batch untouched, its trials still RUNNING
    from helpers import error_line, snapshot, start_holder

    batch = out / "rounds" / "2"
    holder, before = start_holder(batch), snapshot(batch)
    capsys.readouterr()
    assert main([*argv, "--resume"]) == 2
    line = error_line(capsys.readouterr().err)
    assert f"{batch}: another process is writing this run directory: PID {holder.pid} " in line, line
    assert snapshot(batch) == before and {t.number: t.state.name for t in _study(out).get_trials()} == states
    holder.communicate()  # it ends, releasing the lock

    # 2. resumed from the command line: only the killed batch trains, from its checkpoint
    calls = []
    real = sweep_loop.train_run

    def recording(config, run_dir, *a, **kw):
        calls.append((Path(run_dir).name, kw.get("resume", False)))
        return real(config, run_dir, *a, **kw)

    monkeypatch.setattr(sweep_loop, "train_run", recording)
    # ... and killed again between the two tells of that batch
    real_tell = optuna.study.Study.tell

    def tell_then_die(self, trial, *a, **kw):
        if (trial if isinstance(trial, int) else trial.number) == 4:
            raise KeyboardInterrupt("killed between two tells")
        return real_tell(self, trial, *a, **kw)

    monkeypatch.setattr(optuna.study.Study, "tell", tell_then_die)
    assert main([*argv, "--resume"]) == 130  # a Ctrl-C: one line naming --resume, exit 130
    assert "--resume" in capsys.readouterr().err
    monkeypatch.setattr(optuna.study.Study, "tell", real_tell)
    assert {t.number: t.state.name for t in _study(out).get_trials()}[4] == "RUNNING"
    assert main([*argv, "--resume"]) == 0  # tells trial 4 from the finished batch, trains nothing
    assert calls == [("2", True)], calls
    summary = runs.read_json(out / "rounds" / "2" / "summary.json")
    t4 = _study(out).get_trials()[4]
    healthy = t4.params["actor_lr"] != ABSURD_LR
    assert t4.value == (summary["per_seed"][1]["detection_prob_predicted"] if healthy else None)
    last = runs.MetricsLog(out / "rounds" / "2" / "metrics.jsonl").read()[-1]["entropy"]
    assert last[0] != last[1] and t4.user_attrs["metrics"]["final_entropy"] == pytest.approx(last[1])  # member 1
    assert (out / "rounds" / "0" / "summary.json").stat().st_mtime_ns == finished_summary  # not redone
    assert [r["update"] for r in runs.MetricsLog(out / "rounds" / "2" / "metrics.jsonl").read()] == [0, 1]
    study = _study(out)
    assert sorted(t.number for t in study.get_trials()) == [0, 1, 2, 3, 4]  # no trial asked again
    assert all(t.state.name in ("COMPLETE", "FAIL") for t in study.get_trials())

    # 3. the files: exactly --trials trials (trial 3 stands as its copy, trial 4)
    trials = _trials_jsonl(out)
    assert [t["number"] for t in trials] == [0, 1, 2, 4]
    for t in trials:
        assert {"number", "params", "value", "seeds", "metrics", "wall_s", "state"} <= set(t)
        assert len(t["seeds"]) == 1 and t["seeds"][0]["seed"] == 0
    for name in ("results.md", "results.csv", "sweep.json"):
        assert (out / name).is_file(), name
    for name in ("objective_vs_params.png", "learning_curves.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert len((out / "results.csv").read_text().strip().splitlines()) == 1 + 4

    # 4. divergence: the absurd learning rate really makes the losses NaN; those trials FAIL, the rest complete
    failed = [t for t in trials if t["state"] == "FAIL"]
    done = [t for t in trials if t["state"] == "COMPLETE"]
    assert {t["params"]["actor_lr"] for t in failed} == {ABSURD_LR} and len(failed) == 2
    assert {t["params"]["actor_lr"] for t in done} == {1e-3} and len(done) == 2
    for t in failed:
        assert t["value"] is None and t["metrics"]["diverged"] and "first_non_finite" in t["metrics"]
        rec = runs.MetricsLog(out / t["metrics"]["run_dir"] / "metrics.jsonl").read()
        member = t["metrics"]["member_first"]
        assert not np.isfinite(rec[-1]["actor_loss"][member])
    for t in done:
        assert math.isfinite(t["value"]) and not t["metrics"]["diverged"]
        assert t["value"] == pytest.approx(np.mean([s["detection_prob_predicted"] for s in t["seeds"]]))
        assert 0.0 <= t["metrics"]["best_detection_prob_predicted"] <= 1.0
    assert max(t["number"] for t in done) > min(t["number"] for t in failed), "a trial must finish after a failure"

    # 5. best.json is the best trial's config; train --config reruns it alone and gets its figure,
    # bit for bit: members are mapped, so a member's numbers do not depend on its batch
    best = runs.read_json(out / "best.json")
    top = max(done, key=lambda t: (t["value"], -t["number"]))
    assert best["sweep"]["trial"] == top["number"] and best["sweep"]["value"] == pytest.approx(top["value"])
    config = TrainConfig.from_dict(best["train"])
    assert config.actor_lr == top["params"]["actor_lr"] and config.ent_coef == top["params"]["ent_coef"]
    assert config.hidden == 16 and config.num_updates == 2 and config.env.height == 8
    assert best["sweep"]["batch_run"] == top["metrics"]["run_dir"]  # the batch that reruns it bit for bit
    rerun = tmp_path / "rerun"
    assert main(["train", "--config", str(out / "best.json"), "--out", str(rerun), "--no-progress"]) == 0
    alone = runs.read_json(rerun / "summary.json")
    assert "hparams" not in runs.read_json(rerun / "config.json")  # one setting, trained alone
    assert np.mean([p["detection_prob_predicted"] for p in alone["per_seed"]]) == top["value"]


GRACE_S = 3  # heartbeats every second


def start_workers(store, study_name: str = "beats"):
    """On one study: a live worker (beating), a worker that died after asking its trial (no more
    beats), and a trial whose worker died inside `ask` (unlabelled). -> (study, live heartbeat,
    {"live": trial, "dead": trial, "orphan": trial}, a reaper, as a third worker's)."""
    import optuna

    from oc_mappo_jax.sweep.workers import Heartbeat, Reaper

    study = optuna.create_study(storage=store, study_name=study_name, direction="maximize")
    x = optuna.distributions.FloatDistribution(0.0, 1.0)
    live, dead = Heartbeat(study, store, "live", GRACE_S), Heartbeat(study, store, "dead", GRACE_S)
    trials = {}
    for name, worker in (("live", live), ("dead", dead)):
        trials[name] = study.ask()
        worker.own(trials[name])
        trials[name].suggest_float("x", x.low, x.high)
    trials["orphan"] = study.ask()
    live.__enter__()
    return study, live, trials, Reaper(study, store, "reaper", GRACE_S, own_file=False)


def check_workers(study, live, trials, reaper, started: float):
    """After the grace period: the dead worker's trial and the orphan are FAIL and queued again (the
    copy keeps the params); the live worker's trial is RUNNING still and counts, the dead ones not."""
    import time

    from oc_mappo_jax.sweep.workers import counted

    time.sleep(max(0.0, started + GRACE_S + 1.5 - time.monotonic()))
    assert reaper() == sorted([trials["dead"].number, trials["orphan"].number])
    live.__exit__(None, None, None)
    by_number = {t.number: t for t in study.get_trials()}
    assert by_number[trials["live"].number].state.name == "RUNNING"
    assert by_number[trials["dead"].number].state.name == "FAIL"
    copies = [t for t in by_number.values() if t.state.name == "WAITING"]
    assert sorted(c.system_attrs["retry_history"] for c in copies) == [[trials["dead"].number],
                                                                        [trials["orphan"].number]]
    assert {c.params.get("x") for c in copies} == {by_number[trials["dead"].number].params["x"], None}
    assert [t.number for t in counted(study.get_trials())] == [trials["live"].number, *(c.number for c in copies)]
    assert reaper() == []  # reaped once


def test_a_dead_workers_trials_are_queued_again_and_a_live_ones_kept(tmp_path):
    """Heartbeats on SQLite (Optuna's, in the database) and on a journal file (the sweep's own);
    both storages at once, so that they share the wait."""
    import time

    runs_on = [start_workers(sweep.open_storage(url, tmp_path, GRACE_S))
               for url in (f"sqlite:///{tmp_path / 'beats.db'}", f"journal:{tmp_path / 'beats.log'}")]
    started = time.monotonic()
    for study, live, trials, reaper in runs_on:
        assert reaper() == []  # nobody silent yet (the journal's reaper starts watching here)
    for args in runs_on:
        check_workers(*args, started)


@pytest.mark.slow
def test_static_settings_make_one_batch_each(tmp_path, monkeypatch):
    """Trials asked together but with other static settings train as separate runs (one compile
    each); a static combination that makes no valid config is FAIL without training."""
    space = {**TINY, "eval_walks": {"type": "categorical", "choices": [20, 30]},
             "ent_coef": {"type": "categorical", "choices": [0.0, 0.01]}}
    calls = []
    real = sweep_loop.train_run

    def recording(config, run_dir, *a, **kw):
        calls.append((Path(run_dir).name, config.eval_walks, len(kw["hparams"])))
        return real(config, run_dir, *a, **kw)

    monkeypatch.setattr(sweep_loop, "train_run", recording)
    base = base_config(build_parser().parse_args(_flags(tmp_path / "x", tmp_path / "space.json")))
    out = tmp_path / "grouped"
    sweep.run_sweep(base, out, trials=4, batch=4, space=space, sampler="grid", progress=False)
    assert sorted(c[1:] for c in calls) == [(20, 2), (30, 2)]  # 4 trials asked at once, 2 runs of 2
    for t in _trials_jsonl(out):
        assert t["state"] == "COMPLETE"
        assert runs.read_json(out / t["metrics"]["run_dir"] / "config.json")["train"]["eval_walks"] == \
            t["params"]["eval_walks"]

    # num_minibatches 3 is valid with rollout_steps 6 only: (3, 8) passes the space check and fails
    import optuna

    grid = {"num_minibatches": [2, 3], "rollout_steps": [8, 6]}
    dists = {k: optuna.distributions.CategoricalDistribution(v) for k, v in grid.items()}
    seed = next(s for s in range(50) if optuna.create_study(sampler=optuna.samplers.GridSampler(grid, seed=s))
                .ask(dists).params == {"num_minibatches": 3, "rollout_steps": 8})
    space = {**{k: v for k, v in TINY.items() if k not in grid}, **{k: {"type": "categorical", "choices": v}
                                                                      for k, v in grid.items()}}
    calls.clear()
    result = sweep.run_sweep(base, tmp_path / "invalid", trials=1, batch=1, seed=seed, space=space, sampler="grid",
                             progress=False)
    assert calls == [] and result["best"] is None
    (entry,) = _trials_jsonl(tmp_path / "invalid")
    assert entry["state"] == "FAIL" and "num_minibatches: must divide" in entry["metrics"]["error"]


def test_enqueue_base_makes_the_defaults_the_first_trial(tmp_path, capsys):
    space = {**TINY, "actor_lr": {"type": "float", "low": 1e-5, "high": 1e-2, "log": True},
             "ent_coef": {"type": "float", "low": 1e-4, "high": 0.1, "log": True}}
    space_file = _write(tmp_path / "space.json", space)
    out = tmp_path / "s"
    assert main([*_flags(out, space_file, "--trials", "2", "--batch", "2", "--seeds", "1"), "--enqueue-base"]) == 0
    first, second = sorted(_trials_jsonl(out), key=lambda t: t["number"])
    assert first["params"] == {"actor_lr": TrainConfig().actor_lr, "ent_coef": TrainConfig().ent_coef}
    assert second["params"] != first["params"]  # the sampler's own proposal
    narrow = _write(tmp_path / "narrow.json", {**TINY, "actor_lr": {"type": "float", "low": 1e-2, "high": 1e-1}})
    assert main([*_flags(tmp_path / "n", narrow), "--enqueue-base"]) == 2
    err = capsys.readouterr().err
    assert "--enqueue-base: the base actor_lr = 0.0003 lies outside" in err and err.count("\n") == 1, err
    assert not (tmp_path / "n").exists()


BAD_SPACES = [
    ("{not json", "not valid JSON at line 1"),
    ("[1, 2]", "must be a mapping"),
    ({"no_such_field": 1}, "no_such_field is not a TrainConfig field"),
    ({"num_updates": 3}, "set by the command"),
    ({"actor_lr": {"type": "float", "low": 1e-2, "high": 1e-4}}, "low <= high"),
    ({"actor_lr": {"type": "float", "low": 0.0, "high": 1e-2, "log": True}}, "log range needs low > 0"),
    ({"actor_lr": {"type": "uniform", "low": 0.0, "high": 1.0}}, "'type' must be one of"),
    ({"actor_lr": {"type": "float", "low": 1e-4, "hi": 1.0}}, "unknown key(s) ['hi']"),
    ({"hidden": {"type": "float", "low": 8, "high": 64}}, "type float is for the batched settings"),
    ({"gamma": {"type": "categorical", "choices": [0.9, 1.5]}}, "1.5 is not a valid gamma"),
    ({"num_envs": {"type": "categorical", "choices": []}}, "'choices' must be a non-empty list"),
    ({"num_minibatches": 7, "actor_lr": {"type": "float", "low": 1e-4, "high": 1e-3}}, "num_minibatches: must divide"),
    ({"gamma": "high", "actor_lr": {"type": "float", "low": 1e-4, "high": 1e-3}}, "make no valid config"),
    ({"hidden": 16}, "no searched parameter"),
]


@pytest.mark.parametrize("content, message", BAD_SPACES)
def test_bad_space_files_are_one_line_errors(tmp_path, capsys, content, message):
    space_file = _write(tmp_path / "space.json", content)
    out = tmp_path / "out"
    assert main(_flags(out, space_file)) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and err.startswith("oc-mappo sweep: error: --space"), err
    assert not out.exists()  # nothing made


def test_bad_yaml_and_missing_space_files(tmp_path, capsys):
    bad = _write(tmp_path / "space.yaml", "actor_lr: {type: float, low: 1e-4\n")
    assert main(_flags(tmp_path / "o", bad)) == 2
    assert "not valid YAML at line" in capsys.readouterr().err
    assert main(_flags(tmp_path / "o", tmp_path / "missing.json")) == 2
    assert "cannot read it" in capsys.readouterr().err


@pytest.mark.parametrize("url, message", [
    ("nosuchdb://x", "expected sqlite:///FILE"),
    ("just-a-path.db", "expected sqlite:///FILE"),
    ("sqlite:////no/such/dir/study.db", "cannot open it"),
    ("journal:/no/such/dir/study.log", "does not exist"),
    ("postgresql://user:secret@127.0.0.1:1/db", "cannot open it"),
])
def test_bad_storage_urls_are_one_line_errors(tmp_path, capsys, url, message):
    space_file = _write(tmp_path / "space.json", {**TINY, "ent_coef": {"type": "float", "low": 0.0, "high": 0.1}})
    out = tmp_path / "out"
    assert main(_flags(out, space_file, "--storage", url)) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert "secret" not in err  # the password is not echoed
    assert not out.exists()


def _open_storage_in_a_fresh_process(url):
    try:
        sweep.open_storage(url, "/nonexistent")
        return "opened"
    except Exception as e:  # noqa: BLE001  (reported back to the test, which shows it)
        return str(e)


def test_processes_opening_a_fresh_sqlite_file_at_once_all_open_it(tmp_path):
    """Optuna creates its tables and then stamps alembic_version; without the creation lock,
    six processes opening one fresh file together fail with IntegrityError in 6 of 6 rounds
    (measured); with it, every one of them opens the study."""
    import multiprocessing

    url = f"sqlite:///{tmp_path / 'fresh.db'}"
    with multiprocessing.get_context("spawn").Pool(6) as pool:
        results = pool.map(_open_storage_in_a_fresh_process, [url] * 6)
    assert results == ["opened"] * 6, results


def test_resume_needs_a_sweep_directory_and_the_same_options(tmp_path, capsys):
    space_file = _write(tmp_path / "space.json", {**TINY, "ent_coef": {"type": "float", "low": 0.0, "high": 0.1}})
    assert main(_flags(tmp_path / "nothing", space_file, "--resume")) == 2
    assert "no sweep.json" in capsys.readouterr().err
    out = tmp_path / "s"
    out.mkdir()
    runs.write_json(out / "sweep.json", {"sweep_id": "x", "storage": None, "spec": sweep.sweep_spec(
        base_config(build_parser().parse_args(_flags(out, space_file))), 0, json.loads(space_file.read_text()),
        sweep.DEFAULT_STUDY, "tpe")})
    assert main([*_flags(out, space_file, "--resume"), "--max-steps", "9"]) == 2
    err = capsys.readouterr().err
    assert "differ from its sweep.json in env" in err and err.count("\n") == 1, err
    assert main(_flags(out, space_file)) == 2  # a sweep is there: no silent second sweep on top
    assert "--resume" in capsys.readouterr().err


def test_yaml_space_and_journal_storage(tmp_path):
    """A YAML space reads 1e-4 as a number; JournalStorage on a file is one study for two openers."""
    import optuna

    path = _write(tmp_path / "space.yml", "actor_lr: {type: float, low: 1e-4, high: 3e-3, log: true}\n"
                                          "update_epochs: {type: int, low: 2, high: 6}\nhidden: 32\n")
    raw = sweep.read_space(path)
    sp = sweep.parse_space(raw, TrainConfig())
    assert sp.searched["actor_lr"].low == 1e-4 and sp.searched["actor_lr"].log
    assert isinstance(sp.searched["update_epochs"], optuna.distributions.IntDistribution)
    assert sp.fixed == {"hidden": 32}

    url = f"journal:{tmp_path / 'study.log'}"
    one = optuna.create_study(storage=sweep.open_storage(url, tmp_path), study_name="s", direction="maximize")
    two = optuna.load_study(storage=sweep.open_storage(url, tmp_path), study_name="s")
    t = two.ask({"x": optuna.distributions.FloatDistribution(0, 1)})
    two.tell(t, 0.5)
    u = one.ask({"x": optuna.distributions.FloatDistribution(0, 1)})
    assert (t.number, u.number) == (0, 1)
    assert [tr.number for tr in optuna.load_study(storage=sweep.open_storage(url, tmp_path),
                                                   study_name="s").get_trials()] == [0, 1]


@pytest.mark.parametrize("command", ["sweep", "train"])
def test_ctrl_c_between_training_blocks_is_one_line_with_the_resume_command(tmp_path, monkeypatch, capsys, command):
    """Inside a training block SIGINT stops at the block's end (test_reliability); anywhere else (a
    sweep between batches: Optuna, plots; a run's final report) it used to print a traceback."""
    from oc_mappo_jax.training import loop as experiment

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep, "run_sweep", interrupted)
    monkeypatch.setattr(experiment, "train_run", interrupted)
    out = tmp_path / "x"
    argv = {"sweep": ["sweep", "--preset", "quick", "--trials", "2", "--out", str(out), "--no-progress"],
            "train": ["train", "--preset", "quick", "--out", str(out), "--no-progress"]}[command]
    assert main(argv) == 130
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "interrupted" in err and "--resume" in err and str(out) in err, err

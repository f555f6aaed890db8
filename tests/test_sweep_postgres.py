"""Sweeps against a real PostgreSQL server: the machine's own, started on a data directory of its
own in a temp dir (initdb and pg_ctl as a user that is not root, on a unix socket there), as
docs/sweeps.md ("Two machines, one PostgreSQL database") does it.

What is checked: two `oc-mappo sweep` processes on one study, one of them SIGKILLed in the middle
of a batch: the other waits for the dead one's trials, takes them for dead after the grace period
and runs their copies; the killed one, resumed, finds nothing of its own to do; both end with
exactly --trials trials, none trained to its end twice, and best.json reruns the best trial's
figure. Optuna's heartbeats on the server keep a live worker's trial and retry a dead one's.

Without a server (or psycopg) the tests skip, except in CI (CI=true), where they fail."""

import glob
import json
import os
import pwd
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from oc_mappo_jax import sweep
from oc_mappo_jax.cli.main import main
from oc_mappo_jax.training import runs

from test_sweep import GRACE_S, SCENARIO, TINY, check_workers, start_workers


def _missing(why: str):
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI needs a PostgreSQL server for this test: {why} (.ci/run installs it)")
    pytest.skip(why)


def _server_bin() -> Path | None:
    """The directory of initdb and pg_ctl: on PATH, or Debian's /usr/lib/postgresql/<version>/bin."""
    found = shutil.which("initdb")
    candidates = [Path(found).resolve().parent] if found else []
    candidates += [Path(d) for d in sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True)]
    return next((d for d in candidates if all((d / n).is_file() for n in ("initdb", "pg_ctl", "createdb"))), None)


@pytest.fixture(scope="module")
def postgres_url():
    """postgresql://sweep@/optuna on a server of this test's own, as docs/sweeps.md starts it."""
    try:
        import psycopg  # noqa: F401  (SQLAlchemy's driver for postgresql://)
    except ImportError:
        _missing("psycopg 3 is not installed (pip install -e '.[postgres]')")
    bindir = _server_bin()
    if bindir is None:
        _missing("no PostgreSQL server on this machine (initdb and pg_ctl)")
    # PostgreSQL refuses to run as root: as root (CI), the server runs as `nobody`. A short
    # directory: a unix socket's path holds at most 107 bytes.
    as_user = ["runuser", "-u", "nobody", "--"] if os.geteuid() == 0 else []
    home = Path(tempfile.mkdtemp(prefix="pg"))
    if as_user:
        os.chown(home, pwd.getpwnam("nobody").pw_uid, -1)
    data, log = home / "data", home / "server.log"

    def run(*cmd):
        subprocess.run([*as_user, *cmd], check=True, capture_output=True, text=True)

    try:
        run(str(bindir / "initdb"), "-D", str(data), "-U", "sweep", "--auth=trust", "-E", "UTF8", "--no-sync")
        run(str(bindir / "pg_ctl"), "-D", str(data), "-l", str(log), "-w", "-o",
            f"-k {home} -c listen_addresses='' -c fsync=off", "start")
    except subprocess.CalledProcessError as e:
        shutil.rmtree(home, ignore_errors=True)
        _missing(f"the server did not start: {(e.stderr or e.stdout).strip()[-500:]}")
    try:
        subprocess.run([str(bindir / "createdb"), "-h", str(home), "-U", "sweep", "optuna"], check=True)
        yield f"postgresql://sweep@/optuna?host={home}"
    finally:
        subprocess.run([*as_user, str(bindir / "pg_ctl"), "-D", str(data), "-m", "immediate", "stop"],
                       capture_output=True)
        shutil.rmtree(home, ignore_errors=True)


def test_heartbeats_on_postgres(postgres_url, tmp_path):
    """Optuna's heartbeats, stamped by the server's clock: a live worker's trial kept, a dead one's
    and an orphan retried."""
    args = start_workers(sweep.open_storage(postgres_url, tmp_path, GRACE_S))
    started = time.monotonic()
    assert args[-1]() == []
    check_workers(*args, started)


# `oc-mappo sweep ARGS` with the tests' compile cache; with "kill", it SIGKILLs itself right after
# its first checkpoint: in the middle of its first batch, nothing flushed or cleaned up
WORKER = r"""
import os, signal, sys
sys.path.insert(0, sys.argv[1])
import conftest  # the tests' compile cache and XLA flags
from oc_mappo_jax.cli.main import main
from oc_mappo_jax.training.checkpoint import Checkpoints

real_save = Checkpoints.save

def save_then_die(self, *a, **kw):
    real_save(self, *a, **kw)
    self.manager.wait_until_finished()
    os.kill(os.getpid(), signal.SIGKILL)

if sys.argv[2] == "kill":
    Checkpoints.save = save_then_die
sys.exit(main(sys.argv[3:]))
"""


def _worker(mode: str, args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", WORKER, str(Path(__file__).parent), mode, *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


@pytest.mark.slow
def test_two_workers_one_killed_mid_batch_share_one_postgres_study(postgres_url, tmp_path):
    trials = 6
    space_file = tmp_path / "space.json"
    space_file.write_text(json.dumps({**TINY, "actor_lr": {"type": "float", "low": 1e-4, "high": 1e-2,
                                                                   "log": True}}))

    def argv(out):
        return ["sweep", *SCENARIO, "--num-updates", "2", "--space", str(space_file), "--out", str(out),
                "--no-progress", "--trials", str(trials), "--batch", "2", "--sampler", "random",
                "--storage", postgres_url, "--grace-period", str(GRACE_S)]

    killed = _worker("kill", argv(tmp_path / "a"))
    # the other starts once the first has its batch (else it might take every trial first)
    while killed.poll() is None and not list((tmp_path / "a" / "rounds").glob("*.json")):
        time.sleep(0.2)
    live = _worker("live", argv(tmp_path / "b"))
    out_a, err_a = killed.communicate(timeout=280)
    assert killed.returncode == -signal.SIGKILL, err_a[-2000:]
    out_b, err_b = live.communicate(timeout=280)
    assert live.returncode == 0, err_b[-2000:]
    assert out_b.startswith(f"{trials} trials finished"), out_b

    # the killed worker resumed: its trials were taken for dead and run by the other
    assert main([*argv(tmp_path / "a"), "--resume"]) == 0

    import optuna

    study = optuna.load_study(study_name=sweep.DEFAULT_STUDY, storage=postgres_url)
    by_number = {t.number: t for t in study.get_trials()}
    dead = sorted(runs.read_json(next((tmp_path / "a" / "rounds").glob("*.json")))["trials"])
    assert [by_number[n].state.name for n in dead] == ["FAIL"] * len(dead)
    copies = {t.system_attrs["retry_history"][0]: t for t in by_number.values() if "retry_history" in t.system_attrs}
    assert sorted(copies) == dead and all(c.params == by_number[n].params for n, c in copies.items())

    # exactly --trials trials in each worker's files; every one of them trained to its end once
    entries = {name: _lines(tmp_path / name / "trials.jsonl") for name in ("a", "b")}
    assert entries["a"] == entries["b"] and len(entries["a"]) == trials
    assert all(e["state"] == "COMPLETE" for e in entries["a"])
    trained = []
    for name in ("a", "b"):
        for plan in (tmp_path / name / "rounds").glob("*.json"):
            if runs.is_complete(plan.with_suffix("")):
                trained += runs.read_json(plan)["trials"]
    assert sorted(trained) == sorted(e["number"] for e in entries["a"])
    assert not set(trained) & set(dead)

    # best.json reruns the best trial's figure
    best = runs.read_json(tmp_path / "a" / "best.json")
    assert main(["train", "--config", str(tmp_path / "a" / "best.json"), "--out", str(tmp_path / "rerun"),
                 "--no-progress"]) == 0
    alone = runs.read_json(tmp_path / "rerun" / "summary.json")
    assert np.mean([p["detection_prob_predicted"] for p in alone["per_seed"]]) == best["sweep"]["value"]

"""Runs that a second writer or a failed write cannot corrupt (issue 22): the run-directory lock
(a second `--resume` while one trains, a stale lock; a sweep and a train on one directory is in
test_sweep.py), a full disk during a checkpoint and an unwritable `--out` (one line, a resumable
run), and the modes of a run's files.

The disk tests mount a small tmpfs (root, as in CI) and skip, saying why, where that is not
allowed. Child processes are used only where two processes must meet: the lock's holders.
"""

import errno
import logging
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from oc_mappo_jax.training import runlock

from oc_mappo_jax.training import runs
from oc_mappo_jax.training.checkpoint import Checkpoints, committed_steps
from oc_mappo_jax.cli.main import main

from helpers import RELIABILITY_FLAGS as FLAGS, error_line, records, snapshot, start_holder

HERE = Path(__file__).parent
# children read the tests' compile cache (and inherit conftest's XLA_FLAGS)
CHILD_ENV = {**os.environ, "OC_MAPPO_COMPILE_CACHE": os.environ.get("OC_MAPPO_TEST_CACHE",
                                                                    str(HERE.parent / ".xla-cache-tests"))}

def cli(*argv) -> list[str]:
    return [sys.executable, "-m", "oc_mappo_jax.cli.main", *argv]


def test_a_live_lock_is_refused_touching_nothing_and_a_stale_one_taken_over_with_a_line(tmp_path, capsys):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "config.json").write_text("{}")
    holder = start_holder(run_dir)
    record = runlock.holder(run_dir)
    assert record["pid"] == holder.pid and record["host"] == socket.gethostname()
    before = snapshot(run_dir)
    assert main(["train", "--resume", str(run_dir)]) == 2
    line = error_line(capsys.readouterr().err)
    assert f"PID {holder.pid} on host {socket.gethostname()} since {record['since']}" in line, line
    assert snapshot(run_dir) == before
    holder.kill()  # dies holding it: the kernel drops the lock, the record stays behind
    holder.wait()
    assert runlock.holder(run_dir)["pid"] == holder.pid
    with runlock.hold(run_dir):
        err = capsys.readouterr().err
        assert f"taking over the lock left by PID {holder.pid}" in err and "which has ended" in err, err
        assert runlock.holder(run_dir)["pid"] == os.getpid()
    assert runlock.holder(run_dir) == {}
    with runlock.hold(run_dir):  # a cleanly released lock is taken without a word
        assert capsys.readouterr().err == ""


@pytest.fixture
def mount_tmpfs(tmp_path):
    """mount(name, options) -> a fresh tmpfs at tmp_path/name; unmounted afterwards."""
    mounted = []

    def mount(name: str, options: str) -> Path:
        where = tmp_path / name
        where.mkdir()
        proc = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)], check=False,
                              capture_output=True, text=True)
        if proc.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here (needs root, as in CI): {proc.stderr.strip() or proc.returncode}")
        mounted.append(where)
        return where

    yield mount
    for where in reversed(mounted):
        subprocess.run(["umount", "-l", str(where)], check=False)


def fill(disk: Path) -> None:
    """Leave no free block on `disk`."""
    with open(disk / "filler", "wb", buffering=0) as f:  # unbuffered: nothing left to fail at close
        try:
            while True:
                f.write(b"\0" * (1 << 16))
        except OSError as e:
            assert e.errno == errno.ENOSPC


def test_eval_and_ga_refuse_an_out_that_another_process_writes(tmp_path, capsys):
    """`eval` and `ga` hold --out's lock from its creation to their summary.json, as train does:
    while another process holds it, they stop in one line naming it and write nothing."""
    out = tmp_path / "out"
    out.mkdir()
    holder = start_holder(out)
    try:
        before = snapshot(out)
        for argv in (["eval", "--preset", "quick", "--policy", "greedy"],
                     ["ga", "--preset", "quick"]):
            assert main([*argv, "--out", str(out)]) == 2, argv
            line = error_line(capsys.readouterr().err)
            assert f"another process is writing this run directory: PID {holder.pid} " in line, line
            assert snapshot(out) == before, argv
    finally:
        holder.communicate()
    assert main(["eval", "--preset", "quick", "--policy", "lawnmower", "--num-walks", "10", "--out", str(out)]) == 0
    assert runs.is_complete(out) and runlock.holder(out) == {}  # released at the end


def test_a_full_disk_is_one_line_then_two_resumes_at_once_one_runs_and_every_update_is_logged_once(
        mount_tmpfs, monkeypatch, capsys, caplog):
    """A run of 4 updates fills its disk while saving update 4's checkpoint: one line, checkpoint 2 kept. Space
    freed, it is resumed, and a second `--resume` comes while the first trains: it leaves with one
    line naming the first, which trains to the end, no update logged twice. The run's files have
    the umask's mode."""
    disk = mount_tmpfs("disk", "size=3m")
    out = disk / "run"
    real, calls, second = Checkpoints.save, [], []

    def save(self, step, *a, **kw):
        calls.append(step)
        if len(calls) == 2:  # the disk fills while update 4's checkpoint is written
            self.manager.wait_until_finished()
            fill(disk)
        if len(calls) == 3:  # the resumed run, at its first save: another resume starts
            proc = subprocess.Popen(cli("train", "--resume", str(out), "--no-progress"), stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True, env=CHILD_ENV)
            second.append((proc.communicate(timeout=240)[1], proc.returncode))
        real(self, step, *a, **kw)

    monkeypatch.setattr(Checkpoints, "save", save)
    old_umask = os.umask(0o007)  # a team's umask: files rw for the group, where mkstemp gave 0600
    try:
        with caplog.at_level(logging.WARNING):
            assert main(["train", *FLAGS, "--num-updates", "4", "--out", str(out)]) == 2
        line = error_line(capsys.readouterr().err)
        assert line == (f"oc-mappo train: error: disk full while saving update 4 in {out}: free space, then "
                        f"`oc-mappo train --resume {out}` continues from update 2 (inside a sweep: rerun the sweep "
                        "with --resume)"), line
        assert not [r for r in caplog.records if r.levelno >= logging.ERROR]  # Orbax's threads said nothing
        assert committed_steps(out / "checkpoints") == [2] and not runs.is_complete(out)
        before = records(out)[:2]
        (disk / "filler").unlink()
        assert main(["train", "--resume", str(out), "--no-progress"]) == 0
    finally:
        os.umask(old_umask)
    [(err, rc)] = second
    assert rc == 2, err[-2000:]
    line = error_line(err)
    assert line.startswith(f"oc-mappo train: error: {out}: another process is writing this run directory: "
                           f"PID {os.getpid()} on host {socket.gethostname()} since "), line
    got = records(out)
    assert [r["update"] for r in got] == [0, 1, 2, 3] and got[:2] == before  # every update once
    assert runs.is_complete(out) and runlock.holder(out) == {}  # released cleanly: the record emptied
    modes = {name: (out / name).stat().st_mode & 0o777
             for name in ("metrics.jsonl", "config.json", "summary.json", "plans.jsonl", "plan.json")}
    assert set(modes.values()) == {0o660}, modes


def test_an_unwritable_out_or_resume_is_one_line(mount_tmpfs, capsys):
    disk = mount_tmpfs("ro", "size=1m")
    (disk / "run").mkdir()
    (disk / "run" / "config.json").write_text("{}")
    subprocess.run(["mount", "-o", "remount,ro", str(disk)], check=True)
    assert main(["train", *FLAGS, "--out", str(disk / "new")]) == 2
    assert error_line(capsys.readouterr().err) == (f"oc-mappo train: error: --out {disk / 'new'}: cannot write "
                                                   "there (Read-only file system)")
    assert main(["train", "--resume", str(disk / "run")]) == 2
    line = error_line(capsys.readouterr().err)
    assert line.startswith(f"oc-mappo train: error: {disk / 'run'}: cannot write there (Read-only file system)"), line

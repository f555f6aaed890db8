"""One writer per run directory: an exclusive lock on DIR/writer.lock, held while a process writes
DIR (`train`, `train --resume`, `sweep` and its rounds, process 0 of a multi-host run; `eval`, `ga`
and `export` on their --out).

The lock is a POSIX record lock (fcntl.lockf): the kernel releases it when its process ends, however
it ends, and NFSv4 (and NFSv3 with its lock manager) carries it between hosts. The file records the
holder (host, PID, start time, command) for the line a second writer gets; a clean release empties
it, so a lock taken over a record left behind is one whose holder died, and is said so.

POSIX locks belong to the process, and closing any descriptor of the file drops them: so a process
opens the lock file once per directory and counts its nested holds (the CLI and the training loop
both hold it), and nothing else in this package opens the file while it is held.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import socket
import sys
import time
from collections.abc import Iterator
from pathlib import Path

LOCK_FILE = "writer.lock"

# resolved run directory -> [descriptor of its lock file, nested holds]
_HELD: dict[str, list] = {}


class Busy(ValueError):
    """Another live process writes the directory (a one-line message naming it)."""


def _describe(record: dict) -> str:
    what = f"PID {record.get('pid', '?')} on host {record.get('host', '?')} since {record.get('since', '?')}"
    return what + (f" ({record['command']})" if record.get("command") else "")


def _read(fd: int) -> dict:
    os.lseek(fd, 0, os.SEEK_SET)
    text = os.read(fd, 65536).decode("utf-8", "replace").strip()
    if not text:
        return {}
    try:
        record = json.loads(text)
    except ValueError:
        return {"pid": "?", "host": "?", "since": "?", "command": f"unreadable record {text[:60]!r}"}
    return record if isinstance(record, dict) else {}


def holder(run_dir: str | os.PathLike) -> dict:
    """The record of DIR's lock file as it is ({} if none or released); a reader's look, no lock."""
    held = _HELD.get(str(Path(run_dir).resolve()))
    if held is not None:  # through the held descriptor: closing another one would drop the lock
        return _read(held[0])
    try:
        with open(Path(run_dir) / LOCK_FILE, "rb") as f:
            return _read(f.fileno())
    except OSError:
        return {}


def acquire(run_dir: str | os.PathLike) -> None:
    """Take DIR's lock (DIR exists), or raise Busy naming its live holder. Nested calls in one
    process count; each needs its release."""
    run_dir = Path(run_dir)
    key = str(run_dir.resolve())
    if key in _HELD:
        _HELD[key][1] += 1
        return
    path = run_dir / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as e:
        raise ValueError(f"{run_dir}: cannot write there ({e.strerror or e}): the lock file {LOCK_FILE} cannot "
                         "be created") from None
    try:
        fcntl_lock(fd)
    except BlockingIOError:
        record = _read(fd)
        os.close(fd)
        who = _describe(record) if record else "another process (it has not written its record yet)"
        raise Busy(f"{run_dir}: another process is writing this run directory: {who}; wait for it to end or "
                   "stop it, then try again") from None
    except OSError as e:
        os.close(fd)
        raise ValueError(f"{run_dir}: cannot lock {LOCK_FILE} ({e.strerror or e}): this file system has no "
                         "POSIX locks (docs/howto/long-runs.md, \"One writer per run directory\")") from None
    left = _read(fd)
    if left:  # the kernel released it, so its holder is gone: it ended without a clean release
        print(f"{run_dir}: taking over the lock left by {_describe(left)}, which has ended", file=sys.stderr)
    record = {"host": socket.gethostname(), "pid": os.getpid(),
              "since": time.strftime("%Y-%m-%d %H:%M:%S %Z", time.localtime()),
              "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])[:300]}
    try:
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, (json.dumps(record) + "\n").encode())
        os.fsync(fd)
    except OSError as e:
        os.close(fd)  # drops the lock
        raise OSError(e.errno, e.strerror, str(path)) from None
    _HELD[key] = [fd, 1]


def fcntl_lock(fd: int) -> None:
    """Exclusive, non-blocking: BlockingIOError if another process holds it."""
    try:
        import fcntl
    except ImportError:  # not POSIX (Windows): no lock, as the docs say
        return
    try:
        fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
        if e.errno in (errno.EACCES, errno.EAGAIN):
            raise BlockingIOError(e.errno, e.strerror) from None
        raise


def release(run_dir: str | os.PathLike) -> None:
    """Undo one acquire; the last one empties the record (a clean end) and drops the lock."""
    key = str(Path(run_dir).resolve())
    held = _HELD.get(key)
    if held is None:
        return
    held[1] -= 1
    if held[1] > 0:
        return
    fd = _HELD.pop(key)[0]
    with contextlib.suppress(OSError):  # a full disk cannot stop the release: the lock goes with the close
        os.ftruncate(fd, 0)
    os.close(fd)


def is_held(run_dir: str | os.PathLike) -> bool:
    """Whether this process holds DIR's lock."""
    return str(Path(run_dir).resolve()) in _HELD


@contextlib.contextmanager
def hold(run_dir: str | os.PathLike) -> Iterator[None]:
    """Within the block, this process holds DIR's lock (acquire / release)."""
    acquire(run_dir)
    try:
        yield
    finally:
        release(run_dir)

"""Run directories: created empty, refused when they hold something, and finished only when
summary.json, written last and atomically, is there (a directory without it is incomplete,
whatever else it holds). The file formats are in files.py."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from . import runlock
from ..files import (SINKS, MetricsLog, read_json, read_plans, write_atomic, write_json,  # noqa: F401
                     write_plan, write_plans, write_results)


def prepare_out_dir(out: str | os.PathLike, *, flag: str = "--out") -> Path:
    """Create `out`, refusing one that exists and is not empty (nothing gets overwritten)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{flag} {out}: exists and is not a directory")
    if out.exists() and any(p.name != runlock.LOCK_FILE for p in out.iterdir()):  # (a lock left by a failed start)
        raise ValueError(f"{flag} {out}: directory exists and is not empty; choose a new one")
    for parent in out.absolute().parents:  # the nearest existing folder above must be a folder
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"{flag} {out}: {parent} is a file, not a directory")
            break
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise ValueError(f"{flag} {out}: cannot write there ({e.strerror or e})") from None
    return out


@contextlib.contextmanager
def claimed_out_dir(out: str | os.PathLike, *, flag: str = "--out") -> Iterator[Path]:
    """prepare_out_dir, then hold its lock (runlock) for the block: of two writers given the same new
    directory, the second is refused in one line, and one that came and went between the check and
    the lock left files that refuse this one."""
    out = prepare_out_dir(out, flag=flag)
    with runlock.hold(out):
        if any(p.name != runlock.LOCK_FILE for p in out.iterdir()):
            raise ValueError(f"{flag} {out}: directory exists and is not empty; choose a new one")
        yield out


def is_complete(run_dir: str | os.PathLike) -> bool:
    return (Path(run_dir) / "summary.json").is_file()

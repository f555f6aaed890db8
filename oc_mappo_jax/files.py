"""The files of a run directory (config.json, metrics.jsonl, summary.json, plan.json, plans.jsonl)
and how they are written: whole or not at all, so that a reader never sees half a file. Readers
(eval --run, render, plot) need only this module, not the trainer."""

from __future__ import annotations

import contextlib
import json
import os
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

import numpy as np


def _default(o):
    if isinstance(o, (np.generic,)):
        return o.item()
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def json_line(obj: Any) -> str:
    """One JSON object and its newline: a line of metrics.jsonl or plans.jsonl."""
    return json.dumps(obj, default=_default) + "\n"


def write_atomic(path: str | os.PathLike, write: Callable[[TextIO], Any]) -> None:
    """Write a text file atomically: `write(f)` fills a temporary file beside `path`, which is
    synced and renamed over it, so readers see the old file or the new one, never half of one.
    The file gets the mode a plain open gives (0666 less the umask): the temporary file is created
    by os.open, not mkstemp, whose 0600 would hide the file from the rest of a team. A failed
    write removes the temporary file and raises OSError naming `path`."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "w") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        if isinstance(e, OSError):
            raise OSError(e.errno, e.strerror, str(path)) from None
        raise


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Atomic JSON write (write_atomic)."""
    write_atomic(path, lambda f: (json.dump(obj, f, indent=2, default=_default), f.write("\n")))


def write_results(path: str | os.PathLike, obj: Any) -> None:
    """A benchmark's JSON output: parent folders created, written atomically, path printed."""
    Path(path).absolute().parent.mkdir(parents=True, exist_ok=True)
    write_json(path, obj)
    print(f"wrote {path}")


def read_json(path: str | os.PathLike) -> Any:
    with open(path) as f:
        return json.load(f)


# Further destinations of a run directory's metrics (TensorBoard, W&B): resolved run directory ->
# sinks with write(record), restart(step) and close(), registered by `tracking.track` while a run
# trains. Empty unless tracking was asked for.
SINKS: dict[Path, list] = {}


class MetricsLog:
    """Append-only metrics.jsonl: one JSON object a line, written whole and flushed after each
    write (and passed on to the sinks registered for its directory, see SINKS). A process killed
    mid-write can leave a torn last line: `read` skips it (and says so with `torn`), and
    `truncate_after`, which a resume calls, rewrites the file without it."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def _sinks(self) -> list:
        return SINKS.get(self.path.parent.resolve(), []) if SINKS else []

    def write(self, record: dict) -> None:
        try:
            with open(self.path, "a") as f:
                f.write(json_line(record))
                f.flush()
        except OSError as e:  # a full disk: name the file (a write's own error does not)
            raise OSError(e.errno, e.strerror, str(self.path)) from None
        for sink in self._sinks():
            sink.write(record)

    def read(self) -> list[dict]:
        """The records, in order; a torn (unparsable) last line is left out. Any other bad line is a
        ValueError naming the file and line."""
        return self._read()[0]

    def torn(self) -> bool:
        """Whether the file ends in a torn line (a write cut short)."""
        return self._read()[1]

    def _read(self) -> tuple[list[dict], bool]:
        if not self.path.exists():
            return [], False
        with open(self.path, "rb") as f:
            lines = f.read().split(b"\n")
        records, torn = [], False
        for i, line in enumerate(lines):
            if not line.strip():
                continue
            try:
                records.append(json.loads(line))
            except (ValueError, UnicodeDecodeError) as e:
                if any(rest.strip() for rest in lines[i + 1:]):
                    raise ValueError(f"{self.path}: line {i + 1} is not a JSON record ({e})") from None
                torn = True
        return records, torn

    def truncate_after(self, update: int, key: str = "update") -> None:
        """Drop records logged after `update` (a resumed run re-logs what it redoes)."""
        kept = [r for r in self.read() if r.get(key, -1) <= update]
        write_atomic(self.path, lambda f: f.writelines(json_line(r) for r in kept))
        if kept and self._sinks():
            for sink in self._sinks():  # what follows is redone: the sinks drop it from here on
                sink.restart(int(kept[-1].get("env_steps", kept[-1].get(key, 0))) + 1)


def write_plan(out_dir: str | os.PathLike, params, actions, detection_prob_predicted: float) -> None:
    """plan.json as docs/api.md defines it: the scenario, the actions [T][U], and its predicted P."""
    write_json(
        Path(out_dir) / "plan.json",
        {
            "scenario": params.to_dict(),
            "actions": np.asarray(actions).astype(int).tolist(),
            "detection_prob_predicted": float(detection_prob_predicted),
        },
    )


def write_plans(out_dir: str | os.PathLike, lines: list[dict]) -> None:
    """plans.jsonl (one plan object a line, one per evaluated scenario, in order; written atomically)
    and plan.json, its first line."""
    write_atomic(Path(out_dir) / "plans.jsonl",
                 lambda f: f.writelines(json_line(line) for line in lines))
    write_json(Path(out_dir) / "plan.json", lines[0])


def read_plans(path: str | os.PathLike) -> list[dict]:
    """The plan objects of a plans.jsonl, in order."""
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]

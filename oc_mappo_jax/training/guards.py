"""Guards of a long run: SIGINT / SIGTERM become a stop at the next block boundary, non-finite
numbers are caught inside the jitted block and stop the run before its checkpoint, and a policy
that stopped exploring is named once."""

from __future__ import annotations

import errno
import os
import signal
import sys
import threading
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .checkpoint import SaveFailed, committed_steps


class Interrupted(SystemExit):
    """SIGINT or SIGTERM stopped train_run at a block boundary, after saving its checkpoint. A
    SystemExit (status 128 + the signal): the process ends without a traceback, through any caller."""


class WriteFailed(ValueError):
    """A run's file could not be written (OSError): one line naming what, where, why, and the update
    `--resume` continues from (the newest committed checkpoint, which a failed save never touches)."""

    @classmethod
    def of(cls, e: OSError, out: Path) -> WriteFailed:
        if isinstance(e, SaveFailed):
            what = f"saving update {e.step}" if e.step is not None else "saving a checkpoint"
        elif e.filename:
            what = f"writing {os.path.relpath(e.filename, out) if _inside(e.filename, out) else e.filename}"
        else:
            what = "writing"
        why = {errno.ENOSPC: "disk full", errno.EDQUOT: "disk quota exceeded"}.get(e.errno)
        fix = "free space" if why else "make it writable"
        why = why or f"cannot write ({e.strerror or e})"
        steps = committed_steps(out / "checkpoints")
        if not (out / "config.json").is_file():
            return cls(f"{why} while {what} in {out}: {fix}, then run the command again with a new --out "
                       "(nothing was trained)")
        where = f"continues from update {steps[-1]}" if steps else "starts it again from update 0"
        return cls(f"{why} while {what} in {out}: {fix}, then `oc-mappo train --resume {out}` {where} "
                   "(inside a sweep: rerun the sweep with --resume)")


def _inside(path, out: Path) -> bool:
    try:
        Path(path).absolute().relative_to(out.absolute())
        return True
    except ValueError:
        return False


class NonFiniteError(ValueError):
    """An update produced NaN or inf; the run stopped with the checkpoint before it kept."""


class StopRequests:
    """While active (main thread only): SIGINT / SIGTERM ask for a stop at the next block boundary;
    a second one ends the process at once (unsaved, as a kill would: the last checkpoint stays)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum, self._old = None, {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)

    def _handle(self, signum, _frame):
        name = signal.Signals(signum).name
        if self.signum is not None:
            print(f"\n{name} again: stopping now; the run continues from its last checkpoint with --resume",
                  file=sys.stderr, flush=True)
            os._exit(128 + signum)
        self.signum = signum
        print(f"\n{name}: stopping after this block, once its checkpoint is saved ({name} again: stop now)",
              file=sys.stderr, flush=True)

    def pending(self) -> int | None:
        """The signal asked for, agreed over all processes (any process's request stops them all)."""
        if jax.process_count() == 1:
            return self.signum
        from jax.experimental import multihost_utils

        got = multihost_utils.process_allgather(np.int32(self.signum or 0))
        return int(np.max(got)) or None


def finite_flags(state, metrics: dict) -> dict:
    """Traceable: for each float metric and each top-level field of the state, whether all its
    values are finite (state fields as "state.<field>")."""
    flags = {k: jnp.all(jnp.isfinite(v)) for k, v in metrics.items() if jnp.issubdtype(v.dtype, jnp.inexact)}
    groups: dict[str, list] = {}
    for path, leaf in jax.tree_util.tree_flatten_with_path(state)[0]:
        if jnp.issubdtype(leaf.dtype, jnp.inexact):
            name = getattr(path[0], "name", getattr(path[0], "key", str(path[0])))
            groups.setdefault(f"state.{name}", []).append(jnp.all(jnp.isfinite(leaf)))
    flags.update({k: jnp.all(jnp.stack(v)) for k, v in groups.items()})
    return flags


def first_nonfinite(flags: dict) -> tuple[int, list[int], list[str]] | None:
    """Host side, flags {name: bool [M, n]} of one block: None if all finite, else (the first
    update j of the block with a non-finite quantity, the members affected, the quantities)."""
    bad = ~np.stack([np.asarray(v) for v in flags.values()])  # [Q, M, n]
    if not bad.any():
        return None
    j = int(np.flatnonzero(bad.any(axis=(0, 1)))[0])
    names = [k for k, b in zip(flags, bad) if b[:, j].any()]
    return j, np.flatnonzero(bad[:, :, j].any(axis=0)).tolist(), names


def warn_nonfinite(bad: tuple, done: int, warned: set) -> None:
    """Once per member: a non-finite update in a run that goes on (a sweep batch)."""
    j, who, names = bad
    new = [i for i in who if i not in warned]
    if new:
        warned.update(new)
        print(f"\nwarning: member(s) {new} went non-finite at update {done + j} ({', '.join(names)}); "
              "the others train on", file=sys.stderr)


# below this mean entropy per UAV (nats; uniform over 3 actions is 1.10) the sampled policy is
# essentially its argmax, and PPO has nothing left to explore with
DETERMINISTIC_ENTROPY = 0.01


def warn_if_deterministic(m: dict, done: int, total: int, warned: set) -> None:
    """Once per member: its policy stopped exploring with budget left."""
    if "entropy" not in m or done >= total:
        return
    ent = np.asarray(m["entropy"])[:, -1]
    low = [i for i in np.flatnonzero(ent < DETERMINISTIC_ENTROPY).tolist() if i not in warned]
    if low:
        warned.update(low)
        print(f"\nwarning: the policy of member(s) {low} has become deterministic (entropy "
              f"{float(ent[low].min()):.1e}) at update {done} of {total}: the rest of the budget explores nothing",
              file=sys.stderr)

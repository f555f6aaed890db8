"""Orbax checkpoints of a training run: the whole learner state (params, optimiser states, env
states, RNG, update counter) plus the config and metadata as JSON.

Format: each step's metadata records the layout of its state (`FORMAT`). A step of an older
format is read by the names it was saved under and moved into the current layout (`restore`), so
old runs and the shipped pretrained/ policies load for eval, export and load_policy.

Saves are asynchronous (training continues while the previous block is written); `close()` waits
for them, so nothing is lost on a normal exit, and Orbax writes each step to a temporary directory
renamed on completion, so a crash mid-save leaves the previous checkpoint intact: only committed
steps are listed, and a step that cannot be read back whole (corrupt, truncated, another config's)
is a one-line ValueError naming it, never a partly restored state. A byte changed inside a data
file can read back without any error from Orbax or TensorStore, so each save also stores a digest
of every leaf's bits in its metadata, and a restore whose digest differs is refused the same way.
A save that cannot be written (a full disk, a read-only directory) raises SaveFailed naming its
step, and the pages Orbax's threads log about it are dropped; the committed steps stay as they were.

With several processes (jax.distributed) every process calls save and restore on the same
directory (a file system they share); Orbax writes each process's shards and process 0 the
metadata and the commit.
"""

from __future__ import annotations

import errno
import gc
import logging
import os
import re
import sys
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp


# The layout of the saved state. 1 (no "format" in a step's metadata): MAPPO's state had the fields
# actor_params, critic_params, actor_opt, critic_opt, each optimiser state Adam's alone. 2: MAPPO's
# LearnerState(params=Params(actor, critic), opt=OptStates(actor, critic)), each an optax chain's
# state (clipping, then Adam). D3QN's state is the same in both.
FORMAT = 2


_WEIGHT = 2654435761  # odd, so every word's weight is odd


def _words(x, xp):
    """An array's bits as uint32 words (8-byte values two words each, adjacent once raveled), in
    the array module xp (jnp or np)."""
    if x.dtype == xp.bool_:
        return x.astype(xp.uint32)
    narrow = {1: xp.uint8, 2: xp.uint16, 4: xp.uint32, 8: xp.uint32}[x.dtype.itemsize]
    bits = jax.lax.bitcast_convert_type(x, narrow) if xp is jnp else np.ascontiguousarray(x).view(narrow)
    return bits.astype(xp.uint32)


def _leaf_digest(x, xp):
    """uint32 digest of an array's bits: sum of its 32-bit words times odd weights, mod 2^32, so
    any single changed bit changes it, and a random change keeps it with odds 2^-32."""
    words = _words(x, xp).ravel()
    weights = (xp.arange(words.size, dtype=xp.uint32) * xp.uint32(_WEIGHT)) | xp.uint32(1)
    return xp.sum(words * weights, dtype=xp.uint32)


@jax.jit
def _digest_on_devices(leaves: list) -> jax.Array:
    return jnp.stack([_leaf_digest(x, jnp) for x in leaves])


def digest(tree, on_devices: bool | None = None) -> np.ndarray:
    """[leaves] uint32: a digest of each leaf of `tree` (see _leaf_digest). On the host where this
    process holds every leaf whole (no program to compile); on the devices where it holds only its
    shards of a global array (several processes), or with on_devices=True: the same figures."""
    leaves = [jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x
              for x in jax.tree.leaves(tree)]
    if not leaves:
        return np.zeros(0, np.uint32)
    if on_devices is None:
        on_devices = not all(getattr(x, "is_fully_addressable", True) for x in leaves)
    if not on_devices:
        host = [np.asarray(x) for x in leaves]  # (a 64-bit host leaf goes into jit as 32 bits: so here too)
        return np.array([_leaf_digest(x.astype(jax.dtypes.canonicalize_dtype(x.dtype), copy=False), np)
                         for x in host], np.uint32)
    return np.asarray(jax.device_get(_digest_on_devices(leaves)))


class SaveFailed(OSError):
    """A step could not be written (a full disk, a read-only or vanished directory): errno,
    strerror, filename (the checkpoint directory) and `step`, the step whose save failed."""

    def __init__(self, code: int, directory: Path, step: int | None):
        super().__init__(code, os.strerror(code), str(directory))
        self.step = step


class Checkpoints:
    def __init__(self, directory: str | Path, max_to_keep: int = 2):
        self.directory = Path(directory).absolute()
        self.max_to_keep = max_to_keep
        self.closed = False
        self.pending: int | None = None  # the step of the save in flight (or last finished)
        _install_filters()
        self.manager = ocp.CheckpointManager(
            self.directory,
            options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, enable_async_checkpointing=True),
        )

    def save(self, step: int, state, meta: dict) -> None:
        """Start saving `step` in the background. A save that fails (its own or the previous one,
        still in flight) raises SaveFailed naming that step."""
        meta = {**meta, "format": FORMAT, "digest": digest(state).tolist()}
        self._settle()  # Orbax waits for the previous save here anyway; its error is that step's
        self.pending = step
        try:
            self.manager.save(
                step, args=ocp.args.Composite(state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(meta))
            )
        except Exception as e:  # noqa: BLE001  (Orbax, TensorStore and file errors alike)
            raise self._failed(e, step) from None

    def _settle(self) -> None:
        if self.pending is None:
            return
        try:
            self.manager.wait_until_finished()
        except Exception as e:  # noqa: BLE001
            raise self._failed(e, self.pending) from None

    def _failed(self, e: BaseException, step: int | None) -> BaseException:
        """SaveFailed for a write failure (its threads' leftover reports silenced), else `e`."""
        code = write_errno(e)
        if code is None:
            return e
        _quiet_failed_reads(self.directory)  # a failed write leaves the same kind of work behind
        # and the write coroutines Orbax made but never scheduled, which warn when collected
        warnings.filterwarnings("ignore", message=UNSCHEDULED_WRITE_WARNING, category=RuntimeWarning)
        _drop_failed_reads()
        return SaveFailed(code, self.directory, step)

    def latest_step(self) -> int | None:
        return self.manager.latest_step()

    def restore(self, state_like, step: int | None = None):
        """Restore into the structure, shapes and dtypes of `state_like`. -> (state, meta).
        A checkpoint of another config (other shapes) raises ValueError naming the directory; one
        of an older format is read in its own layout and moved into `state_like`'s (`upgrade`)."""
        step = self.latest_step() if step is None else step
        if step is None:
            raise ValueError(f"checkpoint {self.directory}: no checkpoint found to resume from")
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, state_like)
        _quiet_failed_reads(self.directory)  # before the read: a failed one reports while it fails
        error, fmt = None, FORMAT
        try:
            fmt = self.manager.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"].get(
                "format", 1)
            if fmt != FORMAT:  # read as saved: the layout the step's own metadata describes
                saved = ocp.StandardCheckpointHandler().metadata(self.directory / str(step) / "state")
                target = jax.tree.map(lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype), getattr(saved, "tree", saved))
            out = self.manager.restore(
                step,
                args=ocp.args.Composite(state=ocp.args.StandardRestore(target if fmt != FORMAT else abstract),
                                        meta=ocp.args.JsonRestore()),
            )
        except (ValueError, KeyError, TypeError, AttributeError) as e:
            error = f"does not match the config: {_first_line(e)}"
            if "DATA_LOSS" in str(e) or "checksum" in str(e):
                error = f"cannot be read back (corrupt or truncated): {_first_line(e)}"
        except Exception as e:  # noqa: BLE001  (Orbax, TensorStore and file errors of a damaged step)
            error = f"cannot be read back (corrupt or truncated?): {_root_line(e)}"
        if error is not None:
            _drop_failed_reads()
            raise ValueError(f"checkpoint {self.directory} (step {step}) {error}")
        _READ_DIRS.discard(str(self.directory))  # read whole: nothing of it is left to report
        meta = out["meta"]
        if not isinstance(meta, dict) or meta.get("update") != step:
            raise ValueError(f"checkpoint {self.directory} (step {step}): its metadata {meta!r} is not this step's")
        if not isinstance(fmt, int) or fmt > FORMAT:
            raise ValueError(f"checkpoint {self.directory} (step {step}) is of format {fmt!r}, newer than this "
                             f"oc-mappo reads (1 to {FORMAT})")
        meta.pop("format", None)
        saved = meta.pop("digest", None)  # absent in checkpoints written before digests
        got = digest(out["state"]).tolist()
        if saved is not None and (got != saved if fmt == FORMAT else sorted(got) != sorted(saved)):
            raise ValueError(f"checkpoint {self.directory} (step {step}) cannot be read back (corrupt: its "
                             "content differs from what was saved)")  # (an old layout's leaves come in another order)
        if fmt == FORMAT:
            return out["state"], meta
        try:
            return upgrade(out["state"], abstract), meta
        except ValueError as e:
            raise ValueError(f"checkpoint {self.directory} (step {step}) does not match the config: {e}") from None

    def drop_beyond_kept(self) -> list[int]:
        """Delete the oldest steps beyond `max_to_keep`; -> the steps deleted. Orbax deletes old steps
        only after the next save has committed, so a kill between that commit and the deletion leaves one
        step too many, and a resumed run that has nothing left to save would never drop it. Call it once
        a resume has read the latest step back, never from a reader of someone else's run."""
        steps = sorted(self.manager.all_steps())
        extra = steps[: max(len(steps) - self.max_to_keep, 0)]
        for step in extra:
            self.manager.delete(step)
        return extra

    def close(self) -> None:
        """Wait for the save in flight (SaveFailed if it fails) and release the manager."""
        if self.closed:
            return
        self.closed = True
        try:
            self._settle()
        finally:
            try:
                self.manager.close()
            except Exception as e:  # a failed save can fail its close too
                if write_errno(e) is None:
                    raise


def upgrade(saved, like):
    """A state read in an older format's layout (nested dicts and lists, as Orbax reads a tree by
    its own metadata) -> the tree of `like` (leaves: shapes and dtypes, and shardings if any). Each
    leaf is looked up under its current key path, else under the path format 1 kept it at."""
    leaves = []
    for path, want in jax.tree_util.tree_flatten_with_path(like)[0]:
        keys = tuple(_key(k) for k in path)
        x = _lookup(saved, keys)
        if x is None:
            x = _lookup(saved, format_1_keys(keys))
        if x is None or tuple(x.shape) != tuple(want.shape):
            where = "/".join(map(str, keys))
            raise ValueError(f"{where}: " + ("not in it" if x is None else f"shape {tuple(x.shape)}, "
                                            f"expected {tuple(want.shape)}"))
        x = jnp.asarray(x, want.dtype)
        leaves.append(x if getattr(want, "sharding", None) is None else jax.device_put(x, want.sharding))
    return jax.tree.unflatten(jax.tree.structure(like), leaves)


def format_1_keys(keys: tuple) -> tuple:
    """The key path format 1 kept a leaf at, from its current one: MAPPO's params/actor/... was
    actor_params/..., and opt/actor/<index in the optax chain>/.../mu/... was actor_opt/mu/..."""
    for j in range(len(keys) - 1):
        if keys[j] in ("params", "opt") and keys[j + 1] in ("actor", "critic"):
            rest = list(keys[j + 2:])
            while keys[j] == "opt" and rest and isinstance(rest[0], int):
                rest.pop(0)
            return keys[:j] + (f"{keys[j + 1]}_{keys[j]}",) + tuple(rest)
    return keys


def _key(k) -> str | int:
    for attr in ("name", "key", "idx"):
        if hasattr(k, attr):
            return getattr(k, attr)
    return str(k)


def _lookup(tree, keys: tuple):
    for k in keys:
        try:
            tree = tree[k]
        except (KeyError, IndexError, TypeError):
            return None
    return tree if hasattr(tree, "shape") else None


def committed_steps(directory: str | Path) -> list[int]:
    """The steps committed in a checkpoint directory, from its listing alone (Orbax renames a
    step's temporary directory to its number once the step is whole), sorted."""
    try:
        return sorted(int(p.name) for p in Path(directory).iterdir() if p.name.isdigit() and p.is_dir())
    except OSError:
        return []


# errors of a write that could not be done, as the file system or TensorStore words them
_WRITE_ERRORS = {errno.ENOSPC: "No space left on device", errno.EDQUOT: "Disk quota exceeded",
                 errno.EROFS: "Read-only file system", errno.EACCES: "Permission denied",
                 errno.ENOENT: "No such file or directory", errno.EIO: "Input/output error"}


def write_errno(e: BaseException | None) -> int | None:
    """The errno of a failed write somewhere in `e`'s chain (an OSError's, or TensorStore's
    os_error_code / message), or None if it is not one."""
    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, OSError) and e.errno in _WRITE_ERRORS:
            return e.errno
        text = str(e)
        code = re.search(r"os_error_code='(\d+)'", text)
        if code and int(code.group(1)) in _WRITE_ERRORS:
            return int(code.group(1))
        for c, words in _WRITE_ERRORS.items():
            if words in text and c != errno.ENOENT:
                return c
        e = e.__cause__ or e.__context__
    return None


def _root_line(e: BaseException) -> str:
    """'Type: first line' of the innermost exception of a chain: for a damaged step it is
    TensorStore's own error (which key, which byte range), where Orbax's wrapper holds a repr of the
    whole array spec. (Returns a string only: an exception kept alive would keep the failed reads'
    coroutines alive past `_drop_failed_reads`, and they would print pages at exit.)"""
    while (e.__cause__ or e.__context__) is not None:
        e = e.__cause__ or e.__context__
    return f"{type(e).__name__}: {_first_line(e)}"


def _first_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return text[0][:300] if text else type(e).__name__


def _drop_failed_reads() -> None:
    """Collect the failed read's pending asyncio tasks now, so few are left to be finalised at exit
    (what they report is dropped by the filters of _quiet_failed_reads)."""
    gc.collect()


# What Python says of a failed save's leftover write coroutines when they are collected (pytest's
# filterwarnings names it too: its per-test filters replace the one a failed save installs)
UNSCHEDULED_WRITE_WARNING = r"coroutine 'async_serialize_from_host\.<locals>\.write_fragment' was never awaited"


# Checkpoint directories being read or whose read failed, in this process: an error report that
# names one is noise from a failed read (a good read reports nothing and is taken off the set).
_READ_DIRS: set[str] = set()


def _from_a_failed_read(exc) -> bool:
    """The error of a failed read's leftover work: Orbax's and TensorStore's messages name the
    directory (TensorStore's as `local file "DIR/..."`, Orbax's inside its array spec), and
    TensorStore's late callbacks find Orbax's event loop closed."""
    if exc is None:
        return False
    text = str(exc)
    return (isinstance(exc, RuntimeError) and text == "Event loop is closed") or any(d in text for d in _READ_DIRS)


class _FailedReadFilter(logging.Filter):
    """asyncio's "Task / Future / _GatheringFuture exception was never retrieved" of a failed read."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not (record.exc_info and _from_a_failed_read(record.exc_info[1]))


_FAILED_READ_FILTER = _FailedReadFilter()


class _FailedWriteFilter(logging.Filter):
    """Orbax's own error reports (through absl) of a save that failed to write: its threads log each
    failure with its traceback, in pages, before the save's error reaches the caller, which
    reports it in one line (SaveFailed)."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno < logging.ERROR:
            return True
        exc = record.exc_info[1] if record.exc_info else None
        if write_errno(exc) is None and write_errno(Exception(record.getMessage())) is None:
            return True
        _FAILED_SAVES.add(record.thread)  # its TensorStore callbacks come next (see except_hook)
        return False


# threads whose save failed to write, in this process: from then on TensorStore's late callbacks
# (RuntimeError "Event loop is closed") are noise of it
_FAILED_SAVES: set = set()


_FAILED_WRITE_FILTER = _FailedWriteFilter()


def _quiet_failed_reads(directory: Path) -> None:
    """A failed read leaves work behind that reports, in pages, what restore reports in one line:
    its asyncio tasks and futures (through the asyncio logger), Orbax's read coroutines finalised
    late (through sys.unraisablehook) and TensorStore's callbacks, some while the read is still
    failing (through sys.excepthook). So before each read, its directory is noted (and dropped again
    if the read succeeds) and each of the three channels gets a filter that drops exactly those
    reports (once per channel; a hook that was replaced since, e.g. by pytest, gets it again);
    everything else passes on."""
    _READ_DIRS.add(str(directory))
    _install_filters()


def _install_filters() -> None:
    """The filters of _quiet_failed_reads, on each channel once; they drop nothing until a read
    (or a save) has failed. Also installed by every Checkpoints, as a failed save's threads report
    before the save's error reaches the caller."""
    logging.getLogger("asyncio").addFilter(_FAILED_READ_FILTER)  # the same object: added once
    logging.getLogger("absl").addFilter(_FAILED_WRITE_FILTER)
    if not getattr(sys.unraisablehook, "_oc_mappo", False):
        before_unraisable = sys.unraisablehook

        def unraisable_hook(unraisable):
            if not _from_a_failed_read(unraisable.exc_value):
                before_unraisable(unraisable)

        unraisable_hook._oc_mappo = True
        sys.unraisablehook = unraisable_hook
    if not getattr(sys.excepthook, "_oc_mappo", False):
        before_except = sys.excepthook

        def except_hook(kind, value, tb):  # only the callbacks' error: never hide a real crash
            if not (kind is RuntimeError and str(value) == "Event loop is closed" and (_READ_DIRS or _FAILED_SAVES)):
                before_except(kind, value, tb)

        except_hook._oc_mappo = True
        sys.excepthook = except_hook

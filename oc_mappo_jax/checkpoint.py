"""Orbax checkpoints of a training run: the whole RunnerState (params, optimiser states, env
states, RNG, update counter) plus the config and metadata as JSON.

Saves are asynchronous (training continues while the previous block is written); `close()` waits
for them, so nothing is lost on a normal exit, and Orbax writes each step to a temporary directory
renamed on completion, so a crash mid-save leaves the previous checkpoint intact: only committed
steps are listed, and a step that cannot be read back whole (corrupt, truncated, another config's)
is a one-line ValueError naming it, never a partly restored state.

With several processes (jax.distributed) every process calls save and restore on the same
directory (a file system they share); Orbax writes each process's shards and process 0 the
metadata and the commit.
"""

from __future__ import annotations

import gc
import logging
from pathlib import Path

import jax
import orbax.checkpoint as ocp


class Checkpoints:
    def __init__(self, directory: str | Path, max_to_keep: int = 2):
        self.directory = Path(directory).absolute()
        self.closed = False
        self.manager = ocp.CheckpointManager(
            self.directory,
            options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, enable_async_checkpointing=True),
        )

    def save(self, step: int, state, meta: dict) -> None:
        self.manager.save(
            step, args=ocp.args.Composite(state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(meta))
        )

    def latest_step(self) -> int | None:
        return self.manager.latest_step()

    def restore(self, state_like, step: int | None = None):
        """Restore into the structure, shapes and dtypes of `state_like`. -> (state, meta).
        A checkpoint of another config (other shapes) raises ValueError naming the directory."""
        step = self.latest_step() if step is None else step
        if step is None:
            raise ValueError(f"checkpoint {self.directory}: no checkpoint found to resume from")
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, state_like)
        error = None
        try:
            out = self.manager.restore(
                step,
                args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract), meta=ocp.args.JsonRestore()),
            )
        except (ValueError, KeyError, TypeError) as e:
            error = f"does not match the config: {_first_line(e)}"
            if "DATA_LOSS" in str(e) or "checksum" in str(e):
                error = f"cannot be read back (corrupt or truncated): {_first_line(e)}"
        except Exception as e:  # noqa: BLE001  (Orbax, TensorStore and file errors of a damaged step)
            error = f"cannot be read back (corrupt or truncated?): {type(e).__name__}: {_first_line(e)}"
        if error is not None:
            _drop_failed_reads()
            raise ValueError(f"checkpoint {self.directory} (step {step}) {error}")
        meta = out["meta"]
        if not isinstance(meta, dict) or meta.get("update") != step:
            raise ValueError(f"checkpoint {self.directory} (step {step}): its metadata {meta!r} is not this step's")
        return out["state"], meta

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self.manager.wait_until_finished()
        self.manager.close()


def _first_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return text[0][:300] if text else type(e).__name__


def _drop_failed_reads() -> None:
    """Collect the failed read's pending asyncio tasks now, without asyncio's "Task exception was
    never retrieved" report of each (pages of TensorStore errors behind the one-line error)."""
    log = logging.getLogger("asyncio")
    before, log.disabled = log.disabled, True
    try:
        gc.collect()
    finally:
        log.disabled = before

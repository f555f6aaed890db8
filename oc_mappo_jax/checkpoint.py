"""Orbax checkpoints of a training run: the whole RunnerState (params, optimiser states, env
states, RNG, update counter) plus the config and metadata as JSON.

Saves are asynchronous (training continues while the previous block is written); `close()` waits
for them, so nothing is lost on a normal exit, and Orbax writes each step to a temporary directory
renamed on completion, so a crash mid-save leaves the previous checkpoint intact.
"""

from __future__ import annotations

from pathlib import Path

import jax
import orbax.checkpoint as ocp


class Checkpoints:
    def __init__(self, directory: str | Path, max_to_keep: int = 2):
        self.directory = Path(directory).absolute()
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
        try:
            out = self.manager.restore(
                step,
                args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract), meta=ocp.args.JsonRestore()),
            )
        except (ValueError, KeyError, TypeError) as e:
            raise ValueError(f"checkpoint {self.directory} (step {step}) does not match the config: {e}") from None
        return out["state"], out["meta"]

    def close(self) -> None:
        self.manager.wait_until_finished()
        self.manager.close()

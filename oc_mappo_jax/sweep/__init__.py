"""Hyperparameter sweeps: Optuna asks, and one training run trains a batch of its trials at once.

space (what is searched) -> storage (where the study lives) -> study (opened, created or resumed)
-> workers (who runs which trial; heartbeats; dead workers' trials retried) -> loop (rounds of ask,
train, tell) -> report (the files rewritten after every batch). `run_sweep` is the entry point."""

from .loop import run_sweep
from .study import sweep_spec
from .report import write_outputs
from .space import DEFAULT_SPACE, DEFAULT_STUDY, NOT_IN_SPACE, SAMPLERS, Space, parse_space, read_space
from .storage import DEFAULT_GRACE_S, open_storage

__all__ = ["DEFAULT_GRACE_S", "DEFAULT_SPACE", "DEFAULT_STUDY", "NOT_IN_SPACE", "SAMPLERS", "Space", "open_storage",
           "parse_space", "read_space", "run_sweep", "sweep_spec", "write_outputs"]

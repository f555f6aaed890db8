"""Hyperparameter sweeps: Optuna asks, and one training run trains a batch of its trials at once.

space (what is searched) -> storage (where the study lives) -> loop (rounds of ask, train, tell)
-> report (the files rewritten after every batch). `run_sweep` is the entry point."""

from .loop import run_sweep, sweep_spec
from .report import write_outputs
from .space import DEFAULT_SPACE, DEFAULT_STUDY, NOT_IN_SPACE, SAMPLERS, Space, parse_space, read_space
from .storage import open_storage

__all__ = ["DEFAULT_SPACE", "DEFAULT_STUDY", "NOT_IN_SPACE", "SAMPLERS", "Space", "open_storage", "parse_space",
           "read_space", "run_sweep", "sweep_spec", "write_outputs"]

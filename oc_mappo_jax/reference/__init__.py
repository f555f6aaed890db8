"""Independent, plainly written NumPy reference of the search model in docs/model.md.

Written from docs/model.md alone (not from oc_mappo_jax.env.dynamics) so that tests can compare the
JAX environment against it: numpy_env.py is the model, one scenario at a time; batch.py's
`NumpyBatchEnv` steps a batch of them with array ops, the comparator of the benchmarks.
"""

from .batch import NumpyBatchEnv
from .numpy_env import (
    HEADING_DELTAS,
    np_available_actions,
    np_diffuse,
    np_footprint,
    np_initial_tpm,
    np_monte_carlo,
    np_move,
    np_reset,
    np_rollout,
    np_separation_violations,
    np_shield,
    np_step,
)

__all__ = [name for name in dir() if not name.startswith("_")]

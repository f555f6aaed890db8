"""Independent, plainly written NumPy reference of the search model in docs/model.md.

Written from docs/model.md alone (not from oc_mappo_jax.env.dynamics) so that tests can compare the
JAX environment against it. `NumpyBatchEnv` is the vectorised NumPy comparator used by benchmarks.
"""

from .numpy_env import (
    HEADING_DELTAS,
    NumpyBatchEnv,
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
    random_scenario,
    random_static,
    stack_params,
)

__all__ = [name for name in dir() if not name.startswith("_")]

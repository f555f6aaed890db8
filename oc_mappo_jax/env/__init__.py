"""The search model: pure, jittable, vmappable functions over EnvParams / EnvState."""

import types as _types

from .core import EnvState, Trajectory, available_actions, check_actions, initial_tpm, reset, rollout, step, step_state
from .dynamics import (
    HEADING_DELTAS,
    NUM_ACTIONS,
    active_mask,
    area_mask,
    diffuse,
    footprint_masks,
    miss_likelihood,
    move,
    scan_update,
    joint_actions,
    joint_moves,
    separation_violations,
    shield,
    valid_area,
    walk_target,
)
from .montecarlo import (
    detect_walks,
    detection_probability,
    monte_carlo_detection,
    predicted_detection,
    predicted_detection_of_plan,
)
from .observe import GLOBAL_CHANNELS, global_state, obs_channels, observe
from .params import EnvParams, validate
from .presets import (
    PRESETS,
    SPACES,
    Preset,
    ScenarioSpace,
    check_cells,
    check_fleet_size,
    corner_formation,
    envelope,
    fleet_cells,
    fleet_formation,
    fleet_horizon,
    fleet_params,
    get_preset,
    get_space,
    pad_params,
    register_preset,
    register_space,
    sample_cells,
    sample_scenario,
)

# Every public name, submodules aside (docs/api.md documents each; tests/test_docs.py checks it).
__all__ = [n for n, v in dict(globals()).items() if not n.startswith("_") and not isinstance(v, _types.ModuleType)]

"""The search model: pure, jittable, vmappable functions over EnvParams / EnvState."""

from .core import EnvState, Trajectory, available_actions, initial_tpm, reset, rollout, step, step_state
from .dynamics import (
    HEADING_DELTAS,
    NUM_ACTIONS,
    diffuse,
    footprint_masks,
    miss_likelihood,
    move,
    scan_update,
    separation_violations,
    walk_target,
)
from .montecarlo import detect_walks, monte_carlo_detection, predicted_detection, predicted_detection_of_plan
from .observe import GLOBAL_CHANNELS, global_state, obs_channels, observe
from .params import EnvParams, validate
from .presets import PRESETS, Preset, get_preset, register_preset, sample_scenario

__all__ = [name for name in dir() if not name.startswith("_")]

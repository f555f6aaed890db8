"""Named scenarios, chosen by name everywhere (CLI, experiments, tests).

A preset is an EnvParams plus its training distribution: how far (in cells, uniformly per axis)
each environment's target start may deviate from the preset's at every reset (paper 5.3).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .params import EnvParams


@dataclasses.dataclass(frozen=True)
class Preset:
    name: str
    env: EnvParams
    target_spread: int  # 0 = fixed scenario
    doc: str


PRESETS: dict[str, Preset] = {}


def register_preset(preset: Preset) -> Preset:
    if preset.name in PRESETS:
        raise ValueError(f"preset {preset.name!r} is already registered")
    PRESETS[preset.name] = preset
    return preset


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}") from None


def sample_scenario(key: jax.Array, params: EnvParams, target_spread: int) -> EnvParams:
    """Draw one training scenario: the target start moved uniformly within +-target_spread cells
    on each axis (clipped to the grid). Jittable and vmappable over keys."""
    base = jnp.asarray(params.target_start, jnp.int32)
    if target_spread == 0:  # still an array, so the pytree has one structure whatever the spread
        return params.replace(target_start=base)
    d = jax.random.randint(key, (2,), -target_spread, target_spread + 1)
    lim = jnp.array([params.height - 1, params.width - 1])
    return params.replace(target_start=jnp.clip(base + d, 0, lim))


register_preset(
    Preset(
        "paper",
        EnvParams(),
        0,
        "The paper's scenario: 32x32, 3 UAVs from the lower-left corner heading NE, target lost at "
        "(20, 20), 60 steps, p=0.9, 3x3 footprint, separation 2.",
    )
)
register_preset(
    Preset(
        "various",
        EnvParams(),
        6,
        "The paper scenario with the target start drawn uniformly within +-6 cells of (20, 20).",
    )
)
register_preset(
    Preset(
        "quick",
        EnvParams(
            height=16,
            width=16,
            num_uavs=2,
            max_steps=24,
            target_start=(9, 9),
            time_since_lost=2,
            uav_starts=((0, 0), (0, 2)),
            uav_headings=(1, 1),
        ),
        0,
        "Small and fast (README default, tests): 16x16, 2 UAVs, target lost 2 steps before at (9, 9), "
        "24 steps.",
    )
)

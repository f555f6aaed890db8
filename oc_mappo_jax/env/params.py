"""EnvParams: every number that defines a search scenario, validated at construction.

Shape-defining fields (grid size, number of UAVs, footprint radius, modes, separation rule) are static
(`pytree_node=False`): changing them means a new compile. Scenario fields (target start, time since
lost, UAV starts and headings, p_detect, penalties) are pytree leaves, so a batch of *different*
scenarios is one EnvParams whose leaves carry a leading batch axis, and `jax.vmap` maps over it.

Size fields (SIZE_FIELDS: `active`, `valid_height`, `valid_width`, `horizon`) let one compiled
program run smaller envs padded into its static shapes: a valid area inside the static grid, a
fleet of which some UAVs are masked out, an episode shorter than max_steps (docs/model.md,
"Padded grids and masked UAVs"). They are leaves too; None, the default, means "no padding", which
the env tells apart at trace time, so an unpadded env compiles exactly as it did without them.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import jax
import numpy as np
from flax import struct

from ..config_io import check_fields

BAYES_MODES = ("exact", "paper")
BOUNDARIES = ("reflect", "absorb")
REWARD_MODES = ("oc", "sparse")
TPM_INITS = ("onehot", "gaussian")
SEPARATIONS = ("penalty", "shield", "shield-ahead")

# Fields that are pytree leaves: they may differ per environment inside one vmapped batch.
SCENARIO_FIELDS = (
    "p_detect",
    "separation_penalty",
    "target_start",
    "time_since_lost",
    "uav_starts",
    "uav_headings",
    "reward_scale",
    "init_sigma",
)
# Pytree leaves that pad a smaller env into the static shapes; None (the default) = no padding.
SIZE_FIELDS = ("active", "valid_height", "valid_width", "horizon")


def _size(help: str):
    """A size leaf: None by default (no padding). No CLI flag: programs that mix sizes set it."""
    return dataclasses.field(default=None, metadata={"doc": help})


def _static(default, *, help: str, choices: tuple = ()):
    """A shape or mode field (a new value is a new compile), with the help and choices the CLI shows."""
    return struct.field(pytree_node=False, default=default, metadata={"help": help, "choices": choices})


def _leaf(default, *, help: str):
    """A scenario leaf (batched under vmap), with the help the CLI shows."""
    return dataclasses.field(default=default, metadata={"help": help, "choices": ()})


@struct.dataclass
class EnvParams:
    """One search scenario (or, with a leading batch axis on the scenario leaves, a batch of them).

    Defaults are the "paper" preset (docs/model.md). Invalid values raise ValueError naming the field.
    """

    # --- static: shapes and modes -------------------------------------------------------------
    height: int = _static(32, help="grid rows")
    width: int = _static(32, help="grid columns")
    num_uavs: int = _static(3, help="number of UAVs (give --uav-starts/--uav-headings to match)")
    sensor_radius: int = _static(1, help="footprint Chebyshev radius (1 = 3x3)")
    min_separation: int = _static(2, help="min Chebyshev distance between UAVs")
    max_steps: int = _static(60, help="episode length T")
    turn_steps: int = _static(1, help="max turn alpha in units of 45 degrees")
    bayes: str = _static("exact", help="scan update: exact posterior or paper Eq. 2", choices=BAYES_MODES)
    boundary: str = _static("reflect", help="target motion at the border", choices=BOUNDARIES)
    reward_mode: str = _static("oc", help="oc objective or sparse detection reward", choices=REWARD_MODES)
    tpm_init: str = _static("onehot", help="initial TPM shape", choices=TPM_INITS)
    separation: str = _static("penalty", help="penalty: a breaking pair costs --separation-penalty; shield: the "
                                              "env replaces a breaking joint action with the nearest safe one (the "
                                              "preset's); shield-ahead: also one leading into a dead end, the "
                                              "border clip a last resort", choices=SEPARATIONS)  # see dynamics.shield
    # --- scenario leaves ----------------------------------------------------------------------
    p_detect: Any = _leaf(0.9, help="detection probability tp on a footprint cell, in (0, 1]")
    separation_penalty: Any = _leaf(1.0, help="penalty per breaking pair per step")
    target_start: Any = _leaf((20, 20), help="target's last known cell 'ROW,COL'")
    time_since_lost: Any = _leaf(0, help="diffusion steps before the UAVs start")
    uav_starts: Any = _leaf(((0, 0), (0, 2), (2, 0)), help="UAV start cells 'R,C;R,C;...'")
    uav_headings: Any = _leaf((1, 1, 1), help="UAV start headings 0..7 'K,K,...'")
    reward_scale: Any = _leaf(10.0, help="OC reward scale (paper: 10)")
    init_sigma: Any = _leaf(1.0, help="width in cells of the initial map with --tpm-init gaussian")
    # --- size leaves (None = no padding) ------------------------------------------------------
    active: Any = _size("bool [num_uavs]: the UAVs that fly; a masked one is parked and scans nothing")
    valid_height: Any = _size("rows of the valid area (rows 0..valid_height-1); the rest is padding")
    valid_width: Any = _size("columns of the valid area (columns 0..valid_width-1)")
    horizon: Any = _size("episode length <= max_steps: truncation and the time-left plane use it")

    def __post_init__(self):
        # flax re-runs __init__ when JAX unflattens the pytree (under jit/vmap the leaves are
        # tracers or placeholders); validate only values a user actually handed us.
        # (JAX also rebuilds it with every leaf None, e.g. for shardings: nothing handed over then)
        leaves = jax.tree_util.tree_leaves([getattr(self, f) for f in SCENARIO_FIELDS + SIZE_FIELDS])
        if leaves and all(_is_concrete(x) for x in leaves):
            validate(self)

    # --- conveniences -------------------------------------------------------------------------
    @property
    def footprint(self) -> int:
        return 2 * self.sensor_radius + 1

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """Leading batch shape of the scenario leaves (() for a single scenario)."""
        return np.shape(np.asarray(self.target_start))[:-1]

    def to_dict(self) -> dict:
        """JSON-ready dict of every field (arrays become nested lists)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = np.asarray(v).tolist() if not isinstance(v, str) else v
        return out

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, d: dict) -> "EnvParams":
        check_fields(cls, d)
        kw = {}
        for k, v in d.items():
            if k in ("target_start",) and isinstance(v, list):
                v = tuple(v)
            elif k == "uav_starts" and isinstance(v, list):
                v = tuple(tuple(x) for x in v)
            elif k in ("uav_headings", "active") and isinstance(v, list):
                v = tuple(v)
            kw[k] = v
        return cls(**kw)


def _is_concrete(x) -> bool:
    """A value a user handed us (strings included: they are wrong and must be reported), as
    opposed to a tracer or placeholder JAX puts in while it unflattens."""
    if isinstance(x, jax.core.Tracer):
        return False
    return isinstance(x, (int, float, bool, str, np.ndarray, np.number, np.bool_, np.str_, jax.Array))


def _err(field: str, msg: str) -> ValueError:
    return ValueError(f"EnvParams.{field}: {msg}")


def validate(p: EnvParams) -> None:
    """Raise ValueError naming the first invalid field; works on batched scenario leaves too."""
    for name in ("height", "width", "num_uavs", "max_steps", "turn_steps"):
        v = getattr(p, name)
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
            raise _err(name, f"must be a positive int, got {v!r}")
    for name in ("sensor_radius", "min_separation"):
        v = getattr(p, name)
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0:
            raise _err(name, f"must be a non-negative int, got {v!r}")
    if p.turn_steps > 3:
        raise _err("turn_steps", f"must be 1..3 (alpha = 45..135 degrees), got {p.turn_steps}")
    if p.footprint > min(p.height, p.width):
        raise _err(
            "sensor_radius",
            f"footprint {p.footprint}x{p.footprint} does not fit the {p.height}x{p.width} grid",
        )
    for name, allowed in (
        ("bayes", BAYES_MODES),
        ("boundary", BOUNDARIES),
        ("reward_mode", REWARD_MODES),
        ("tpm_init", TPM_INITS),
        ("separation", SEPARATIONS),
    ):
        v = getattr(p, name)
        if v not in allowed:
            raise _err(name, f"unknown mode {v!r}; choose one of {allowed}")

    def arr(name, dtype=float):
        try:
            a = np.asarray(getattr(p, name))
        except Exception as e:  # ragged tuples and the like
            raise _err(name, f"cannot be read as an array: {e}") from None
        if not np.issubdtype(a.dtype, np.number) and a.dtype != np.bool_:
            raise _err(name, f"must be numeric, got {getattr(p, name)!r}")
        if dtype is int and not np.all(a == np.round(a)):
            raise _err(name, f"must hold integers, got {getattr(p, name)!r}")
        return a

    pd = arr("p_detect")
    if not np.all((pd > 0) & (pd <= 1)):
        raise _err("p_detect", f"must lie in (0, 1], got {p.p_detect!r}")
    for name in ("separation_penalty",):
        if not np.all(arr(name) >= 0):
            raise _err(name, f"must be >= 0, got {getattr(p, name)!r}")
    if not np.all(arr("reward_scale") > 0):
        raise _err("reward_scale", f"must be > 0, got {p.reward_scale!r}")
    if not np.all(arr("init_sigma") > 0):
        raise _err("init_sigma", f"must be > 0, got {p.init_sigma!r}")
    tsl = arr("time_since_lost", int)
    if not np.all(tsl >= 0):
        raise _err("time_since_lost", f"must be >= 0, got {p.time_since_lost!r}")

    # the size leaves: a valid area inside the static grid, the UAVs that fly, the horizon
    if p.horizon is not None:
        hz = arr("horizon", int)
        if not np.all((hz >= 1) & (hz <= p.max_steps)):
            raise _err("horizon", f"must lie in 1..max_steps={p.max_steps}, got {p.horizon!r}")
    area = []
    for name, static in (("valid_height", p.height), ("valid_width", p.width)):
        if getattr(p, name) is None:
            area.append(np.asarray(static))
            continue
        v = arr(name, int)
        if not np.all((v >= p.footprint) & (v <= static)):
            raise _err(name, f"must lie in {p.footprint}..{static} (the footprint's side up to the static grid's), "
                             f"got {getattr(p, name)!r}")
        area.append(v)
    vh, vw = area
    where = "" if p.valid_height is None and p.valid_width is None else " valid area of the"

    ts = arr("target_start", int)
    if ts.shape[-1:] != (2,):
        raise _err("target_start", f"must be (row, col), got shape {ts.shape}")
    if not np.all((ts[..., 0] >= 0) & (ts[..., 0] < vh) & (ts[..., 1] >= 0) & (ts[..., 1] < vw)):
        raise _err("target_start", f"{p.target_start!r} is off the{where} {p.height}x{p.width} grid")

    us = arr("uav_starts", int)
    if us.shape[-2:] != (p.num_uavs, 2):
        raise _err("uav_starts", f"must be {p.num_uavs} (row, col) pairs (num_uavs), got shape {us.shape}")
    if not np.all((us[..., 0] >= 0) & (us[..., 0] < p.height) & (us[..., 1] >= 0) & (us[..., 1] < p.width)):
        raise _err("uav_starts", f"{p.uav_starts!r} puts a UAV off the {p.height}x{p.width} grid")
    act = np.ones(us.shape[:-1], bool)
    if p.active is not None:
        a = arr("active")
        if a.shape[-1:] != (p.num_uavs,) or not np.all((a == 0) | (a == 1)):
            raise _err("active", f"must be {p.num_uavs} flags 0/1 (num_uavs), got {p.active!r}")
        if not np.all(np.any(a, -1)):
            raise _err("active", f"masks every UAV out: {p.active!r}")
        act = act & a.astype(bool)
    inside = (us[..., 0] < np.asarray(vh)[..., None]) & (us[..., 1] < np.asarray(vw)[..., None])
    if not np.all(inside | ~act):
        raise _err("uav_starts", f"{p.uav_starts!r} puts an active UAV off the{where} {p.height}x{p.width} grid")
    uh = arr("uav_headings", int)
    if uh.shape[-1:] != (p.num_uavs,):
        raise _err("uav_headings", f"must be {p.num_uavs} ints (num_uavs), got shape {uh.shape}")
    if not np.all((uh >= 0) & (uh <= 7)):
        raise _err("uav_headings", f"headings are 0..7 (k * 45 degrees), got {p.uav_headings!r}")
    if p.min_separation > 0 and p.num_uavs > 1:
        d = np.abs(us[..., :, None, :] - us[..., None, :, :]).max(-1)
        both = act[..., :, None] & act[..., None, :]  # masked UAVs break nothing
        iu = np.triu_indices(p.num_uavs, 1)
        if np.any((d < p.min_separation)[..., iu[0], iu[1]] & both[..., iu[0], iu[1]]):
            raise _err(
                "uav_starts",
                f"{p.uav_starts!r} already breaks min_separation={p.min_separation} (Chebyshev)",
            )
    batch = ts.shape[:-1]
    for name, a in (("uav_starts", us[..., 0, 0]), ("uav_headings", uh[..., 0])):
        if a.ndim and batch and a.shape != batch:
            raise _err(name, f"batch shape {a.shape} differs from target_start's {batch}")

"""Named scenarios, chosen by name everywhere (CLI, experiments, tests).

A preset is an EnvParams plus its training distribution, the scenario space its resets draw from:
- "spread" (paper 5.3): the target start moved uniformly within +-target_spread cells per axis;
- "generalist": the target start anywhere at least `target_margin` cells from every border, the
  time since lost uniform over 0..max_time_since_lost, and the UAV formation mirrored into any of
  the four corners (docs/model.md, "Scenario spaces").
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .params import EnvParams


@dataclasses.dataclass(frozen=True)
class ScenarioSpace:
    """What a reset may draw. `target_margin` None: the target start is the base's +- target_spread
    (the "spread" space); an int: uniform over the cells at least that far from every border.
    `max_time_since_lost` None keeps the base's; `corners` mirrors the base formation into a corner
    drawn uniformly (the base formation must sit in the lower-left corner, headed into the grid);
    `edges` then puts half the draws' formation on an edge instead (`edge_formation`);
    `clear_of_uavs` draws the target start only among the cells outside every UAV's start footprint.
    `eval_file`: the committed evaluation set of the space (oc_mappo_jax/data/), scored by default;
    `validation_file`: its committed validation set, for choosing rounds and checkpoints."""

    name: str
    doc: str
    target_margin: int | None = None
    max_time_since_lost: int | None = None
    corners: bool = False
    eval_file: str | None = None
    edges: bool = False
    clear_of_uavs: bool = False
    validation_file: str | None = None


SPACES: dict[str, ScenarioSpace] = {}


def _register(table: dict, item, kind: str):
    """Add a named item (a scenario space, a preset) to its registry, refusing a name taken."""
    if item.name in table:
        raise ValueError(f"{kind} {item.name!r} is already registered")
    table[item.name] = item
    return item


def _lookup(table: dict, name: str, unknown: str):
    """The registered item called `name`, or a one-line error that lists the names there are."""
    try:
        return table[name]
    except KeyError:
        raise ValueError(f"{unknown} {name!r}; choose one of {sorted(table)}") from None


def register_space(space: ScenarioSpace) -> ScenarioSpace:
    return _register(SPACES, space, "scenario space")


def get_space(name: str) -> ScenarioSpace:
    return _lookup(SPACES, name, "scenario_space: unknown")


SPREAD = register_space(ScenarioSpace("spread", "the target start within +-target_spread cells of the base's"))
GENERALIST = register_space(ScenarioSpace(
    "generalist", "target start >= 4 cells from every border, time since lost 0..6, the formation in any corner",
    target_margin=4, max_time_since_lost=6, corners=True, eval_file="generalist_eval.json"))
ANYWHERE = register_space(ScenarioSpace(
    "anywhere", "target start on any cell outside the UAVs' start footprints, time since lost 0..12, the "
    "formation at a corner (half the draws) or on an edge", target_margin=0, max_time_since_lost=12, corners=True,
    edges=True, clear_of_uavs=True, eval_file="anywhere_eval.json", validation_file="anywhere_valid.json"))


@dataclasses.dataclass(frozen=True)
class Preset:
    name: str
    env: EnvParams
    target_spread: int  # 0 = fixed scenario (the "spread" space)
    doc: str
    space: str = "spread"  # the scenario space its training resets draw from (SPACES)


PRESETS: dict[str, Preset] = {}


def register_preset(preset: Preset) -> Preset:
    get_space(preset.space)
    return _register(PRESETS, preset, "preset")


def get_preset(name: str) -> Preset:
    return _lookup(PRESETS, name, "unknown preset")


def check_space(params: EnvParams, space: str | ScenarioSpace, target_spread: int = 0) -> ScenarioSpace:
    """The space, after checking that it can draw from `params` (one-line ValueError naming the field)."""
    sp = get_space(space) if isinstance(space, str) else space
    if sp.target_margin is not None:
        if target_spread:
            raise ValueError(f"target_spread: the {sp.name!r} space draws the target start itself; "
                             f"give 0, got {target_spread}")
        for name in ("height", "width"):
            if getattr(params, name) <= 2 * sp.target_margin:
                raise ValueError(f"EnvParams.{name}: the {sp.name!r} space needs more than "
                                 f"{2 * sp.target_margin} (target start >= {sp.target_margin} from every border)")
    if sp.edges and not isinstance(params.uav_starts, jax.core.Tracer):
        extent = np.ptp(np.asarray(params.uav_starts).reshape(params.num_uavs, 2), 0).max()
        if min(params.height, params.width) <= extent:
            raise ValueError(f"EnvParams.height/width: the {sp.name!r} space puts the formation on an edge; "
                             f"the grid must be wider than its extent {extent}")
    return sp


def corner_formation(params: EnvParams, corner: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The base formation (uav_starts, uav_headings) mirrored into corner 0..3: bit 0 mirrors the
    columns (col -> W-1-col, heading k -> 4-k), bit 1 the rows (row -> H-1-row, k -> -k), mod 8.
    Corner 0 is the base itself (the paper's: lower left, headed north-east, toward the centre)."""
    starts = jnp.asarray(params.uav_starts, jnp.int32).reshape(params.num_uavs, 2)
    heads = jnp.asarray(params.uav_headings, jnp.int32).reshape(params.num_uavs)
    flip_c, flip_r = (corner & 1) == 1, (corner & 2) == 2
    rows = jnp.where(flip_r, params.height - 1 - starts[:, 0], starts[:, 0])
    cols = jnp.where(flip_c, params.width - 1 - starts[:, 1], starts[:, 1])
    heads = jnp.where(flip_c, 4 - heads, heads)
    heads = jnp.mod(jnp.where(flip_r, -heads, heads), 8)
    return jnp.stack([rows, cols], -1), heads


def edge_formation(params: EnvParams, edge: jax.Array, along: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The base formation laid on edge 0..3 (row 0, row H-1, column 0, column W-1), every UAV headed
    straight in: its offsets from their lower-left corner, transposed for a column edge (so the
    paper's L keeps its foot on the edge) and mirrored for the far edge; `along` is the corner's
    place along the edge, in 0 .. (edge length - 1 - the formation's extent along it)."""
    starts = jnp.asarray(params.uav_starts, jnp.int32).reshape(params.num_uavs, 2)
    off = starts - jnp.min(starts, 0)
    off = jnp.where(edge >= 2, off[:, ::-1], off)  # [U, (inward, along)] -> cells below
    far = (edge == 1) | (edge == 3)
    inward = jnp.where(far, jnp.where(edge == 1, params.height, params.width) - 1 - off[:, 0], off[:, 0])
    cells = jnp.stack([inward, along + off[:, 1]], -1)
    cells = jnp.where(edge >= 2, cells[:, ::-1], cells)
    heading = jnp.asarray([2, 6, 0, 4], jnp.int32)[edge]  # row+, row-, col+, col-
    return cells, jnp.full((params.num_uavs,), heading)


def clear_cells(params: EnvParams, uav_starts: jax.Array) -> jax.Array:
    """bool [H, W]: the cells outside every UAV's start footprint (Chebyshev radius sensor_radius)."""
    rows = jnp.arange(params.height)[:, None, None]
    cols = jnp.arange(params.width)[None, :, None]
    d = jnp.maximum(jnp.abs(rows - uav_starts[:, 0]), jnp.abs(cols - uav_starts[:, 1]))  # [H, W, U]
    return jnp.all(d > params.sensor_radius, -1)


def sample_scenario(key: jax.Array, params: EnvParams, target_spread: int,
                    space: str | ScenarioSpace = "spread") -> EnvParams:
    """Draw one training scenario from `space` around the base `params` (module docstring).
    Jittable and vmappable over keys."""
    sp = check_space(params, space, target_spread)
    if sp.target_margin is None and sp.max_time_since_lost is None and not sp.corners:
        return _spread(key, params, target_spread)
    if sp.edges or sp.clear_of_uavs:
        return _formation_first(key, params, sp)
    k_target, k_time, k_corner = jax.random.split(key, 3)
    m = sp.target_margin
    lo = jnp.array([m, m], jnp.int32)
    hi = jnp.array([params.height - m, params.width - m], jnp.int32)  # exclusive
    out = params.replace(target_start=jax.random.randint(k_target, (2,), lo, hi, jnp.int32))
    if sp.max_time_since_lost is not None:
        out = out.replace(time_since_lost=jax.random.randint(k_time, (), 0, sp.max_time_since_lost + 1, jnp.int32))
    if sp.corners:
        starts, heads = corner_formation(params, jax.random.randint(k_corner, (), 0, 4, jnp.int32))
        out = out.replace(uav_starts=starts, uav_headings=heads)
    return out


def _formation_first(key: jax.Array, params: EnvParams, sp: ScenarioSpace) -> EnvParams:
    """The formation drawn first (a corner, or with `edges` half the time an edge), then the target
    start uniformly over the cells at least target_margin from every border and, with
    `clear_of_uavs`, outside the formation's footprints: a categorical over the allowed cells,
    so a "redraw" costs nothing and the shapes stay static."""
    k_corner, k_edge, k_along, k_which, k_time, k_target = jax.random.split(key, 6)
    starts = jnp.asarray(params.uav_starts, jnp.int32).reshape(params.num_uavs, 2)
    heads = jnp.asarray(params.uav_headings, jnp.int32).reshape(params.num_uavs)
    if sp.corners:
        starts, heads = corner_formation(params, jax.random.randint(k_corner, (), 0, 4, jnp.int32))
    if sp.edges:
        edge = jax.random.randint(k_edge, (), 0, 4, jnp.int32)
        span = jnp.ptp(jnp.asarray(params.uav_starts, jnp.int32).reshape(params.num_uavs, 2), 0)  # [rows, cols]
        room = jnp.where(edge >= 2, params.height - span[0], params.width - span[1])  # places along the edge
        along = jax.random.randint(k_along, (), 0, room, jnp.int32)
        e_starts, e_heads = edge_formation(params, edge, along)
        on_edge = jax.random.bernoulli(k_which)
        starts, heads = jnp.where(on_edge, e_starts, starts), jnp.where(on_edge, e_heads, heads)
    m = sp.target_margin or 0
    rows = jnp.arange(params.height)[:, None]
    cols = jnp.arange(params.width)[None, :]
    allowed = (rows >= m) & (rows < params.height - m) & (cols >= m) & (cols < params.width - m)
    if sp.clear_of_uavs:
        allowed = allowed & clear_cells(params, starts)
    cell = jax.random.categorical(k_target, jnp.where(allowed, 0.0, -jnp.inf).reshape(-1)).astype(jnp.int32)
    out = params.replace(target_start=jnp.stack([cell // params.width, cell % params.width]),
                         uav_starts=starts, uav_headings=heads)
    if sp.max_time_since_lost is not None:
        out = out.replace(time_since_lost=jax.random.randint(k_time, (), 0, sp.max_time_since_lost + 1, jnp.int32))
    return out


def _spread(key: jax.Array, params: EnvParams, target_spread: int) -> EnvParams:
    """The target start moved uniformly within +-target_spread cells on each axis (clipped to the grid)."""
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
register_preset(
    Preset(
        "generalist",
        EnvParams(separation="shield"),
        0,
        "The paper's grid, UAVs, sensor and horizon over the whole scenario space: target start >= 4 "
        "cells from every border, lost 0-6 steps before, the formation in any corner headed inward; "
        "separation shielded.",
        space="generalist",
    )
)
register_preset(
    Preset(
        "anywhere",
        EnvParams(separation="shield"),
        0,
        "The paper's grid, UAVs, sensor and horizon over every lost-target case: target start on any "
        "cell outside the UAVs' start footprints, lost 0-12 steps before, the formation at a corner "
        "headed at the centre or on an edge headed straight in; separation shielded.",
        space="anywhere",
    )
)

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
    `validation_file`: its committed validation set, for choosing rounds and checkpoints.
    `sides`, `fleets`: a space over sizes (square grids of these sides, fleets of these sizes), one
    (side, fleet) cell per pair, each drawn around its own `fleet_params`; () for one size.
    `edge_along`: on an edge, the formation's row-0 arm lies along the edge whichever the edge (the
    fleet's line of UAVs); False transposes it for a column edge (the `anywhere` draws, kept)."""

    name: str
    doc: str
    target_margin: int | None = None
    max_time_since_lost: int | None = None
    corners: bool = False
    eval_file: str | None = None
    edges: bool = False
    clear_of_uavs: bool = False
    validation_file: str | None = None
    sides: tuple[int, ...] = ()
    fleets: tuple[int, ...] = ()
    edge_along: bool = False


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
# the sizes the fleet policy trains on, the sizes its evaluation adds that it never trains on, and the
# range `eval --run` accepts (docs/model.md, "Scenario spaces": the trained cells and the untrained ones)
FLEET_SIDES, FLEET_UAVS = (20, 24, 32, 40), (2, 3, 4)
FLEET_UNTRAINED = ((48, 5), (28, 3), (16, 2))
ACCEPTED_SIDES, ACCEPTED_UAVS = (16, 48), (2, 5)
FLEET = register_space(ScenarioSpace(
    "fleet", "the 'anywhere' draws on square grids of side 20, 24, 32 or 40 with 2, 3 or 4 UAVs, the horizon "
    "round(60 side / 32), each (side, fleet) cell its own compiled size", target_margin=0, max_time_since_lost=12,
    corners=True, edges=True, clear_of_uavs=True, eval_file="fleet_eval.json", validation_file="fleet_valid.json",
    sides=FLEET_SIDES, fleets=FLEET_UAVS, edge_along=True))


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


def fleet_horizon(side: int) -> int:
    """The episode length of a side x side grid: the paper's 60 steps scaled with the side,
    round(60 side / 32) rounded half up (38 at 20, 53 at 28)."""
    return (60 * side + 16) // 32


def fleet_formation(num_uavs: int) -> tuple[tuple[tuple[int, int], ...], tuple[int, ...]]:
    """(uav_starts, uav_headings) of a fleet in the lower-left corner, headed north-east: the UAVs 2
    cells apart along row 0 from the corner, the last one stepped 2 cells in from the corner where
    there are 3 or more (the paper's L for 3: (0, 0), (0, 2), (2, 0))."""
    if isinstance(num_uavs, bool) or not isinstance(num_uavs, int) or num_uavs < 1:
        raise ValueError(f"num_uavs: must be a positive int, got {num_uavs!r}")
    on_edge = num_uavs - 1 if num_uavs >= 3 else num_uavs
    starts = tuple((0, 2 * i) for i in range(on_edge)) + (((2, 0),) if num_uavs >= 3 else ())
    return starts, (1,) * num_uavs


def fleet_params(side: int, num_uavs: int, base: EnvParams | None = None) -> EnvParams:
    """The base scenario of one (side, fleet) cell: `base` (default: the paper's, separation
    shielded) on a side x side grid with `num_uavs` UAVs in `fleet_formation`, the horizon
    `fleet_horizon(side)` and the target lost at the paper's (20, 20) scaled to the side."""
    base = EnvParams(separation="shield") if base is None else base
    starts, heads = fleet_formation(num_uavs)
    lost = (20 * side) // 32
    return base.replace(height=side, width=side, num_uavs=num_uavs, max_steps=fleet_horizon(side),
                        uav_starts=starts, uav_headings=heads, target_start=(lost, lost))


def fleet_cells(space: str | ScenarioSpace = "fleet", untrained: bool = False) -> list[tuple[int, int]]:
    """The (side, fleet) cells of a space over sizes, side-major; with `untrained`, then the sizes
    its evaluation adds (FLEET_UNTRAINED)."""
    sp = get_space(space) if isinstance(space, str) else space
    cells = [(s, u) for s in sp.sides for u in sp.fleets]
    return cells + (list(FLEET_UNTRAINED) if untrained else [])


def check_fleet_size(height: int, width: int, num_uavs: int) -> None:
    """One-line ValueError naming the flag where a size lies outside the accepted range (ACCEPTED_SIDES,
    ACCEPTED_UAVS: the sizes the fleet policy is meant to fly)."""
    (lo, hi), (ulo, uhi) = ACCEPTED_SIDES, ACCEPTED_UAVS
    for flag, v in (("--height", height), ("--width", width)):
        if not lo <= v <= hi:
            raise ValueError(f"{flag} {v}: outside the accepted range, grid sides {lo}..{hi} with {ulo}..{uhi} UAVs "
                             f"(docs/model.md, \"Scenario spaces\")")
    if not ulo <= num_uavs <= uhi:
        raise ValueError(f"--num-uavs {num_uavs}: outside the accepted range, {ulo}..{uhi} UAVs on grid sides "
                         f"{lo}..{hi} (docs/model.md, \"Scenario spaces\")")


def check_cells(params: EnvParams, cells) -> tuple[tuple[int, int], ...]:
    """The (side, fleet) cells a trainer over sizes draws from, as a tuple of int pairs, after checking
    that each fits the static shapes of `params` (side <= height and width, fleet <= num_uavs, its
    horizon `fleet_horizon(side)` <= max_steps): one-line ValueError naming the cell."""
    out = []
    for c in cells:
        try:
            side, u = (int(x) for x in c)
        except (TypeError, ValueError):
            raise ValueError(f"train_cells: each cell is (side, fleet), got {c!r}") from None
        if side < 1 or u < 1:
            raise ValueError(f"train_cells: cell {c!r}: side and fleet must be positive")
        if side > min(params.height, params.width) or u > params.num_uavs or fleet_horizon(side) > params.max_steps:
            raise ValueError(f"train_cells: cell ({side}, {u}) (horizon {fleet_horizon(side)}) does not fit the "
                             f"padded {params.height}x{params.width} grid with {params.num_uavs} UAVs and "
                             f"{params.max_steps} steps")
        out.append((side, u))
    if not out:
        raise ValueError("train_cells: give at least one (side, fleet) cell")
    return tuple(out)


def envelope(cells, base: EnvParams | None = None) -> EnvParams:
    """The static shapes every cell pads into: `fleet_params` of the largest side with the largest
    fleet, its horizon the largest side's (the (40, 4) cell for the fleet space's trained cells)."""
    side, u = max(c[0] for c in cells), max(c[1] for c in cells)
    return fleet_params(side, u, base)


def pad_params(cell: EnvParams, static: EnvParams) -> EnvParams:
    """`cell` (one scenario at its own sizes) padded into the static shapes of `static`: its grid as the
    valid area in the top-left corner, its UAVs the first of the fleet and the others masked out (parked
    on UAV 0's cell, where they change nothing), its horizon; every leaf an array. Traceable (the cell's
    leaves may be tracers, its sizes are static), so a draw of the cell pads inside the program."""
    u, n = cell.num_uavs, static.num_uavs
    starts = jnp.asarray(cell.uav_starts, jnp.int32).reshape(u, 2)
    heads = jnp.asarray(cell.uav_headings, jnp.int32).reshape(u)
    parked = jnp.broadcast_to(starts[:1], (n - u, 2))
    leaves = {f: jnp.asarray(getattr(cell, f), jnp.float32) for f in
              ("p_detect", "separation_penalty", "reward_scale", "init_sigma")}
    return static.replace(
        target_start=jnp.asarray(cell.target_start, jnp.int32), time_since_lost=jnp.asarray(cell.time_since_lost,
                                                                                             jnp.int32),
        uav_starts=jnp.concatenate([starts, parked]),
        uav_headings=jnp.concatenate([heads, jnp.repeat(heads[:1], n - u)]),
        active=jnp.arange(n) < u, valid_height=jnp.asarray(cell.height, jnp.int32),
        valid_width=jnp.asarray(cell.width, jnp.int32), horizon=jnp.asarray(cell.max_steps, jnp.int32), **leaves)


def sample_cells(key: jax.Array, params: EnvParams, cells, space: str | ScenarioSpace = "fleet") -> EnvParams:
    """One training scenario of a trainer over sizes: a (side, fleet) cell drawn uniformly from `cells`,
    a scenario drawn from `space` around that cell's base (`fleet_params(side, fleet, params)`), padded
    into the static shapes of `params` (`pad_params`). Jittable and vmappable over keys: every cell's
    draw is made and the drawn cell's kept (a traced choice between static shapes)."""
    k_cell, k_scn = jax.random.split(key)
    which = jax.random.randint(k_cell, (), 0, len(cells), jnp.int32)
    drawn = [pad_params(sample_scenario(k_scn, fleet_params(side, u, params), 0, space), params)
             for side, u in cells]
    return jax.tree.map(lambda *xs: jnp.stack(xs)[which], *drawn)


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


def edge_formation(params: EnvParams, edge: jax.Array, along: jax.Array,
                   arm_along: bool = False) -> tuple[jax.Array, jax.Array]:
    """The base formation laid on edge 0..3 (row 0, row H-1, column 0, column W-1), every UAV headed
    straight in: its offsets from their lower-left corner, transposed for a column edge (so the
    paper's L keeps its foot on the edge) and mirrored for the far edge; `along` is the corner's
    place along the edge, in 0 .. (edge length - 1 - the formation's extent along it). `arm_along`:
    not transposed, so the formation's row-0 arm lies along every edge (the fleet's line of UAVs)."""
    starts = jnp.asarray(params.uav_starts, jnp.int32).reshape(params.num_uavs, 2)
    off = starts - jnp.min(starts, 0)
    if not arm_along:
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
        extent = span[1] if sp.edge_along else jnp.where(edge >= 2, span[0], span[1])  # along the edge
        room = jnp.where(edge >= 2, params.height, params.width) - extent  # places along the edge
        along = jax.random.randint(k_along, (), 0, room, jnp.int32)
        e_starts, e_heads = edge_formation(params, edge, along, sp.edge_along)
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
register_preset(
    Preset(
        "fleet",
        fleet_params(32, 3),
        0,
        "The anywhere draws over grid sides 20-40 and fleets of 2-4 UAVs, one cell per (side, fleet), the "
        "horizon scaled with the side; its base is the (32, 3) cell, the anywhere preset's scenario. Its "
        "evaluation set adds 48x48 with 5 UAVs, 28x28 with 3 and 16x16 with 2, sizes never trained.",
        space="fleet",
    )
)

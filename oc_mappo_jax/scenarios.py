"""The scenario lists every method is judged on, and the committed sets of the scenario spaces.

Every method (trained runs, the classic planners, the GA) is judged on the same list:
- `--scenarios FILE`: a JSON list of EnvParams overrides, each applied to the evaluation's base
  scenario (the preset or the run's env, with the command-line overrides), or a JSON object whose
  "scenarios" is that list (the committed stratified sets: the rest of the object records how they
  were drawn);
- otherwise `default_scenarios(base, target_spread, space)`: for a scenario space with a committed
  evaluation set (`generalist`: oc_mappo_jax/data/generalist_eval.json, 256 scenarios drawn from
  it; `anywhere`: anywhere_eval.json, 4 strata of 64), that set; else, for a spread s > 0, every
  target start in the +-s square around the base start (169 at +-6), clipped to the grid and
  deduplicated, the nominal start first, then row-major; for s = 0, the base scenario alone.
Only pytree-leaf fields (env/params.py SCENARIO_FIELDS: target start, time since lost, UAV starts
and headings, p_detect, penalties, ...) may differ between scenarios, since the batch is one
program; the static fields (grid, UAVs, horizon, modes) are the evaluation's, set by flags.

Stratified sets (`draw_strata`): a pool drawn from the space by the trainer's own sampler, each
scenario put in the first stratum whose rule it meets (`STRATA`: the target within 2 cells of a
border; else the formation on an edge; else lost 8-12 steps; else the rest), and the first
`per_stratum` of each kept, in stratum order. `anywhere_sets()` draws the `anywhere` space's
evaluation set (seed 3101) and its validation set (seed 3102, for choosing rounds and checkpoints;
the evaluation set is never used for that); `write_anywhere_sets()` writes both files.

Sets over sizes (`fleet_sets`, the `fleet` space): a JSON object whose "cells" each hold one
(side, fleet) cell: its sizes ("env": the static size fields and the cell's base formation, applied
to the evaluation's base), how it was drawn and its stratified scenarios (`draw_strata` around
`fleet_params(side, fleet)`, the cell's own seed `cell_seed`). One cell is one compiled size
bucket: `load_cells` returns them cell by cell, and `load_scenarios` the one cell of the base's
sizes. `write_fleet_sets()` writes fleet_eval.json (64 a cell: every trained cell, then the sizes
never trained) and fleet_valid.json (16 a cell, for choosing checkpoints).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .env import EnvParams, get_preset, get_space, pad_params, sample_scenario
from .env.params import SCENARIO_FIELDS
from .env.params import SIZE_FIELDS as PAD_FIELDS
from .env.presets import ACCEPTED_SIDES, ACCEPTED_UAVS, check_fleet_size, fleet_cells, fleet_params

# EnvParams fields that are compile-time constants: one value per evaluation, not per scenario (the
# size leaves, PAD_FIELDS, are traced: scenarios padded into one shape may differ in them).
STATIC_FIELDS = tuple(f.name for f in dataclasses.fields(EnvParams) if f.name not in SCENARIO_FIELDS + PAD_FIELDS)
# Fields that set the trained networks' input shapes (grid and the one-hot UAV ID planes).
NETWORK_FIELDS = ("height", "width", "num_uavs")
_INT_FIELDS = ("target_start", "time_since_lost", "uav_starts", "uav_headings")
DATA = Path(__file__).parent / "data"


def spread_starts(params: EnvParams, target_spread: int) -> list[tuple[int, int]]:
    """Every target start within +-target_spread cells (per axis) of params.target_start, clipped to
    the grid and deduplicated: the nominal start first, then row-major."""
    r0, c0 = (int(x) for x in np.asarray(params.target_start).reshape(2))
    s = int(target_spread)
    cells = {(min(max(r0 + dr, 0), params.height - 1), min(max(c0 + dc, 0), params.width - 1))
             for dr in range(-s, s + 1) for dc in range(-s, s + 1)}
    cells.discard((r0, c0))
    return [(r0, c0)] + sorted(cells)


def space_eval_file(space: str) -> Path | None:
    """The committed evaluation set of a scenario space (package data), or None."""
    name = get_space(space).eval_file
    return None if name is None else DATA / name


def space_validation_file(space: str) -> Path | None:
    """The committed validation set of a scenario space (package data; for choosing rounds and
    checkpoints, never the evaluation set), or None."""
    name = get_space(space).validation_file
    return None if name is None else DATA / name


def default_scenarios(params: EnvParams, target_spread: int, space: str = "spread") -> list[EnvParams]:
    """The evaluation set when none is given: the space's committed set, every start of the
    +-spread square, or the base alone."""
    path = space_eval_file(space)
    if path is not None:
        return load_scenarios(path, params)
    if target_spread <= 0:
        return [params]
    return [params.replace(target_start=rc) for rc in spread_starts(params, target_spread)]


def selection_scenarios(params: EnvParams, target_spread: int, space: str = "spread",
                        cells=()) -> tuple[list[EnvParams], str]:
    """The scenarios a run chooses its best checkpoint or round by: the space's committed validation
    set, never its evaluation set; a space without one falls back on its evaluation scenarios
    (default_scenarios), the only set it has. A run over sizes (`cells`, TrainConfig.train_cells)
    reads its cells' validation scenarios padded into its shapes (padded_selection).
    -> (scenarios, where they came from, in words)."""
    if cells:
        return padded_selection(params, cells, space)
    path = space_validation_file(space)
    if path is not None:
        return load_scenarios(path, params), f"the {space!r} space's validation set ({path.name})"
    scen = default_scenarios(params, target_spread, space)
    return scen, (f"the {space!r} space has no validation set: its evaluation scenarios ({len(scen)}), which the "
                  "final report reads too")


def draw_scenarios(base: EnvParams, space: str, num: int, seed: int, target_spread: int = 0) -> list[dict]:
    """`num` scenarios drawn from `space` around `base` by the trainer's own sampler, as the
    `--scenarios FILE` overrides of the fields a space draws (the committed sets are these)."""
    keys = jax.random.split(jax.random.PRNGKey(seed), num)
    fields = ("target_start", "time_since_lost", "uav_starts", "uav_headings")
    # as arrays, a field a space leaves as it is comes out of vmap as one [num, ...] leaf, not a tuple of them
    base = base.replace(**{f: jnp.asarray(getattr(base, f)) for f in fields})
    drawn = jax.jit(jax.vmap(lambda k: sample_scenario(k, base, target_spread, space)))(keys)
    cols = {f: np.asarray(jnp.broadcast_to(jnp.asarray(getattr(drawn, f)), (num, *np.shape(getattr(base, f)))))
            for f in fields}
    return [{f: cols[f][i].tolist() for f in fields} for i in range(num)]


def _flag(field: str) -> str:
    return "--" + field.replace("_", "-")


def apply_overrides(base: EnvParams, entry, where: str) -> EnvParams:
    """One scenario: `base` with the EnvParams overrides `entry` (a dict, e.g. from JSON). Static
    fields may only repeat the base's value. Raises a one-line ValueError starting with `where`."""
    if not isinstance(entry, dict):
        raise ValueError(f"{where}: must be a JSON object of EnvParams fields, got {type(entry).__name__}")
    known = {f.name for f in dataclasses.fields(EnvParams)}
    unknown = sorted(set(entry) - known)
    if unknown:
        raise ValueError(f"{where}: unknown EnvParams field(s) {unknown}; known: {sorted(known)}")
    now = base.to_dict()
    for k in STATIC_FIELDS:
        if k in entry and entry[k] != now[k]:
            raise ValueError(f"{where}: EnvParams.{k} is one value for the whole evaluation (it sets compiled "
                             f"shapes or modes), not a per-scenario field; set it with {_flag(k)}")
    try:
        return EnvParams.from_dict({**now, **entry})
    except (ValueError, TypeError) as e:
        raise ValueError(f"{where}: {e}") from None


def load_scenarios(path, base: EnvParams) -> list[EnvParams]:
    """`--scenarios FILE`: a non-empty JSON list of EnvParams overrides of `base`."""
    where = f"--scenarios {path}"
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise ValueError(f"{where}: cannot read it ({e.strerror or e})") from None
    try:
        entries = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{where}: not valid JSON ({e})") from None
    if isinstance(entries, dict) and "cells" in entries:  # a set over sizes: the cell of the base's sizes
        return _cell_of(entries, base, where)
    if isinstance(entries, dict) and "scenarios" in entries:  # a committed set with its record
        entries = entries["scenarios"]
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"{where}: must be a non-empty JSON list of EnvParams overrides, e.g. "
                         '[{"target_start": [14, 25]}, {"time_since_lost": 3}]')
    return [apply_overrides(base, e, f"{where}, entry {i}") for i, e in enumerate(entries)]


def check_size_range(trained: EnvParams, overrides: dict) -> None:
    """An evaluation of a trained run at a size other than its own: each size field it changes must
    lie in the accepted range (env/presets.py ACCEPTED_SIDES, ACCEPTED_UAVS); one-line ValueError
    naming the flag. The run's own values are always accepted (the tests' runs are 8x8)."""
    changed = {k: overrides[k] for k in NETWORK_FIELDS if k in overrides and overrides[k] != getattr(trained, k)}
    if changed:
        lo, hi = ACCEPTED_SIDES
        ulo = ACCEPTED_UAVS[0]
        check_fleet_size(changed.get("height", lo), changed.get("width", hi), changed.get("num_uavs", ulo))


def check_network_fields(trained: EnvParams, params: EnvParams, network: str = "fixed") -> None:
    """A trained run is evaluated only where its networks' input shapes stay the same; the fleet
    networks (TrainConfig.network "fleet") have none: they fly any size (check_size_range keeps it in
    the accepted range)."""
    if network == "fleet":
        return
    for k in NETWORK_FIELDS:
        if getattr(params, k) != getattr(trained, k):
            raise ValueError(f"{_flag(k)} (EnvParams.{k}): the run's networks were trained on {trained.height}x"
                             f"{trained.width} grids with {trained.num_uavs} UAVs; an evaluation of --run cannot "
                             f"change {k} ({getattr(trained, k)} -> {getattr(params, k)})")


def scenario_set(base: EnvParams, target_spread: int, scenarios_file=None,
                 spread_given: bool = False, space: str = "spread") -> tuple[list[EnvParams], dict]:
    """-> (scenarios, a JSON description of where they came from)."""
    if scenarios_file is not None:
        if spread_given:
            raise ValueError("--scenarios / --target-spread: give one of them (the file is the whole list)")
        scen = load_scenarios(scenarios_file, base)
        return scen, {"source": f"--scenarios {scenarios_file}", "num_scenarios": len(scen)}
    path = space_eval_file(space)
    if path is not None and not spread_given:
        scen = load_scenarios(path, base)
        return scen, {"source": f"the {space!r} space's evaluation set ({path.name})",
                      "num_scenarios": len(scen)}
    scen = default_scenarios(base, target_spread)
    src = (f"every target start within +-{target_spread} of {list(np.asarray(base.target_start).tolist())}"
           if target_spread > 0 else "the base scenario")
    return scen, {"source": src, "target_spread": target_spread, "num_scenarios": len(scen)}


def _unpadded(params: EnvParams, field: str):
    """The value of a size leaf that pads nothing (every UAV active, the whole grid, max_steps)."""
    return {"active": (True,) * params.num_uavs, "valid_height": params.height, "valid_width": params.width,
            "horizon": params.max_steps}[field]


def stack(scenarios: list[EnvParams]) -> EnvParams:
    """One EnvParams whose scenario leaves carry a leading axis [S] (the statics must agree), and so
    do the size leaves (PAD_FIELDS) that any scenario sets (the others' unpadded values beside them)."""
    first = scenarios[0]
    for s in scenarios[1:]:
        for k in STATIC_FIELDS:
            if getattr(s, k) != getattr(first, k):
                raise ValueError(f"EnvParams.{k}: differs between scenarios of one evaluation")
    leaves = {f: np.stack([np.asarray(getattr(s, f), np.int32 if f in _INT_FIELDS else np.float32)
                           for s in scenarios]) for f in SCENARIO_FIELDS}
    for f in PAD_FIELDS:
        if any(getattr(s, f) is not None for s in scenarios):
            vals = [_unpadded(s, f) if getattr(s, f) is None else getattr(s, f) for s in scenarios]
            leaves[f] = np.stack([np.asarray(v, bool if f == "active" else np.int32) for v in vals])
    return first.replace(**leaves)


# --------------------------------------------------------------------------- stratified sets
# (name, rule): a scenario belongs to the first stratum whose rule it meets (`stratum_of`)
STRATA = (("border", "the target start within 2 cells of a border"),
          ("edge", "else the formation on an edge (every UAV headed straight, not diagonally)"),
          ("lost_long", "else lost 8-12 steps before"),
          ("rest", "else the rest"))
ANYWHERE_EVAL_SEED, ANYWHERE_VALIDATION_SEED = 3101, 3102
WRITE_COMMAND = 'python -c "from oc_mappo_jax.scenarios import write_anywhere_sets; write_anywhere_sets()"'
POOL_PER_STRATUM = 32  # pool drawn = 32 x per_stratum: the rarest stratum (~20 %) fills with room


def stratum_of(entry: dict, params: EnvParams) -> int:
    """The index in STRATA of one scenario (a dict of overrides of `params`, as drawn)."""
    r, c = entry["target_start"]
    if min(r, c, params.height - 1 - r, params.width - 1 - c) <= 2:
        return 0
    if all(h % 2 == 0 for h in entry["uav_headings"]):
        return 1
    if entry["time_since_lost"] >= 8:
        return 2
    return 3


def draw_strata(base: EnvParams, space: str, per_stratum: int, seed: int, base_name: str = "base") -> dict:
    """A stratified set drawn from `space`: the first `per_stratum` scenarios of each stratum of a
    pool of POOL_PER_STRATUM x per_stratum draws (`draw_scenarios`, `seed`), stratum after stratum,
    as a JSON object: how it was drawn (`base_name` names `base` there), the strata ({name, rule,
    first, count}) and the scenarios."""
    pool = draw_scenarios(base, space, POOL_PER_STRATUM * per_stratum, seed)
    groups: list[list[dict]] = [[] for _ in STRATA]
    for entry in pool:
        groups[stratum_of(entry, base)].append(entry)
    short = [name for (name, _), g in zip(STRATA, groups) if len(g) < per_stratum]
    if short:
        raise ValueError(f"draw_strata: the pool of {len(pool)} draws holds fewer than {per_stratum} of {short}")
    strata, scenarios = [], []
    for (name, rule), g in zip(STRATA, groups):
        strata.append({"name": name, "rule": rule, "first": len(scenarios), "count": per_stratum})
        scenarios += g[:per_stratum]
    drawn_by = f"oc_mappo_jax.scenarios.draw_strata({base_name}, {space!r}, {per_stratum}, seed={seed})"
    return {"space": space, "seed": seed, "drawn_by": drawn_by, "strata": strata, "scenarios": scenarios}


def anywhere_sets() -> dict[str, dict]:
    """The `anywhere` space's committed sets: {"eval": 4 x 64, "validation": 4 x 16}, each drawn
    with its own seed."""
    env, name = get_preset("anywhere").env, "get_preset('anywhere').env"
    return {"eval": draw_strata(env, "anywhere", 64, ANYWHERE_EVAL_SEED, name),
            "validation": draw_strata(env, "anywhere", 16, ANYWHERE_VALIDATION_SEED, name)}


def write_anywhere_sets() -> None:
    """Write anywhere_sets() into the package data (one scenario a line)."""
    sets = anywhere_sets()
    for which, path in (("eval", space_eval_file("anywhere")), ("validation", space_validation_file("anywhere"))):
        obj = sets[which]
        head = {k: v for k, v in obj.items() if k != "scenarios"}
        head["command"] = WRITE_COMMAND
        body = ",\n".join(json.dumps(e) for e in obj["scenarios"])
        path.write_text(json.dumps(head)[:-1] + ', "scenarios": [\n' + body + "\n]}\n")


def load_strata(path, base: EnvParams) -> dict[str, list[EnvParams]]:
    """A committed stratified set, split into its strata: {name: scenarios}, in stratum order."""
    obj = json.loads(Path(path).read_text())
    scen = load_scenarios(path, base)
    return {s["name"]: scen[s["first"]:s["first"] + s["count"]] for s in obj["strata"]}


# --------------------------------------------------------------------------- sets over sizes
SIZE_FIELDS = ("height", "width", "num_uavs", "max_steps")  # what a cell of a set over sizes sets
CELL_FIELDS = (*SIZE_FIELDS, "target_start", "uav_starts", "uav_headings")  # ... and its base formation
FLEET_EVAL_SEED, FLEET_VALIDATION_SEED = 3201, 3202
FLEET_PER_STRATUM = {"eval": 16, "validation": 4}  # x 4 strata: 64 and 16 scenarios a cell
FLEET_WRITE_COMMAND = 'python -c "from oc_mappo_jax.scenarios import write_fleet_sets; write_fleet_sets()"'


def cell_seed(seed: int, side: int, num_uavs: int) -> int:
    """A cell's own seed, readable in the file: 3201323 for seed 3201 at (32, 3)."""
    return seed * 1000 + side * 10 + num_uavs


def cell_env(params: EnvParams) -> dict:
    """The fields a cell sets on the evaluation's base: its sizes and its base formation."""
    d = params.to_dict()
    return {k: d[k] for k in CELL_FIELDS}


def draw_cells(space: str, cells: list[tuple[int, int]], per_stratum: int, seed: int) -> dict:
    """A set over sizes: per (side, fleet) cell, `draw_strata(fleet_params(side, fleet), space,
    per_stratum, cell_seed(seed, side, fleet))`, as a JSON object (module docstring)."""
    trained = set(fleet_cells(space))
    out = []
    for side, u in cells:
        base = fleet_params(side, u)
        drawn = draw_strata(base, space, per_stratum, cell_seed(seed, side, u), f"fleet_params({side}, {u})")
        out.append({"side": side, "num_uavs": u, "trained": (side, u) in trained, "env": cell_env(base),
                    **{k: drawn[k] for k in ("seed", "drawn_by", "strata", "scenarios")}})
    return {"space": space, "seed": seed, "cell_seed": "seed * 1000 + side * 10 + num_uavs", "cells": out}


def fleet_sets() -> dict[str, dict]:
    """The `fleet` space's committed sets: {"eval": 64 a cell over the trained cells and the untrained
    sizes, "validation": 16 a cell over the same cells}, each drawn with its own seed."""
    cells = fleet_cells("fleet", untrained=True)
    return {"eval": draw_cells("fleet", cells, FLEET_PER_STRATUM["eval"], FLEET_EVAL_SEED),
            "validation": draw_cells("fleet", cells, FLEET_PER_STRATUM["validation"], FLEET_VALIDATION_SEED)}


def cell_set_text(obj: dict, command: str) -> str:
    """A set over sizes as written: its record, then each cell's record and its scenarios one a line."""
    head = {k: v for k, v in obj.items() if k != "cells"}
    head["command"] = command
    cells = []
    for c in obj["cells"]:
        rec = json.dumps({k: v for k, v in c.items() if k != "scenarios"})[:-1]
        cells.append(rec + ', "scenarios": [\n' + ",\n".join(json.dumps(e) for e in c["scenarios"]) + "\n]}")
    return json.dumps(head)[:-1] + ', "cells": [\n' + ",\n".join(cells) + "\n]}\n"


def write_fleet_sets() -> None:
    """Write fleet_sets() into the package data."""
    sets = fleet_sets()
    for which, path in (("eval", space_eval_file("fleet")), ("validation", space_validation_file("fleet"))):
        path.write_text(cell_set_text(sets[which], FLEET_WRITE_COMMAND))


def read_cell_set(path) -> dict | None:
    """The JSON object of a set over sizes at `path`, or None where the file is another list (or unreadable:
    load_scenarios says why)."""
    try:
        obj = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return obj if isinstance(obj, dict) and isinstance(obj.get("cells"), list) else None


def cell_base(base: EnvParams, cell: dict, where: str) -> EnvParams:
    """`base` at a cell's sizes and base formation (its other static fields, the modes, kept)."""
    try:
        return EnvParams.from_dict({**base.to_dict(), **cell["env"]})
    except (ValueError, TypeError, KeyError) as e:
        raise ValueError(f"{where}: {e}") from None


def cell_name(cell: dict) -> str:
    return f"{cell['env']['height']}x{cell['env']['width']}_u{cell['env']['num_uavs']}"


def load_cells(path, base: EnvParams, select=None) -> list[tuple[dict, list[EnvParams]]]:
    """A set over sizes, cell by cell: [(the cell's record without its scenarios, its scenarios on
    `cell_base(base, cell)`)], in the file's order; `select`: only the (side, fleet) cells listed,
    in that order (a one-line ValueError for one the file lacks)."""
    where = f"--scenarios {path}"
    obj = read_cell_set(path)
    if obj is None:
        raise ValueError(f"{where}: not a set over sizes (a JSON object with \"cells\")")
    by_size = {(c["side"], c["num_uavs"]): c for c in obj["cells"]}
    if select is not None:
        missing = [s for s in select if tuple(s) not in by_size]
        if missing:
            raise ValueError(f"--cells: {path} holds no cell {missing}; it holds {sorted(by_size)}")
    chosen = obj["cells"] if select is None else [by_size[tuple(s)] for s in select]
    out = []
    for c in chosen:
        b = cell_base(base, c, f"{where}, cell {cell_name(c)}")
        scen = [apply_overrides(b, e, f"{where}, cell {cell_name(c)}, entry {i}") for i, e in enumerate(c["scenarios"])]
        out.append(({k: v for k, v in c.items() if k != "scenarios"}, scen))
    return out


def _cell_of(obj: dict, base: EnvParams, where: str) -> list[EnvParams]:
    """The scenarios of the cell whose sizes are the base's (a run's own evaluation on its space)."""
    now = base.to_dict()
    for c in obj["cells"]:
        if all(c["env"][k] == now[k] for k in SIZE_FIELDS):
            b = cell_base(base, c, where)
            return [apply_overrides(b, e, f"{where}, cell {cell_name(c)}, entry {i}")
                    for i, e in enumerate(c["scenarios"])]
    have = ", ".join(cell_name(c) + f" ({c['env']['max_steps']} steps)" for c in obj["cells"])
    raise ValueError(f"{where}: a set over sizes with no cell of the base's {base.height}x{base.width}, "
                     f"{base.num_uavs} UAVs, {base.max_steps} steps; it holds {have}")


def padded_selection(static: EnvParams, cells, space: str) -> tuple[list[EnvParams], str]:
    """What a run over sizes (TrainConfig.train_cells) chooses its best checkpoint by, every scenario
    padded into the run's static shapes (`pad_params`), so one program scores them all: per trained
    cell, the space's committed validation set's scenarios of that cell (never its evaluation set),
    or, for a cell the set lacks (or a space with none), the cell's base scenario alone.
    -> (scenarios, where they came from, in words)."""
    path = space_validation_file(space)
    by_size = {}
    if path is not None:
        obj = read_cell_set(path)
        have = {(c["side"], c["num_uavs"]) for c in obj["cells"]} if obj else set()
        chosen = [c for c in cells if tuple(c) in have]
        if chosen:
            by_size = {(rec["side"], rec["num_uavs"]): scen for rec, scen in load_cells(path, static, chosen)}
    out = []
    for side, u in cells:
        native = by_size.get((side, u)) or [fleet_params(side, u, static)]
        out += [pad_params(s, static) for s in native]
    where = (f"{path.name}'s cells {sorted(by_size)}" if by_size else "") + \
        (f"{', and ' if by_size else ''}the base scenario of {[c for c in cells if tuple(c) not in by_size]}"
         if len(by_size) < len(cells) else "")
    return out, f"padded into {static.height}x{static.width} with {static.num_uavs} UAVs: {where}"


def report_cells(base: EnvParams, space: str, cells=(), network: str = "fixed") -> list[tuple[dict, list[EnvParams]]]:
    """The cells a run over sizes is reported on, each flown at its own size (unpadded): the run's
    trained cells (`cells`, TrainConfig.train_cells; without them, the cell of the space's set at the
    base's sizes), each with the space's committed evaluation scenarios of that cell, or its base
    scenario alone where the set lacks it; then, for the fleet networks (they fly any size), every
    other cell of the set, the sizes never trained included. [] where the run is not over sizes
    (no cells, and no set over sizes holds one at its sizes). -> [(its record: cell, side, num_uavs,
    trained, scenarios (where they came from), its scenarios on the cell's base)]."""
    path = space_eval_file(space)
    obj = None if path is None else read_cell_set(path)
    in_set = {(c["side"], c["num_uavs"]): c for c in (obj["cells"] if obj else [])}
    now = base.to_dict()
    trained = ([(int(s), int(u)) for s, u in cells] if cells else
               [k for k, c in in_set.items() if all(c["env"][f] == now[f] for f in SIZE_FIELDS)])
    if not trained:
        return []
    order = trained + ([k for k in in_set if k not in trained] if network == "fleet" else [])
    held = {(rec["side"], rec["num_uavs"]): scen
            for rec, scen in (load_cells(path, base, [k for k in order if k in in_set]) if obj else [])}
    out = []
    for side, u in order:
        scen = held.get((side, u)) or [fleet_params(side, u, base)]
        src = f"{path.name}, cell {side}x{side}_u{u}" if (side, u) in held else "the cell's base scenario alone"
        out.append(({"cell": f"{side}x{side}_u{u}", "side": side, "num_uavs": u, "trained": (side, u) in trained,
                     "scenarios": src}, scen))
    return out

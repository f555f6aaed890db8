"""`oc-mappo train`: train OC-MAPPO (or the D3QN baseline) into a run directory."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from ..agents.config import PAPER_SETTINGS, TRAIN_DEFAULTS, TrainConfig, default_config
from ..training import runlock, tracking
from .common import (HelpFormatter, add_common_args, add_parallel_args, cell_table, env_from_args, env_overrides,
                     init_distributed, parse_ints, positive_ints)

# TrainConfig fields exposed as flags (env, preset, target_spread come from the scenario group; the
# scenario space from the preset).
_HIDDEN = {"env", "preset", "target_spread", "scenario_space", "train_cells"}


def _default_text(name: str, default) -> str:
    """The default a flag falls back on: the preset's own where the presets differ (TRAIN_DEFAULTS)."""
    show = lambda v: ",".join(map(str, v)) if isinstance(v, tuple) else str(v)  # noqa: E731
    per = {preset: sizes.get(name, default) for preset, sizes in TRAIN_DEFAULTS.items()}
    if len(set(per.values())) <= 1:
        return f"(default: {show(default)})"
    return "(default: the preset's: " + ", ".join(f"{k} {show(v)}" for k, v in per.items()) + ")"


def add_training_args(p) -> None:
    """One flag per TrainConfig field, its help and choices read from the field (agents/config.py)."""
    g = p.add_argument_group("training (the preset's run, then these overrides)")
    for f in dataclasses.fields(TrainConfig):
        if f.name in _HIDDEN:
            continue
        flag = "--" + f.name.replace("_", "-")
        text = f"{f.metadata['help']} {_default_text(f.name, f.default)}"
        if isinstance(f.default, bool):
            g.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=text)
            continue
        typ = parse_ints if isinstance(f.default, tuple) else type(f.default)
        g.add_argument(flag, type=typ, default=None, choices=f.metadata["choices"] or None, help=text,
                       metavar="INTS" if isinstance(f.default, tuple) else None)
    g.add_argument("--lr", type=float, default=None, help="the same as --actor-lr")
    g.add_argument("--paper-settings", action="store_true",
                   help="the paper's own setting of every default that goes beyond it: "
                   + ", ".join(f"{k}={v}" for k, v in PAPER_SETTINGS.items()))


def register(sub) -> None:
    p = sub.add_parser("train", help="train a policy (OC-MAPPO by default)", description=__doc__,
                       formatter_class=HelpFormatter)
    add_common_args(p, out_required=False)
    add_training_args(p)
    p.add_argument("--config", metavar="FILE", default=None,
                   help="train the config in FILE, a sweep's best.json or a run's config.json, with its seed "
                        "(training flags given here override it; scenario flags are refused)")
    p.add_argument("--cell", metavar="SIDE,U", type=positive_ints, default=None,
                   help="train a specialist at one (side, fleet) cell of the fleet space: a SIDE x SIDE grid with U "
                        "UAVs in its formation and horizon (env/presets.py fleet_params), the fleet space's draws "
                        "there; the preset's modes")
    p.add_argument("--resume", metavar="DIR", default=None, help="continue the stopped run in DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    add_parallel_args(p)
    tracking.add_cli_args(p)
    p.set_defaults(func=run)


def cell_overrides(args, env) -> dict:
    """--cell SIDE,U: the TrainConfig fields of a specialist at that cell of the fleet space (one size,
    no training over sizes); {} without --cell. One-line errors for a bad cell or a flag it sets."""
    from ..env import fleet_params, get_preset, get_space
    from ..scenarios import CELL_FIELDS

    cell = getattr(args, "cell", None)
    if cell is None:
        return {}
    if len(cell) != 2:
        raise ValueError(f"--cell: expected SIDE,U (a grid side and a fleet size), got {','.join(map(str, cell))}")
    given = [f for f in CELL_FIELDS if f in env_overrides(args)]
    if given:
        raise ValueError(f"--cell: it sets the grid, the fleet and the horizon; --{given[0].replace('_', '-')} cannot "
                         "change them")
    side, u = cell
    space = get_preset(args.preset).space
    try:
        cell_env = fleet_params(side, u, env)
    except ValueError as e:
        raise ValueError(f"--cell {side},{u}: {e}") from None
    return dict(env=cell_env, train_cells=(), scenario_space=space if get_space(space).sides else "fleet")


def config_from_args(args) -> TrainConfig:
    env, spread = env_from_args(args)
    over = cell_overrides(args, env)
    env = over.pop("env", env)
    for f in dataclasses.fields(TrainConfig):
        if f.name in _HIDDEN:
            continue
        v = getattr(args, f.name, None)
        if v is not None:
            over[f.name] = v
    if args.lr is not None:
        over["actor_lr"] = args.lr
    if getattr(args, "paper_settings", False):  # the paper's setting under every flag given explicitly
        over = {**PAPER_SETTINGS, **over}
    return default_config(args.preset, env=env, target_spread=spread, **over)


def resume_options(args) -> dict:
    """The options given beside --resume (TrainConfig fields, "env": EnvParams overrides): the run
    applies the safe ones and names the others (training.loop.resume_settings). --preset and --seed
    are the run's own."""
    from .common import env_overrides

    over = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig)
            if f.name not in _HIDDEN and getattr(args, f.name, None) is not None}
    if args.lr is not None:
        over["actor_lr"] = args.lr
    if getattr(args, "paper_settings", False):
        over = {**PAPER_SETTINGS, **over}
    if args.target_spread is not None:
        over["target_spread"] = args.target_spread
    env = env_overrides(args)
    return {**over, **({"env": env} if env else {})}


def run(args) -> int:
    """SIGINT / SIGTERM end it after a saved block (training.loop.Interrupted, status 128 + signal);
    an OSError (a full disk, a folder it may not write) is a one-line error like bad input."""
    try:
        return _run(args)
    except OSError as e:
        where = f" {e.filename}" if getattr(e, "filename", None) else ""
        raise ValueError(f"cannot write{where}: {e.strerror or e}; the run directory is left unfinished "
                         "(no summary.json): free the space and continue it with --resume") from None


def _run(args) -> int:
    if args.config:
        return run_config_file(args)
    if args.resume and args.out and args.out != args.resume:
        raise ValueError("--resume: give the run directory once (--resume DIR), not a different --out")
    if not args.resume and not args.out:
        raise ValueError("--out: required (the run directory to create)")
    config = None if args.resume else config_from_args(args)  # bad flags fail before any JAX set-up
    if args.resume and args.coordinator is None and (Path(args.resume) / "config.json").is_file():
        with runlock.hold(args.resume):  # before the trainer is imported: a second writer leaves at once
            return _train(args, config)
    return _train(args, config)  # (train_run takes the lock: of a new --out, or as process 0)


def _train(args, config) -> int:
    from ..training.loop import train_run

    init_distributed(args)
    par = dict(progress=not args.no_progress, devices=args.devices)
    if args.resume:
        with tracking.track(args.resume, tracking.options_from_args(args)):
            summary = train_run(resume_options(args), args.resume, resume=True, **par)
        out = args.resume
    else:
        with tracking.track(args.out, tracking.options_from_args(args)):
            summary = train_run(config, args.out, seed=args.seed, **par)
        out = args.out
    if not summary:  # a process other than 0 of a distributed run: process 0 reports
        return 0
    print_summary(summary, f"{summary['env_steps']:,} env-steps in {summary['wall_s']:.0f} s -> {out}")
    return 0


def print_summary(summary: dict, tail: str) -> None:
    """The policy's P, then greedy's and the beam's on the same scenarios (summary.json: yardsticks)."""
    print(f"detection probability (argmax policy): predicted {summary['detection_prob_predicted']:.3f}, "
          f"Monte Carlo {summary['detection_prob_monte_carlo']:.3f} +- {summary['stderr']:.3f}; {tail}")
    y = summary["yardsticks"]
    beam = (f", width-{y['beam']['width']} beam {y['beam']['detection_prob_predicted']:.3f}" if "beam" in y
            else " (no beam: not afforded above 3 UAVs)")
    print(f"  beside it, predicted P on the same {y['num_scenarios']} scenario(s): greedy "
          f"{y['greedy']['detection_prob_predicted']:.3f}{beam}")
    if "cells" in summary:
        print(f"  cell by cell (the top line: cell {summary['headline_cell']}), predicted P, each cell at its own "
              "size:")
        print(cell_table(summary["cells"]))


def run_config_file(args) -> int:
    """`train --config FILE --out RUN`: rerun a run's config.json or a sweep's best.json as it is
    (its seed, its algorithm's settings, a sweep batch's "hparams"), training flags on top."""
    from ..training import runs
    from ..training.loop import train_run
    from .common import env_fields

    if args.resume:
        raise ValueError("--config: not with --resume (a stopped run continues from its own config.json)")
    if not args.out:
        raise ValueError("--out: required (the run directory to create)")
    try:
        saved = runs.read_json(args.config)
    except (OSError, ValueError) as e:
        raise ValueError(f"--config {args.config}: cannot read it as JSON ({e})") from None
    if not isinstance(saved, dict) or not isinstance(saved.get("train"), dict):
        raise ValueError(f"--config {args.config}: not a run's config.json or a sweep's best.json (no 'train' object)")
    scenario = [f.name for f in env_fields()] + ["target_spread"]
    given = ["--" + f.replace("_", "-") for f in scenario if getattr(args, f, None) is not None]
    if given:
        raise ValueError(f"--config: the scenario is the file's; {', '.join(given)} cannot change it")
    over = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig)
            if f.name not in _HIDDEN and getattr(args, f.name, None) is not None}
    if args.lr is not None:
        over["actor_lr"] = args.lr
    try:
        config = dataclasses.replace(TrainConfig.from_dict(saved["train"]), **over)
    except TypeError as e:
        raise ValueError(f"--config {args.config}: {e}") from None
    init_distributed(args)
    summary = train_run(config, args.out, seed=int(saved.get("seed", 0)), extra=saved,
                        hparams=saved.get("hparams"), progress=not args.no_progress, devices=args.devices)
    if not summary:
        return 0
    print_summary(summary, f"config {args.config} -> {args.out}")
    return 0

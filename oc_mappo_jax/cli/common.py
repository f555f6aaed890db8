"""Arguments every subcommand shares: --preset, --seed, --out and EnvParams overrides; and the
device and host flags of the commands that train (--devices, --coordinator, --num-processes,
--process-id)."""

from __future__ import annotations

import argparse
import dataclasses

from ..env import EnvParams, get_preset
from ..env.presets import PRESETS

def _pair(s: str) -> tuple[int, int]:
    try:
        r, c = (int(x) for x in s.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'ROW,COL', got {s!r}") from None
    return r, c


def _pairs(s: str) -> tuple[tuple[int, int], ...]:
    return tuple(_pair(x) for x in s.split(";"))


def parse_ints(s: str, min_value: int | None = None) -> tuple[int, ...]:
    """argparse type for 'K,K,...' (every flag that takes a list of ints)."""
    try:
        out = tuple(int(x) for x in s.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated ints, got {s!r}") from None
    if min_value is not None and min(out) < min_value:
        raise argparse.ArgumentTypeError(f"values must be >= {min_value}, got {s!r}")
    return out


def positive_ints(s: str) -> tuple[int, ...]:
    return parse_ints(s, 1)


def positive_int(s: str) -> int:
    """argparse type for one int >= 1."""
    try:
        value = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an int >= 1, got {s!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {s!r}")
    return value


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """`--help` with one "(default: ...)" per flag: added where the help text does not already
    give it, and only for a real default (a None default means "the preset's value" or "unset")."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "(default" in text or not action.option_strings:
            return text
        empty = action.default is None or action.default is False or action.default is argparse.SUPPRESS
        if empty or (isinstance(action.default, (str, list, tuple)) and not action.default):
            return text
        return text + " (default: %(default)s)"


# Pairs of ints are given as "R,C"; lists as "R,C;R,C". The other fields parse as their default's type.
_PARSERS = {"target_start": _pair, "uav_starts": _pairs, "uav_headings": parse_ints}


def env_fields() -> list[dataclasses.Field]:
    """The EnvParams fields the command line overrides (every one: each has its help beside it)."""
    return [f for f in dataclasses.fields(EnvParams) if "help" in f.metadata]


def add_common_args(p: argparse.ArgumentParser, *, out_required: bool = True) -> None:
    add_scenario_args(p)
    p.add_argument("--seed", type=int, default=0, help="PRNG seed")
    p.add_argument("--out", required=out_required, default=None, help="run directory to create (must be new or empty)")


def add_scenario_args(p: argparse.ArgumentParser, *, preset: str = "quick", spread: bool = True) -> None:
    """--preset and the overrides of its EnvParams fields (what env_from_args reads); spread=False
    leaves out --target-spread for a command that never draws a training distribution."""
    g = p.add_argument_group("scenario (a preset, then overrides of its EnvParams fields)")
    g.add_argument("--preset", default=preset, choices=sorted(PRESETS), help="named scenario")
    for f in env_fields():
        flag = "--" + f.name.replace("_", "-")
        if f.metadata["choices"]:
            g.add_argument(flag, choices=f.metadata["choices"], default=None, help=f.metadata["help"])
        else:
            g.add_argument(flag, type=_PARSERS.get(f.name, type(f.default)), default=None, help=f.metadata["help"])
        if f.name == "target_start":
            if spread:
                g.add_argument("--target-spread", type=int, default=None,
                               help="training distribution: target start uniform within +-N cells (preset's default)")
            else:
                p.set_defaults(target_spread=None)  # env_from_args reads it: the preset's


def env_overrides(args: argparse.Namespace) -> dict:
    """The EnvParams fields given on the command line (field -> value), nothing else."""
    return {f.name: getattr(args, f.name) for f in env_fields() if getattr(args, f.name, None) is not None}


def env_from_args(args: argparse.Namespace) -> tuple[EnvParams, int]:
    """The preset's EnvParams with the given overrides applied, and the target spread.
    Raises ValueError naming the field (and so the flag) that is wrong."""
    preset = get_preset(args.preset)
    over = env_overrides(args)
    base = preset.env
    if "num_uavs" in over and over["num_uavs"] != base.num_uavs:
        if "uav_starts" not in over or "uav_headings" not in over:
            raise ValueError("--num-uavs: give --uav-starts and --uav-headings for the new number of UAVs")
    params = dataclasses.replace(base, **over)
    spread = preset.target_spread if args.target_spread is None else args.target_spread
    if spread < 0:
        raise ValueError(f"--target-spread: must be >= 0, got {spread}")
    return params, spread


def _devices(s: str) -> int | str:
    if s == "all":
        return s
    try:
        return positive_int(s)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected a device count >= 1 or 'all', got {s!r}") from None


def add_parallel_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("devices and hosts (docs/howto/long-runs.md)")
    g.add_argument("--devices", type=_devices, default=None,
                   help="devices to split the environment batch over, or 'all' (default: 1; with "
                        "--num-processes, every device of every process); num_envs must be a multiple")
    g.add_argument("--coordinator", metavar="HOST:PORT", default=None,
                   help="jax.distributed coordinator (process 0's address), or 'auto' to let JAX read the "
                        "cluster's environment (SLURM, Open MPI, ...)")
    g.add_argument("--num-processes", type=int, default=None, help="processes in the distributed run")
    g.add_argument("--process-id", type=int, default=None, help="this process's index, 0..num-processes-1")


def init_distributed(args: argparse.Namespace) -> None:
    """jax.distributed.initialize from --coordinator / --num-processes / --process-id (before any
    computation); nothing without --coordinator. Bad combinations are one-line ValueErrors."""
    coord, n, i = args.coordinator, args.num_processes, args.process_id
    if coord is None:
        if n is not None or i is not None:
            raise ValueError("--num-processes/--process-id: give --coordinator HOST:PORT (or auto) too")
        return
    import jax

    if coord == "auto":
        kw = {}
    else:
        if n is None or i is None:
            raise ValueError("--coordinator: give --num-processes and --process-id with it")
        host, _, port = coord.rpartition(":")
        if not host or not port.isdigit():
            raise ValueError(f"--coordinator {coord}: expected HOST:PORT")
        if n < 1 or not 0 <= i < n:
            raise ValueError(f"--process-id {i}: must lie in 0..{n - 1} (--num-processes {n})")
        kw = dict(coordinator_address=coord, num_processes=n, process_id=i)
    try:
        jax.distributed.initialize(**kw)
    except (RuntimeError, ValueError) as e:
        raise ValueError(f"--coordinator {coord}: jax.distributed.initialize failed: "
                         f"{str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__}") from None


def cell_table(rows: list[dict]) -> str:
    """The per-cell table of a report over sizes (summary.json's "cells"): the headline policy's
    argmax P, its worst member's, its separation breaches per episode, greedy's and the beam's P on
    the same scenarios ("-" where the beam is not afforded)."""
    lines = [f"  {'cell':<10} {'trained':<8} {'scen':>5} {'P argmax':>9} {'worst seed':>10} {'breaches':>9} "
             f"{'greedy':>7} {'beam':>7}"]
    for r in rows:
        beam = "-" if r.get("beam") is None else f"{r['beam']:.3f}"
        lines.append(f"  {r['cell']:<10} {'yes' if r['trained'] else 'no':<8} {r['num_scenarios']:>5} "
                     f"{r['detection_prob_predicted']:>9.3f} {min(r['per_seed_predicted']):>10.3f} "
                     f"{r['separation_violations']:>9.2f} {r['greedy']:>7.3f} {beam:>7}")
    return "\n".join(lines)

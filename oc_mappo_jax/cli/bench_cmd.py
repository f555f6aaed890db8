"""`oc-mappo bench {env,train,ga,mc,hostloop,adapters,all} --json FILE`: measured figures, each printed
beside its comparison measured in the same run (so the ratios hold on a busy machine). `all` runs
every bench but adapters at its default sizes and writes one JSON with a section per bench; `report
FILE --into DOC` writes that JSON's tables into a document's marked blocks (docs/costs.md and
docs/performance.md). The benches are library functions (oc_mappo_jax/bench/); this module makes their flags,
each flag's default read from the function's signature."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.util
import inspect
import sys

from .common import HelpFormatter, add_scenario_args, env_from_args

BENCHES = {
    "env": "env-only throughput at N=768 against the streaming bandwidth and the NumPy env",
    "train": "the trainer's update: env-steps/s, FLOPs, FLOP/s against the f32 matmul rate, per layer",
    "ga": "the JAX genetic algorithm at Table 3's budget (bench/ga.py), against PyGAD when installed",
    "mc": "Monte Carlo at Fig. 7's budget (200 plans x 1000 walks) against the NumPy reference",
    "hostloop": "the host-loop trainer with the NumPy env (paper Fig. 8) against the fused trainer",
    "adapters": "the PettingZoo and JaxMARL adapters' step cost against the native env (needs their extras)",
}
# the sections of a `bench all` JSON, in the order `bench report` names missing ones (adapters need
# extras the tables do not assume)
ALL = ("env", "train", "ga", "mc", "hostloop")


def _at_least(lo: int):
    def parse(s: str) -> int:
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an int, got {s!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"must be >= {lo}, got {v}")
        return v

    return parse


def _modes(s: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in s.split(",") if x.strip())  # bench/ga.py checks the names


_count = _at_least(1)

# Each bench's own settings: (parameter of its function, argparse type, help). The flag is the
# parameter with dashes, its default the function's, so neither is written twice.
SETTINGS = {
    "env": [("num_envs", _count, "batch size N"), ("steps", _count, "env steps per timed call"),
            ("repeats", _count, "timed calls, the best kept"),
            ("numpy_budget_s", float, "seconds the NumPy batched env runs for its row")],
    "train": [("repeats", _count, "timed calls, the best kept"),
              ("matmul_size", _count, "n of the n x n f32 matmul yardstick"),
              ("layers", bool, "the per-layer table")],
    "ga": [("seeds", _count, "seeds per row, median reported"), ("generations", _count, "generations"),
           ("population", _count, "population"), ("parents", _count, "parents mating"),
           ("elites", _at_least(0), "elites kept"), ("mutation_rate", float, "per-gene mutation probability"),
           ("modes", _modes, "rows to measure, comma-separated")],
    "mc": [("plans", _count, "random plans"), ("walks", _count, "walks per plan"),
           ("repeats", _count, "timed calls, the best kept"),
           ("numpy_plans", _at_least(0), "plans the NumPy reference runs (its time scaled to all plans)")],
    "hostloop": [("host_envs", _count, "environments of the host loop"),
                 ("updates", _count, "timed updates of each trainer, the best kept"),
                 ("updates_to_target", _count, "updates to 0.9 on the paper preset (its committed learning curve)")],
    "adapters": [("steps", _count, "steps timed one env at a time"), ("num_envs", _count, "batch size under vmap"),
                 ("rollout", _count, "lax.scan steps of the batch")],
}
# the TrainConfig sizes bench train and hostloop take from the preset unless given
TRAIN_SIZES = [("num_envs", "N"), ("rollout_steps", "R"), ("num_minibatches", "minibatches per epoch")]
# the extras bench adapters imports: (extra, its modules)
ADAPTER_EXTRAS = (("pettingzoo", ("pettingzoo", "gymnasium")), ("jaxmarl", ("jaxmarl",)))


def _module(name: str):
    return importlib.import_module(f"oc_mappo_jax.bench.{name}")


def _function(name: str):
    mod = _module(name)
    return mod.run if name == "ga" else mod.measure


def _flag(param: str) -> str:
    return "--" + param.replace("_", "-")


def _add_settings(bp: argparse.ArgumentParser, name: str) -> None:
    sig = inspect.signature(_function(name)).parameters
    if name == "adapters":  # the adapters are built from a preset's name, not from EnvParams
        from ..env.presets import PRESETS

        bp.add_argument("--preset", default=sig["preset"].default, choices=sorted(PRESETS), help="named scenario")
    else:
        from ..bench.common import PRESET

        # only train and hostloop draw the training distribution that --target-spread sets
        add_scenario_args(bp, preset=PRESET, spread=name in ("train", "hostloop"))
    g = bp.add_argument_group("benchmark")
    if name in ("train", "hostloop"):
        for param, what in TRAIN_SIZES:
            g.add_argument(_flag(param), type=_count, default=None, help=f"{what} (default: the preset's)")
    if name == "train":  # the host-loop trainer has the fixed networks only
        from ..agents.config import NETWORKS

        g.add_argument("--network", choices=NETWORKS, default=None,
                       help="the network family trained (default: the preset's; fleet: any grid, any fleet, as "
                            "`train --network fleet`), to bench the fleet networks' env-steps/s beside the fixed ones")
    for param, typ, hlp in SETTINGS[name]:
        default = sig[param].default
        if typ is bool:
            g.add_argument(_flag(param), action=argparse.BooleanOptionalAction, default=default, help=hlp)
        elif isinstance(default, tuple):
            g.add_argument(_flag(param), type=typ, default=default, help=f"{hlp} (default: {','.join(default)})")
        else:
            g.add_argument(_flag(param), type=typ, default=default, help=hlp)
    bp.add_argument("--seed", type=int, default=sig["seed"].default, help="PRNG seed")
    bp.add_argument("--json", default="results/bench_ga.json" if name == "ga" else None,
                    help="where to write the figures")
    if name != "ga":  # bench ga always compiles for real: its compile time is a row of its table
        bp.add_argument("--compile-cache", action=argparse.BooleanOptionalAction, default=False,
                        help="keep the persistent compilation cache on (compile times may then be cache reads)")


def register(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks (" + ", ".join(BENCHES) + ", all, report)", description=__doc__)
    bsub = p.add_subparsers(dest="bench", required=True, metavar="BENCH")
    for name, hlp in BENCHES.items():
        bp = bsub.add_parser(name, help=hlp, description=_module(name).__doc__, formatter_class=HelpFormatter)
        _add_settings(bp, name)
        bp.set_defaults(func=_run_one)
    ap = bsub.add_parser("all", help="every bench but adapters at its defaults, one JSON", description=__doc__,
                         formatter_class=HelpFormatter)
    ap.add_argument("--json", default="results/bench_all.json", help="where to write the figures")
    ap.add_argument("--seed", type=int, default=0, help="PRNG seed")
    ap.set_defaults(func=_run_all)
    rp = bsub.add_parser("report", help="the tables of a `bench all` JSON, printed or written into docs",
                         description="Render the summary table of `oc-mappo bench all --json FILE` and print it, "
                                     "or write the summary and per-layer tables into each --into document's "
                                     "`<!-- bench:summary ... -->` / `<!-- bench:layers ... -->` blocks.")
    rp.add_argument("file", help="a JSON written by `oc-mappo bench all --json`")
    rp.add_argument("--into", nargs="+", default=[], metavar="DOC",
                    help="Markdown files whose bench blocks are replaced (default: print only)")
    rp.set_defaults(func=_run_report)


def train_config(args: argparse.Namespace):
    """The preset's training config with the scenario and size flags given."""
    from ..agents.config import default_config

    params, spread = env_from_args(args)
    names = [p for p, _ in TRAIN_SIZES] + ["network"]
    over = {p: getattr(args, p) for p in names if getattr(args, p, None) is not None}
    return default_config(args.preset, env=params, target_spread=spread, **over)


def _check_extras() -> None:
    for extra, modules in ADAPTER_EXTRAS:
        missing = [m for m in modules if importlib.util.find_spec(m) is None]
        if missing:
            raise ValueError(f"bench adapters needs the {extra} extra (pip install -e '.[{extra}]'): "
                             f"no module {missing[0]}")


def _subject(args: argparse.Namespace):
    """What the bench function measures: EnvParams, a TrainConfig, or (adapters) a preset name."""
    if args.bench in ("train", "hostloop"):
        return train_config(args)
    if args.bench == "adapters":
        _check_extras()
        return args.preset
    return env_from_args(args)[0]


def _call(name: str, subject, **kw):
    """The bench function; a ValueError about one of its parameters names the flag instead."""
    try:
        return _function(name)(subject, **kw)
    except ValueError as e:
        msg = str(e)
        for param in kw:
            if msg.startswith(f"{param}:"):
                raise ValueError(_flag(param) + msg[len(param):]) from None
        raise


def ga_summary(out: dict) -> dict:
    """bench ga's figures as `bench all` keeps them: ga.table3_s is the JAX GA's median wall time."""
    rows = {r["mode"]: r for r in out["rows"]}
    res = {"rows": out["rows"], "pygad_version": out.get("pygad_version")}
    if "jax" in rows:
        res["table3_s"] = rows["jax"]["wall_s"]
        res["compile_s"] = rows["jax"]["compile_s"]
    for mode in ("pygad_batch", "pygad"):
        if mode in rows and "jax" in rows:
            res[f"{mode}_s"] = rows[mode]["wall_s"]
            res[f"{mode}_over_jax"] = rows[mode]["wall_s"] / rows["jax"]["wall_s"]
    return res


def _ga_modes() -> tuple[str, ...]:
    if importlib.util.find_spec("pygad") is None:
        print("bench ga: PyGAD not installed (pip install -e '.[bench]'): JAX GA only", file=sys.stderr)
        return ("jax",)
    return ("jax", "pygad_batch")


def _write(path, obj) -> None:
    if path:
        from ..training.runs import write_results

        write_results(path, obj)


def _run_one(args: argparse.Namespace) -> int:
    from ..bench.common import machine, real_compiles

    name = args.bench
    kw = {p: getattr(args, p) for p, _t, _h in SETTINGS[name]}
    subject = _subject(args)
    if name == "ga":  # its JSON is its own (rows, per-seed values, the settings), as it always was
        with real_compiles():
            _write(args.json, _call(name, subject, **kw, seed=args.seed))
        return 0
    with contextlib.nullcontext() if args.compile_cache else real_compiles():
        res = _call(name, subject, **kw, seed=args.seed)
    _write(args.json, {"machine": machine(), name: res})
    return 0


def _run_all(args: argparse.Namespace) -> int:
    from ..agents.config import default_config
    from ..bench import env, ga, hostloop, mc, train
    from ..bench.common import PRESET, machine, real_compiles
    from ..bench.report import table
    from ..env import get_preset

    params, config = get_preset(PRESET).env, default_config(PRESET)
    out = {"machine": machine()}
    with real_compiles():
        out["env"] = env.measure(params, seed=args.seed)
        out["mc"] = mc.measure(params, seed=args.seed)
        out["train"] = train.measure(config, seed=args.seed)
        out["hostloop"] = hostloop.measure(config, seed=args.seed)
        # three seeds, not five: the committed figures' condition, and a shorter `all`
        out["ga"] = ga_summary(ga.run(params, seeds=3, modes=_ga_modes(), seed=args.seed))
    _write(args.json, out)
    print("\n" + table(out))
    return 0


def _run_report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..bench.report import table, write_into
    from ..training.runs import read_json

    try:
        res = read_json(Path(args.file))
    except (OSError, ValueError) as e:
        raise ValueError(f"{args.file}: cannot be read as JSON ({e.__class__.__name__}: {e})") from None
    missing = [k for k in ("machine", *ALL) if not isinstance(res, dict) or k not in res]
    if missing:
        raise ValueError(f"{args.file}: not a `bench all` JSON (no {', '.join(missing)} section)")
    if not args.into:
        print(table(res))
    for doc in args.into:
        if not Path(doc).is_file():
            raise ValueError(f"--into {doc}: no such file")
        changed = write_into(Path(doc), res, args.file)
        print(f"{doc}: {'updated ' + ', '.join(changed) if changed else 'already up to date'}")
    return 0

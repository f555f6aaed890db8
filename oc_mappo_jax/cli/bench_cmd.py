"""`oc-mappo bench {env,train,ga,mc,hostloop,all} --json FILE`: measured figures, each printed beside
its comparison measured in the same run (so the ratios hold on a busy machine). `all` runs every
bench at its default sizes and writes one JSON with a section per bench; `report FILE --into DOC`
writes that JSON's tables into a document's marked blocks (the README's cost section)."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import sys
import tempfile

BENCHES = {
    "env": "env-only throughput at N=768 against the streaming bandwidth and the NumPy env",
    "train": "the trainer's update: env-steps/s, FLOPs, FLOP/s against the f32 matmul rate, per layer",
    "ga": "the JAX genetic algorithm at Table 3's budget (bench/ga.py), against PyGAD when installed",
    "mc": "Monte Carlo at Fig. 7's budget (200 plans x 1000 walks) against the NumPy reference",
    "hostloop": "the host-loop trainer with the NumPy env (paper Fig. 8) against the fused trainer",
}


def register(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks (" + ", ".join(BENCHES) + ", all)", description=__doc__)
    bsub = p.add_subparsers(dest="bench", required=True, metavar="BENCH")
    for name, hlp in BENCHES.items():
        bp = bsub.add_parser(name, help=hlp, description=hlp)
        _module(name).add_args(bp)
        if name != "ga":
            bp.add_argument("--json", default=None, help="where to write the figures")
            bp.add_argument("--compile-cache", action="store_true",
                            help="keep the persistent compilation cache on (compile times may then be cache reads)")
        bp.set_defaults(func=_run_one)
    ap = bsub.add_parser("all", help="every bench at its defaults, one JSON", description=__doc__)
    ap.add_argument("--json", default="results/bench_all.json", help="where to write the figures")
    ap.add_argument("--seed", type=int, default=0)
    ap.set_defaults(func=_run_all)
    rp = bsub.add_parser("report", help="the tables of a `bench all` JSON, printed or written into docs",
                         description="Render the summary table of `oc-mappo bench all --json FILE` and print it, "
                                     "or write the summary and per-layer tables into each --into document's "
                                     "`<!-- bench:summary ... -->` / `<!-- bench:layers ... -->` blocks.")
    rp.add_argument("file", help="a JSON written by `oc-mappo bench all --json`")
    rp.add_argument("--into", nargs="+", default=[], metavar="DOC",
                    help="Markdown files whose bench blocks are replaced (default: print only)")
    rp.set_defaults(func=_run_report)


def _module(name: str):
    return importlib.import_module(f"oc_mappo_jax.bench.{name}")


def _defaults(name: str, seed: int, extra: list[str] = ()) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    _module(name).add_args(p)
    return p.parse_args(["--seed", str(seed), *extra])


def run_ga(args: argparse.Namespace) -> dict:
    """bench/ga.py's own run (its JSON read back): ga.table3_s is the JAX GA's median wall time."""
    ga = _module("ga")
    with tempfile.TemporaryDirectory() as tmp:
        args.json = os.path.join(tmp, "ga.json")
        ga.run(args)
        with open(args.json) as f:
            out = json.load(f)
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


def _ga_args(seed: int) -> argparse.Namespace:
    try:
        import pygad  # noqa: F401

        modes = "jax,pygad_batch"
    except ImportError:
        print("bench ga: PyGAD not installed (pip install -e '.[bench]'): JAX GA only", file=sys.stderr)
        modes = "jax"
    return _defaults("ga", seed, ["--seeds", "3", "--modes", modes])


def _write(path, obj) -> None:
    if path:
        from ..training.runs import write_results

        write_results(path, obj)


def _run_one(args: argparse.Namespace) -> int:
    from ..bench.common import machine, real_compiles

    if args.bench == "ga":
        with real_compiles():
            return _module("ga").run(args)
    with contextlib.nullcontext() if args.compile_cache else real_compiles():
        res = _module(args.bench).measure(args)
    _write(args.json, {"machine": machine(), args.bench: res})
    return 0


def _run_all(args: argparse.Namespace) -> int:
    from ..bench.common import machine, real_compiles

    out = {"machine": machine()}
    with real_compiles():
        for name in ("env", "mc", "train", "hostloop"):
            out[name] = _module(name).measure(_defaults(name, args.seed))
        out["ga"] = run_ga(_ga_args(args.seed))
    _write(args.json, out)
    from ..bench.report import table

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
    missing = [k for k in ("machine", *BENCHES) if not isinstance(res, dict) or k not in res]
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

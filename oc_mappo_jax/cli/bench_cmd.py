"""`oc-mappo bench {env,train,ga}`: measured figures, side by side, in one run."""

from __future__ import annotations

import importlib

BENCHES = {
    "env": "env-only throughput: JAX vmap+scan vs the NumPy reference, one env at a time and batched",
    "train": "training env-steps/s, FLOPs per sample, network time and matmul FLOP/s",
    "ga": "the JAX genetic algorithm against PyGAD on the same budget",
}


def register(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks (env, train, ga)", description=__doc__)
    bsub = p.add_subparsers(dest="bench", required=True, metavar="BENCH")
    for name, hlp in BENCHES.items():
        try:
            mod = importlib.import_module(f"oc_mappo_jax.bench.{name}")
        except ModuleNotFoundError as e:
            if e.name != f"oc_mappo_jax.bench.{name}":
                raise
            continue
        bp = bsub.add_parser(name, help=hlp, description=hlp)
        mod.add_args(bp)
        bp.set_defaults(func=mod.run)

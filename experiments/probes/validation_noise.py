"""How much of a round's change in the validation P is noise (docs/learning.md, the improve
section): an `oc-mappo improve` run's students at the given rounds, each flown by its argmax on the
run's validation set, and per pair of rounds the mean change of a scenario's P with its paired
standard error (the spread of the per-scenario changes over the square root of their count).

    python experiments/probes/validation_noise.py --run runs/any600_s0_t01 --rounds 0,1,3,6 \\
        --out experiments/results/validation_noise.json

runs/any600_s0_t01: `oc-mappo improve --run runs/any600_s0 --checkpoint best --episodes 256 --beta
0.5 --rounds 6 --tau 0.1 --keep-worse --out runs/any600_s0_t01` (runs/any600_s0: `oc-mappo train
--preset anywhere --seed 0 --out runs/any600_s0`).
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # experiments/: fig_common


def paired(p: dict[int, np.ndarray]) -> list[dict]:
    """Per pair of rounds (a < b): the mean per-scenario change of P from a to b, its paired
    standard error, and how many scenarios changed at all."""
    out = []
    for a, b in itertools.combinations(sorted(p), 2):
        d = p[b] - p[a]
        out.append({"from": a, "to": b, "mean_change": float(d.mean()),
                    "paired_se": float(d.std(ddof=1) / np.sqrt(len(d))),
                    "scenarios_changed": int(np.sum(np.abs(d) > 1e-6))})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", required=True, help="a finished `oc-mappo improve` run")
    ap.add_argument("--rounds", default="0,1,3,6", help="comma-separated rounds whose students are flown")
    ap.add_argument("--out", default=None, help="write the figures to this JSON file")
    args = ap.parse_args(argv)
    run = Path(args.run)
    if not (run / "summary.json").is_file():
        ap.error(f"--run {run}: no summary.json there; not a finished run")
    try:
        rounds = sorted({int(r) for r in args.rounds.split(",")})
    except ValueError:
        ap.error(f"--rounds: comma-separated integers, got {args.rounds!r}")

    import fig_common as fc
    from oc_mappo_jax.files import write_results
    from oc_mappo_jax.training.improve import validation_scenarios
    from oc_mappo_jax.training.loop import load_run

    scenarios, where = validation_scenarios(load_run(run)[0])
    p = {}
    for r in rounds:
        (_, make, params), *_ = fc.learned(run, step=r)[1]  # member 0
        p[r] = np.asarray(fc.score_policy(make, params, scenarios)["p"])
        print(f"round {r}: validation P {p[r].mean():.4f}")
    pairs = paired(p)
    for x in pairs:
        print(f"round {x['from']} -> {x['to']}: {x['mean_change']:+.4f} (paired SE {x['paired_se']:.4f}, "
              f"{x['scenarios_changed']} of {len(scenarios)} scenarios changed)")
    if args.out:
        write_results(args.out, {"command": f"python experiments/probes/validation_noise.py --run {args.run} "
                                            f"--rounds {args.rounds} --out {args.out}",
                                 "validation": where["source"], "scenarios": len(scenarios),
                                 "valid_p": {str(r): float(v.mean()) for r, v in p.items()}, "pairs": pairs})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

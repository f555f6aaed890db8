"""The two shield rules side by side (docs/known-issues.md): every member of each --run, by its
argmax, and greedy, flown closed loop on every set of experiments/improve.py (the four strata of the
`anywhere` evaluation set, the generalist's 256, the paper's scenario, the three outside sets) under
separation "shield" and "shield-ahead" (env/dynamics.py). Per set, method and rule: the mean P,
breaches and shielded steps per episode; per set and method, the largest change of one scenario's P
from the rule. Then the env alone (bench/env.py's measure) at --num-envs under each rule, the two
timed alternately, --repeats times each.

    python experiments/probes/shield_ahead.py --run pretrained/generalist --run runs/any600_s0 \\
        --out experiments/results/shield_ahead.json

runs/any600_s0: `oc-mappo train --preset anywhere --seed 0 --out runs/any600_s0` (its last update).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # experiments/: fig_common, improve

RULES = ("shield", "shield-ahead")


def score_rules(sets: dict, methods: list) -> dict:
    """-> set -> method -> rule -> per-scenario scores; methods [(label, make, params)], None for greedy."""
    import fig_common as fc

    out = {}
    for name, scen in sets.items():
        out[name] = {}
        for label, make, params in methods:
            out[name][label] = {}
            for rule in RULES:
                flown = [s.replace(separation=rule) for s in scen]
                out[name][label][rule] = (fc.score_planner("greedy", flown) if make is None
                                          else fc.score_policy(make, params, flown))
    return out


def table(scores: dict) -> dict:
    """Per set, method and rule: mean P, breaches and shielded steps per episode; per set and
    method, the largest |change| of a scenario's P between the rules."""
    out = {}
    for name, per in scores.items():
        out[name] = {}
        for label, rules in per.items():
            row = {rule: {"mean_p": float(np.mean(r["p"])), "breaches_per_episode": float(np.mean(r["breaches"])),
                          "shielded_per_episode": float(np.mean(r["shielded"]))} for rule, r in rules.items()}
            diff = np.asarray(rules[RULES[1]]["p"]) - np.asarray(rules[RULES[0]]["p"])
            row["largest_change"] = float(diff[np.argmax(np.abs(diff))])
            out[name][label] = row
    return out


def env_cost(num_envs: int, steps: int, repeats: int) -> dict:
    """bench/env.measure's env-steps/s of the `anywhere` preset under each rule, alternated."""
    from oc_mappo_jax.bench.env import measure
    from oc_mappo_jax.env import get_preset

    base = get_preset("anywhere").env
    rates = {rule: [] for rule in RULES}
    for _ in range(repeats):
        for rule in RULES:
            res = measure(base.replace(separation=rule), num_envs=num_envs, steps=steps, repeats=1, numpy_budget_s=0.0)
            rates[rule].append(res[f"steps_per_s_{num_envs}"])
    best = {rule: max(v) for rule, v in rates.items()}
    return {"num_envs": num_envs, "steps": steps, "env_steps_per_s": rates, "best": best,
            "ahead_over_shield": best[RULES[1]] / best[RULES[0]]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", action="append", required=True, metavar="DIR",
                    help="a finished run directory (repeatable): every member's argmax, its last checkpoint")
    ap.add_argument("--first", type=int, default=None, metavar="N", help="each set's first N scenarios only")
    ap.add_argument("--num-envs", type=int, default=256, help="the env bench's batch (default: 256)")
    ap.add_argument("--steps", type=int, default=240, help="env steps per timed call (default: 240)")
    ap.add_argument("--repeats", type=int, default=3, help="timed calls per rule (default: 3)")
    ap.add_argument("--out", default=None, help="write the figures to this JSON file")
    args = ap.parse_args(argv)
    missing = [d for d in args.run if not (Path(d) / "summary.json").is_file()]
    if missing:
        ap.error(f"--run {missing[0]}: no summary.json there; not a finished run")

    import fig_common as fc
    from improve import SET_NAMES, scenario_sets

    from oc_mappo_jax.bench.common import machine
    from oc_mappo_jax.files import write_results

    methods = [("greedy", None, None)]
    for run in args.run:
        methods += fc.learned(Path(run))[1]
    sets = scenario_sets(args.first)
    res = {"rules": list(RULES), "sets": {k: len(v) for k, v in sets.items()},
           "table": table(score_rules(sets, methods))}
    for name, per in res["table"].items():
        print(SET_NAMES[name])
        for label, row in per.items():
            print(f"  {label:32s}" + "".join(f"  {rule}: P {row[rule]['mean_p']:.5f} breaches "
                                              f"{row[rule]['breaches_per_episode']:.3f}" for rule in RULES)
                  + f"  largest change {row['largest_change']:+.4f}")
    res["env"] = env_cost(args.num_envs, args.steps, args.repeats)
    print(f"env alone, N={args.num_envs}: " + ", ".join(f"{rule} {v:,.0f} env-steps/s"
                                                       for rule, v in res["env"]["best"].items())
          + f" (ratio {res['env']['ahead_over_shield']:.2f})")
    if args.out:
        res["machine"] = machine()
        res["command"] = "python experiments/probes/shield_ahead.py " + " ".join(
            f"--run {r}" for r in args.run) + (f" --first {args.first}" if args.first else "") + f" --out {args.out}"
        write_results(args.out, res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Every baseline on one preset, through the same evaluation, in one table.

    python experiments/baselines_table.py --preset paper --out results/baselines_paper
    python experiments/baselines_table.py --preset quick --out /tmp/b --train-updates 30   # a few minutes

Runs (each into its own run directory under --out, via the `oc-mappo` CLI, reused when there): the classic planners
(random, lawnmower, greedy), the beam search over joint actions (--beam-width, the best-known
plan), the genetic algorithm (Table 3), and trained policies: OC-MAPPO, the
sparse-reward MAPPO baseline and D3QN (--train-updates each; 0 skips training). Prints a markdown
table of predicted and Monte Carlo detection probability (deterministic policies, first evaluated
scenario set), each method's distance to the beam's predicted P, separation violations and wall
time, and writes it as table.json.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import fig_common as fc


def run(name: str, argv: list[str], out: Path) -> dict:
    d = fc.cached(out, name, argv)
    s = fc.summary(d)
    return {"name": name, "command": "oc-mappo " + " ".join(argv) + f" --out {d}",
            **{k: s.get(k) for k in ("detection_prob_predicted", "detection_prob_monte_carlo", "stderr",
                                     "separation_violations", "wall_s", "env_steps")}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--out", required=True)
    ap.add_argument("--train-updates", type=int, default=0, help="updates for each trained baseline (0 = skip)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--beam-width", type=int, default=fc.BEAM_WIDTH, help="the beam search's width (0 = skip it; "
                    "default: %(default)s)")
    args = ap.parse_args(argv)
    fc.check_paths(args, args.out)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    common = ["--preset", args.preset, "--seed", str(args.seed)]
    rows = [run(p, ["eval", "--policy", p, *common], out) for p in ("random", "lawnmower", "greedy")]
    if args.beam_width:
        rows.append(run("beam", ["eval", "--policy", "beam", "--beam-width", str(args.beam_width), *common], out))
    rows.append(run("ga", ["ga", *common], out))
    if args.train_updates:
        t = ["--num-updates", str(args.train_updates), "--no-progress"]
        rows.append(run("oc-mappo", ["train", *common, *t], out))
        rows.append(run("mappo-sparse", ["train", *common, "--reward-mode", "sparse", *t], out))
        rows.append(run("d3qn", ["train", *common, "--algo", "d3qn", *t], out))
    print(f"\n{args.preset} preset, deterministic policies\n")
    best = next((r["detection_prob_predicted"] for r in rows if r["name"] == "beam"), None)
    for r in rows:
        r["below_beam"] = None if best is None else best - r["detection_prob_predicted"]
    print("| method | predicted P | below the beam's | Monte Carlo P (stderr) | violations / episode | wall s |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        gap = "" if r["below_beam"] is None else f"{r['below_beam']:+.3f}"
        print(f"| {r['name']} | {r['detection_prob_predicted']:.3f} | {gap} | {r['detection_prob_monte_carlo']:.3f} "
              f"({r['stderr']:.3f}) | {r['separation_violations']:.2f} | {r['wall_s']:.0f} |")
    fc.write_results(out / "table.json", {"command": fc.command("baselines_table.py", argv), "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())

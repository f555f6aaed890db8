"""Learning curves of the default trainer against the paper's network, with greedy as the yardstick.

For one preset: train the defaults and `--paper-settings` (the paper's network and optimiser, see
agents/config.py PAPER_SETTINGS) on S seeds each (one vmapped run each), evaluate the greedy
3-step lookahead planner on the same scenarios, and write into --out-dir:
  learning_<preset>.png    P (argmax evaluation) against env-steps and wall time, seed mean and
                           min-max band, greedy dashed;
  learning_<preset>.json   the curves (update, env-steps, wall time, per-seed P), every seed's last
                           and best P, greedy's P, the configs and seeds, the command.

    python experiments/learning_curves.py --preset quick --seeds 3       # about 10 min on 2 cores
    python experiments/learning_curves.py --preset quick --reuse default=runs/a paper=runs/b
                                                                          # plot runs already made
Training runs go to --work (default experiments/runs/learning, git-ignored) and are reused when
their command is the same (experiments/fig_common.py's run cache).
A run's wall-time axis includes whatever else shared the machine; the JSON keeps the load average.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import fig_common as fc


def train(preset: str, seeds: int, work: Path, paper: bool, updates: int | None) -> Path:
    return fc.cached(work, "paper" if paper else "default",
                     ["train", "--preset", preset, "--num-seeds", str(seeds),
                      *(["--num-updates", str(updates)] if updates else []), *(["--paper-settings"] if paper else [])])


def record(run: Path) -> dict:
    from oc_mappo_jax.training import runs
    from oc_mappo_jax.viz.curves import read_curve

    s = runs.read_json(run / "summary.json")
    c = read_curve(run, "eval_detection_prob_predicted")
    return {
        "run": str(run),
        "config": runs.read_json(run / "config.json"),
        "last": [m["detection_prob_predicted"] for m in s["per_seed"]],
        "best": [m["best"]["detection_prob_predicted"] for m in s["per_seed"]],
        "best_update": [m["best"]["update"] for m in s["per_seed"]],
        "wall_s": s["wall_s"],
        "curve": {k: c[k].tolist() for k in ("env_steps", "wall_s", "values")},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--seeds", type=int, default=3, help="seeds per setting (default: 3)")
    ap.add_argument("--updates", type=int, default=None, help="updates (default: the preset's)")
    fc.add_work(ap, fc.HERE / "runs" / "learning")
    ap.add_argument("--out-dir", default=str(fc.RESULTS), help="figure and JSON (default: experiments/results)")
    ap.add_argument("--reuse", nargs="*", default=[], metavar="NAME=RUN",
                    help="use finished runs instead of training: default=DIR and/or paper=DIR")
    args = ap.parse_args(argv)
    fc.check_paths(args, args.out_dir)
    if args.seeds < 3:
        print("note: fewer than 3 seeds is an anecdote, not a learning figure", file=sys.stderr)
    reuse = dict(r.split("=", 1) for r in args.reuse)
    if set(reuse) - {"default", "paper"}:
        raise SystemExit("--reuse: names are default and paper")
    work = Path(args.work) / args.preset
    t0 = time.time()
    runs_ = {}
    for name in ("default", "paper"):
        runs_[name] = Path(reuse[name]) if name in reuse else train(
            args.preset, args.seeds, work, name == "paper", args.updates)
    p_greedy = fc.yardsticks(work, runs_["default"])["greedy"]

    from oc_mappo_jax.viz.curves import plot_curves

    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    png = out_dir / f"learning_{args.preset}.png"
    if png.exists():
        png.unlink()
    plot_curves([runs_["default"], runs_["paper"]], png, labels=["defaults", "--paper-settings"],
                metric="eval_detection_prob_predicted", references=[p_greedy],
                reference_labels=["greedy 3-step lookahead"],
                title=f"{args.preset}: OC-MAPPO, argmax policy, {args.seeds} seeds")
    result = {"preset": args.preset, "greedy": p_greedy, "load_average": os.getloadavg(),
              "command": fc.command("learning_curves.py", argv),
              "wall_s": time.time() - t0, **{name: record(r) for name, r in runs_.items()}}
    fc.write_results(out_dir / f"learning_{args.preset}.json", result)
    for name in ("default", "paper"):
        r = result[name]
        print(f"{args.preset} {name:8s}: last {[round(x, 3) for x in r['last']]}, "
              f"best {[round(x, 3) for x in r['best']]}; greedy {p_greedy:.3f}")
    print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

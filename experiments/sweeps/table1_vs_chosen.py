"""Table 1's PPO settings against the chosen ones (a sweep's best.json), everything else equal:
both settings trained as ONE vmapped run (2 settings x S seeds, the same seed keys for both), then
the mean and standard error over seeds of the final argmax policy's predicted detection
probability, its Monte Carlo check, and the best evaluated policy's figure.

    python experiments/sweeps/table1_vs_chosen.py             # --chosen experiments/sweeps/learning_defaults/best.json
    python experiments/sweeps/table1_vs_chosen.py --num-updates 2 --seeds 2 \\
        --out /tmp/t1 --results /tmp/t1-results                # a smoke run

Default budget: the chosen file's scenario and sizes, 200 updates (the paper preset's default),
8 seeds per setting (2 x 8 x 200 x 7,680 = 25 M env-steps on the paper preset: hours on 2 CPU
cores). Writes the run into --out and results.md, results.json, curves.png into --results."""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
from pathlib import Path

import numpy as np

import _common
from oc_mappo_jax.training import runs
from oc_mappo_jax.agents.config import HPARAM_FIELDS, TrainConfig, default_config
from oc_mappo_jax.training.loop import train_run
from oc_mappo_jax.viz.tracks import pyplot

def _stats(values) -> dict:
    v = np.asarray(values, np.float64)
    se = float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else float("nan")
    return {"mean": float(v.mean()), "stderr": se, "values": v.tolist()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--chosen", default=str(_common.HERE / "learning_defaults" / "best.json"),
                    help="a sweep's best.json (or a run's config.json) with the chosen settings (default: %(default)s)")
    ap.add_argument("--num-updates", type=int, default=200, help="PPO updates (default: %(default)s)")
    ap.add_argument("--seeds", type=int, default=8, help="seeds per setting (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="PRNG seed (default: %(default)s)")
    ap.add_argument("--out", default="runs/sweeps/table1_vs_chosen", help="run directory (default: %(default)s)")
    ap.add_argument("--results", default=str(_common.HERE / "table1_vs_chosen"),
                    help="where results.md, results.json, curves.png go (default: %(default)s)")
    ap.add_argument("--baseline", choices=("table1", "defaults"), default="table1",
                    help="compare the chosen settings with Table 1's or with TrainConfig's defaults "
                         "(default: %(default)s)")
    ap.add_argument("--preset", default=None,
                    help="train the chosen settings on this preset's scenario and sizes instead of the file's "
                         "(to check a setting chosen on one preset on another)")
    ap.add_argument("--resume", action="store_true", help="continue a killed run in --out")
    args = ap.parse_args(argv)
    chosen_file = runs.read_json(args.chosen)
    chosen = TrainConfig.from_dict(chosen_file["train"])
    if args.preset:
        chosen = default_config(args.preset, **{f: getattr(chosen, f) for f in HPARAM_FIELDS})
    chosen = dataclasses.replace(chosen, num_updates=args.num_updates, num_seeds=args.seeds)
    baseline = dict(_common.TABLE1) if args.baseline == "table1" else {f: getattr(TrainConfig(), f)
                                                                       for f in HPARAM_FIELDS}
    names = ("Table 1" if args.baseline == "table1" else "defaults", "chosen")
    settings = [baseline, {f: getattr(chosen, f) for f in HPARAM_FIELDS}]
    if args.resume:
        summary = train_run(None, args.out, resume=True)
    else:
        summary = train_run(chosen, args.out, seed=args.seed, hparams=settings)
    records = runs.MetricsLog(Path(args.out) / "metrics.jsonl").read()
    rows, s_n = [], args.seeds
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2), constrained_layout=True)
    for k, (name, hp) in enumerate(zip(names, settings)):
        per = summary["per_seed"][k * s_n:(k + 1) * s_n]
        rows.append({"setting": name, "hparams": hp,
                     "predicted": _stats([p["detection_prob_predicted"] for p in per]),
                     "monte_carlo": _stats([p["detection_prob_monte_carlo"] for p in per]),
                     "best_predicted": _stats([p["best"]["detection_prob_predicted"] for p in per])})
        ev = [(r["update"] + 1, np.asarray(r["eval_detection_prob_predicted"][k * s_n:(k + 1) * s_n]))
              for r in records if "eval_detection_prob_predicted" in r]
        x = [u for u, _ in ev]
        m = np.asarray([v.mean() for _, v in ev])
        se = np.asarray([v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else 0.0 for _, v in ev])
        ax.plot(x, m, "-o", ms=3, label=f"{name}: {rows[-1]['predicted']['mean']:.3f}")
        ax.fill_between(x, m - se, m + se, alpha=0.25)
    ax.set_xlabel("update")
    ax.set_ylabel("evaluated argmax P (mean +- stderr over seeds)")
    ax.set_title(f"{names[0]} vs chosen settings, {chosen.preset} preset, {s_n} seeds")
    ax.legend()
    results = Path(args.results)
    results.mkdir(parents=True, exist_ok=True)
    fig.savefig(results / "curves.png", dpi=100)
    plt.close(fig)
    diff = rows[1]["predicted"]["mean"] - rows[0]["predicted"]["mean"]
    diff_se = float(np.hypot(rows[0]["predicted"]["stderr"], rows[1]["predicted"]["stderr"]))
    lines = [f"# {names[0]} vs chosen settings ({chosen.preset} preset, {args.num_updates} updates, {s_n} seeds each, "
             "one vmapped run)", "",
             "| setting | predicted P (last) | Monte Carlo P | predicted P (best checkpoint) | "
             + " | ".join(HPARAM_FIELDS) + " |", "|---" * (4 + len(HPARAM_FIELDS)) + "|"]
    for r in rows:
        lines.append(f"| {r['setting']} | " + " | ".join(
            f"{r[k]['mean']:.4f} +- {r[k]['stderr']:.4f}" for k in ("predicted", "monte_carlo", "best_predicted"))
            + " | " + " | ".join(f"{r['hparams'][f]:.4g}" for f in HPARAM_FIELDS) + " |")
    lines += ["", f"chosen - {names[0]}: {diff:+.4f} +- {diff_se:.4f} (stderr; the same seed keys for both settings)",
              "", "command: python experiments/sweeps/table1_vs_chosen.py "
              f"--chosen {_common.repo_relative(args.chosen)} "
              f"--num-updates {args.num_updates} --seeds {s_n} --seed {args.seed} --baseline {args.baseline}"
              + (f" --preset {args.preset}" if args.preset else "") + f"; wall {summary['wall_s']:.0f} s"]
    (results / "results.md").write_text("\n".join(lines) + "\n")
    _common.write_results(results / "results.json", {"rows": rows, "difference": diff, "difference_stderr": diff_se,
                                                     "wall_s": summary["wall_s"]})
    shutil.copy2(args.chosen, results / "chosen.json")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The study that chooses the learning defaults: Optuna (TPE) over the default search space, the
continuous PPO settings (actor and critic lr, ent_coef, clip_eps, gae_lambda, gamma, vf_coef,
max_grad_norm; ranges in `oc-mappo sweep --help`), on one preset, each trial on S seeds. Its first
trial is the current defaults (`--enqueue-base`), so the best is judged against them on the same
seeds.

    python experiments/sweeps/learning_defaults.py                       # the default budget below
    python experiments/sweeps/learning_defaults.py --preset quick --trials 2 --batch 2 --num-updates 2 \\
        --seeds 1 --out /tmp/ld --results /tmp/ld-results               # a smoke run (about a minute)

Default budget: quick preset (the README main job, whose budget is the tightest), 12 trials in
batches of 6, 60 updates (the preset's), 2 seeds per trial (12 x 2 x 60 x 3,072 = 4.4 M env-steps:
56 minutes measured on 2 CPU cores shared with three other jobs; about 20 idle, from the main job's
42 s of training per seed). `--preset paper --num-updates 70` asks the same of the paper
preset (3.5x the cost). Several machines: give each the same command with --storage URL (docs/sweeps.md).
Objective: the mean over seeds of the final argmax policy's predicted detection
probability. Writes the sweep into --out, copies its small files to --results with proposal.md:
the best setting beside the defaults and Table 1's, for agents/config.py."""

from __future__ import annotations

import json
import sys

import _common
from oc_mappo_jax.training import runs
from oc_mappo_jax.agents.config import TrainConfig


def main(argv=None) -> int:
    args = _common.parser(__doc__, "learning_defaults", preset="quick", trials=12, batch=6, num_updates=60,
                          seeds=2).parse_args(argv)
    _common.run(_common.sweep_argv(args, "--enqueue-base"))
    best = runs.read_json(f"{args.out}/best.json")
    trials = [json.loads(line) for line in open(f"{args.out}/trials.jsonl")]
    base = next(t for t in trials if t["number"] == 0)  # the enqueued defaults
    lines = [f"# Learning defaults: the best of {args.trials} trials ({args.preset} preset, {args.num_updates} "
             f"updates, {args.seeds} seeds each)", "",
             f"objective of the best trial (#{best['sweep']['trial']}): {best['sweep']['value']:.4f}", "",
             f"objective of the defaults (trial 0): {base['value']:.4f}", "",
             "| setting | Table 1 | defaults (trial 0) | best trial |", "|---|---|---|---|"]
    for name, t1 in _common.TABLE1.items():
        now = base["params"].get(name, getattr(TrainConfig(), name))
        lines.append(f"| {name} | {t1:g} | {now:.4g} | {best['train'][name]:.4g} |")
    lines += ["", f"Rerun it alone: `oc-mappo train --config {args.results}/best.json --out RUN`; compare it with "
              "Table 1 on more seeds: `python experiments/sweeps/table1_vs_chosen.py --chosen "
              f"{args.results}/best.json`."]
    results = _common.keep(args.out, args.results)
    (results / "proposal.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())

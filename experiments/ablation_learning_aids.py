"""What each learning aid beyond the paper is worth: the defaults with one aid switched off at a time,
and with all of them off (`--paper-settings`), on S seeds each, against greedy on the same scenario.

The aids (agents/config.py; docs/learning.md): gradient clipping (max_grad_norm 0.5), the KL guard
(target_kl 0.02), the actor's egocentric crop (ego_radius 5) and the critic's per-UAV planes
(critic_input per_uav). The two optimiser aids are traced settings, so the defaults and their three
variants (either off, both off: Table 1's optimiser with our network) train as one run of 4 settings
x S seeds (members are mapped, so each equals its solo run bit for bit); each network aid changes
shapes and is a run of its own.

    python experiments/ablation_learning_aids.py                  # quick, 3 seeds: ~17 min on 2 idle cores
    python experiments/ablation_learning_aids.py --preset paper   # ~3.5x that
    python experiments/ablation_learning_aids.py --updates 2 --seeds 1 --work /tmp/ab --out-dir /tmp/ab-out
                                                                  # a smoke run

Training runs go to --work (default experiments/runs/ablation, git-ignored) and are reused when
their settings are the same (experiments/fig_common.py's run cache).

Writes ablation_<preset>.json (every member's last and best argmax P, greedy's P, configs, seeds,
the command) and ablation_<preset>.png (per-seed dots, mean bar, greedy line) into --out-dir.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import fig_common as fc

# name -> `oc-mappo train` flags of a run of its own (a static setting), or None: a setting of the batched run
VARIANTS = {
    "defaults": None,
    "no gradient clipping": None,
    "no KL guard": None,
    "neither (Table 1's optimiser)": None,
    "no egocentric crop": ["--ego-radius", "0"],
    "summed critic planes": ["--critic-input", "global"],
    "--paper-settings (all off)": ["--paper-settings"],
}
BATCHED = {"defaults": {}, "no gradient clipping": {"max_grad_norm": 0.0}, "no KL guard": {"target_kl": 0.0},
           "neither (Table 1's optimiser)": {"max_grad_norm": 0.0, "target_kl": 0.0}}


def train(preset: str, seeds: int, updates: int | None, work: Path) -> dict[str, list[dict]]:
    """-> variant name -> its members' summary entries (per seed)."""
    from oc_mappo_jax.agents.config import default_config
    from oc_mappo_jax.training.loop import train_run

    base = ["train", "--preset", preset, "--num-seeds", str(seeds),
            *(["--num-updates", str(updates)] if updates else [])]

    def batched(out: Path) -> None:  # the settings of one run: made in this process (`train` has no flag for them)
        over = dict(num_seeds=seeds, **({"num_updates": updates} if updates else {}))
        train_run(default_config(preset, **over), out, seed=0, hparams=list(BATCHED.values()))

    def dir_name(name: str) -> str:
        return name.replace(" ", "_").replace("(", "").replace(")", "").lstrip("-")

    run = fc.cached(work, "optimiser_aids", [*base, "--settings", json.dumps(BATCHED)], make=batched)
    members = fc.summary(run)["per_seed"]
    result = {name: [m for m in members if m["setting"] == k] for k, name in enumerate(BATCHED)}
    for name, flags in VARIANTS.items():
        if name not in BATCHED:
            result[name] = fc.summary(fc.cached(work, dir_name(name), [*base, *flags]))["per_seed"]
    return result, run


def plot(table: dict, p_greedy: float, title: str, png: Path) -> None:
    import numpy as np

    plt = fc.pyplot()
    names = list(table)
    fig, ax = plt.subplots(figsize=(8, 0.55 * len(names) + 1.5))
    for i, name in enumerate(names):
        last = np.array(table[name]["last"])
        ax.barh(i, last.mean(), color="#9ecae1", height=0.6)
        ax.plot(last, np.full(len(last), i), "o", color="#08519c", ms=4, label="seed, last" if i == 0 else None)
        ax.plot(table[name]["best"], np.full(len(last), i), "|", color="#d95f02", ms=10,
                label="seed, best checkpoint" if i == 0 else None)
    ax.axvline(p_greedy, color="k", ls="--", lw=1, label=f"greedy 3-step lookahead ({p_greedy:.3f})")
    ax.set_yticks(range(len(names)), names)
    ax.invert_yaxis()
    lo = min(min(t["last"]) for t in table.values())
    ax.set_xlim(max(0.0, min(lo, p_greedy) - 0.05), 1.0)
    ax.set_xlabel("detection probability, argmax policy (predicted)")
    ax.set_title(title)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="quick", help="scenario preset (default: %(default)s)")
    ap.add_argument("--seeds", type=int, default=3, help="seeds per variant (default: %(default)s)")
    ap.add_argument("--updates", type=int, default=None, help="updates (default: the preset's)")
    fc.add_work(ap, fc.HERE / "runs" / "ablation")
    ap.add_argument("--out-dir", default=str(fc.RESULTS), help="figure and JSON (default: experiments/results)")
    args = ap.parse_args(argv)
    fc.check_paths(args, args.out_dir)
    if args.seeds < 1 or (args.updates is not None and args.updates < 1):
        ap.error("--seeds and --updates must be positive")
    if args.seeds < 3:
        print("note: fewer than 3 seeds is an anecdote, not a learning figure", file=sys.stderr)
    work = Path(args.work) / args.preset
    t0 = time.time()
    members, run = train(args.preset, args.seeds, args.updates, work)
    p_greedy = fc.yardsticks(work, run)["greedy"]

    import numpy as np

    table = {name: {"last": [m["detection_prob_predicted"] for m in ms],
                    "best": [m["best"]["detection_prob_predicted"] for m in ms],
                    "separation_violations": [m["separation_violations"] for m in ms]}
             for name, ms in members.items()}
    for t in table.values():
        t["mean_last"], t["min_last"], t["max_last"] = (float(np.mean(t["last"])), min(t["last"]), max(t["last"]))
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    png = out_dir / f"ablation_{args.preset}.png"
    plot(table, p_greedy, f"{args.preset}: one learning aid off at a time, {args.seeds} seeds", png)
    result = {"preset": args.preset, "seeds": args.seeds, "seed": 0, "greedy": p_greedy, "variants": VARIANTS,
              "batched_settings": BATCHED, "table": table, "load_average": os.getloadavg(),
              "configs": {d.name: fc.config(d) for d in sorted(work.iterdir())
                          if (d / "config.json").is_file()},
              "command": fc.command("ablation_learning_aids.py", argv), "wall_s": time.time() - t0}
    fc.write_results(out_dir / f"ablation_{args.preset}.json", result)
    print(f"| {args.preset}, {args.seeds} seeds | mean last P | min | max | mean best P |")
    print("|---|---|---|---|---|")
    for name, t in table.items():
        print(f"| {name} | {t['mean_last']:.3f} | {t['min_last']:.3f} | {t['max_last']:.3f} | "
              f"{np.mean(t['best']):.3f} |")
    print(f"| greedy 3-step lookahead | {p_greedy:.3f} | | | |")
    print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

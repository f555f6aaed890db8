"""Fig. 6: OC-MAPPO (the optimal-control reward) against MAPPO with the sparse reward (1 on the
step the hidden target is found), detection probability against training update.

Both learners train S seeds as one vmapped run each (`oc-mappo train --num-seeds S`, the second with
`--reward-mode sparse`); the greedy 3-step lookahead planner and the beam search (the best-known
plan) on the same scenario are the yardsticks.
Left: predicted P of the argmax policy (the evaluation every block of updates), seed mean and
min-max band. Right: the sparse learner judged by its own reward: the share of its training
episodes that found the target, and its mean episode return, so one sees it learning slowly rather
than being broken.

    python experiments/fig06_oc_vs_sparse.py                 # quick preset, 3 seeds, 30 updates
    python experiments/fig06_oc_vs_sparse.py --scale paper-cpu  # paper preset, 3 seeds, 70 updates
    python experiments/fig06_oc_vs_sparse.py --scale paper      # paper preset, 30 seeds, 70 updates
"""

from __future__ import annotations

import sys

import numpy as np

import fig_common as fc

FIGURE = "fig06_oc_vs_sparse"
SCALES = {"default": dict(preset="quick", seeds=3, updates=30, log_every=3, extra=[]),
          "paper-cpu": dict(preset="paper", seeds=3, updates=70, log_every=5, extra=[],
                            expect="about 20 min on 2 idle CPU cores (2 runs of 3 seeds x 70 updates, 0.54 M "
                                   "env-steps each)"),
          "paper": dict(preset="paper", seeds=30, updates=70, log_every=5, extra=[]),
          "smoke": dict(preset="quick", seeds=1, updates=2, log_every=1, extra=fc.SMOKE_TRAIN)}


def oc_agent(work, scale: str, seeds: int | None = None, updates: int | None = None):
    """OC-MAPPO trained on the scale's fixed scenario (the specialist of Figs. 10 and 11-12), trained
    here if not there yet."""
    sc = SCALES[scale]
    seeds, updates = seeds or sc["seeds"], updates or sc["updates"]
    return fc.train(work, f"fig06/{sc['preset']}_oc", sc["preset"], seeds, updates, fc.train_flags(sc, updates))


def main(argv=None) -> int:
    ap = fc.parser(__doc__, "about 8 min on 2 shared CPU cores (2 runs of 3 seeds x 30 updates on quick)", SCALES)
    args, sc, t0 = fc.parse(ap, argv, SCALES)
    seeds, updates = fc.budget(args, sc)
    log = fc.train_flags(sc, updates)
    oc_run = oc_agent(args.work, args.scale, seeds, updates)
    sp_run = fc.train(args.work, f"fig06/{sc['preset']}_sparse", sc["preset"], seeds, updates,
                      [*log, "--reward-mode", "sparse"])
    y = fc.yardsticks(args.work, oc_run)

    curves = {name: fc.curve(run) for name, run in (("oc", oc_run), ("sparse", sp_run))}
    own = {m: fc.curve(sp_run, m) for m in ("detection_rate_sampled", "episode_return")}
    oc_own = fc.curve(oc_run, "detection_prob_predicted")

    plt = fc.pyplot()
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    for name, label, color in (("oc", "OC reward (OC-MAPPO)", "C0"), ("sparse", "sparse reward", "C1")):
        c = curves[name]
        fc.band(a, c["update"], c["values"], label, color=color)
    fc.draw_yardsticks(a, y)
    a.set_xlabel("update")
    a.set_ylabel("predicted detection probability (argmax policy)")
    a.set_title(f"Fig. 6 ({sc['preset']}): OC vs sparse reward")
    a.legend(fontsize=8)
    fc.band(b, own["detection_rate_sampled"]["update"], own["detection_rate_sampled"]["values"],
            "sparse: share of training episodes that found the target", color="C1")
    fc.band(b, oc_own["update"], oc_own["values"], "OC: predicted P of its training episodes", ls=":", color="C0")
    b.set_xlabel("update")
    b.set_ylabel("detection rate (sampled policy)")
    b.set_title("each learner by its own training signal")
    b.legend(fontsize=8)

    final = {n: np.asarray(c["values"][-1]) for n, c in curves.items()}
    first = {n: np.asarray(c["values"][0]) for n, c in curves.items()}
    gap = float(final["oc"].mean() - final["sparse"].mean())
    sp_rate = np.asarray(own["detection_rate_sampled"]["values"])
    data = {
        "scale": args.scale, "preset": sc["preset"], "seeds": list(range(seeds)), "updates": updates,
        "runs": {"oc": str(oc_run), "sparse": str(sp_run)},
        "configs": {"oc": fc.config(oc_run), "sparse": fc.config(sp_run)},
        "greedy": y["greedy"], "yardsticks": y, "curves": curves, "sparse_own_reward": own, "oc_own": oc_own,
        "final": {n: v.tolist() for n, v in final.items()},
        "first": {n: v.tolist() for n, v in first.items()},
        "sparse_rate_first_last": [float(sp_rate[0].mean()), float(sp_rate[-1].mean())],
        "claims": [
            fc.claim("OC reward learns faster and ends higher than the sparse reward (Fig. 6)",
                     "OC curve well above the sparse one at every iteration",
                     f"final P {final['oc'].mean():.3f} (range {final['oc'].min():.3f}-{final['oc'].max():.3f}) vs "
                     f"sparse {final['sparse'].mean():.3f} ({final['sparse'].min():.3f}-{final['sparse'].max():.3f}) "
                     f"after {updates} updates, {seeds} seeds",
                     bool(final["oc"].min() > final["sparse"].max()), f"gap {gap:+.3f}"),
            fc.claim("the sparse learner still learns by its own reward",
                     "(not claimed; issue 8)",
                     f"share of training episodes finding the target {sp_rate[0].mean():.3f} -> "
                     f"{sp_rate[-1].mean():.3f}", bool(sp_rate[-1].mean() > sp_rate[0].mean()), ""),
            fc.claim("OC-MAPPO against the planners on the same scenario", "(no planner in the paper)",
                     f"final {fc.spread(final['oc'])} vs {fc.against(final['oc'].mean(), y)}", None,
                     f"{final['oc'].mean() - y['best_known']:+.3f} from the best-known plan"),
        ],
    }
    fc.write(args.out_dir, FIGURE, fig, data, t0, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

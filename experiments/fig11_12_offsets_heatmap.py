"""Figs. 11-12, the paper's headline: detection probability when the target starts away from the
training start, for OC-MAPPO trained on the varying-start distribution against the genetic
algorithm, with the greedy planner and a re-planned GA beside them.

A grid of target-start offsets (dr, dc), each within +-R cells (R >= 8) of the nominal start,
offsets that leave the grid skipped. On every scenario of the grid, Monte Carlo detection
probability with W target walks per plan (1100 walks: +-3 % at 95 % for any P):
- OC-MAPPO trained on `various` (the better of Fig. 9's two runs, member 0, last checkpoint; the
  other members' means over the grid are in the JSON), argmax policy, closed loop;
- the GA planned once for the unshifted scenario and flown unchanged (the paper's comparison; the
  plan is the re-planned GA's for offset (0, 0));
- the greedy 3-step lookahead planner, closed loop;
- the GA re-planned for each scenario: an offline upper bound that knows the true start;
- the lawnmower sweep, closed loop (a classic planner, beyond the paper);
- the beam search over joint actions per scenario (width 64): the best-known plan, the yardstick;
- OC-MAPPO's policy with a lookahead of K steps over its critic at every decision (K=5, 3
  candidates), closed loop.
Heatmaps per method, and the mean gain of OC-MAPPO over the GA planned once, relative (the paper's
+26.97 %) and in points.

    python experiments/fig11_12_offsets_heatmap.py                # quick, offsets +-8 step 2
    python experiments/fig11_12_offsets_heatmap.py --scale paper  # various preset, +-8 step 1
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

import fig_common as fc
from fig09_envs_various import various_agent

FIGURE = "fig11_12_offsets_heatmap"
PAPER_GAIN = 26.97  # %, paper Sec. 6.4
LOOKAHEAD = ["--lookahead", "5", "--candidates", "3"]
SCALES = {"default": dict(radius=8, step=2, walks=1100, ga=[], flags=[], beam=64, lookahead=LOOKAHEAD),
          "paper": dict(radius=8, step=1, walks=1100, ga=[], flags=[], beam=64, lookahead=LOOKAHEAD),
          "smoke": dict(radius=8, step=8, walks=100, flags=fc.SMOKE_ENV, beam=8,
                        lookahead=["--lookahead", "1", "--candidates", "2"],
                        ga=["--iterations", "3", "--population", "8", "--parents", "4", "--elites", "2"])}
METHODS = ("mappo", "lookahead", "ga_once", "greedy", "ga_replanned", "beam", "lawnmower")
TITLES = {"mappo": "OC-MAPPO (trained on various)", "lookahead": "OC-MAPPO + lookahead over its critic",
          "ga_once": "GA planned once (unshifted)",
          "greedy": "greedy lookahead (closed loop)", "ga_replanned": "GA re-planned per scenario (upper bound)",
          "beam": "beam search per scenario (best-known plan)", "lawnmower": "lawnmower (closed loop)"}


def offsets(base, radius: int, step: int):
    """-> (axis of offsets, [(dr, dc, row, col)] of the offsets whose start lies on the grid)."""
    ax = list(range(-radius, radius + 1, step))
    r0, c0 = base.target_start
    cells = [(dr, dc, r0 + dr, c0 + dc) for dr in ax for dc in ax
             if 0 <= r0 + dr < base.height and 0 <= c0 + dc < base.width]
    return ax, cells


def mc_of(d) -> np.ndarray:
    return np.array([json.loads(x)["detection_prob_monte_carlo"] for x in (d / "plans.jsonl").read_text().splitlines()])


def main(argv=None) -> int:
    ap = fc.parser(__doc__, "about 6 min on 2 shared CPU cores once Fig. 9's agent is there (else + its training)",
                   SCALES)
    ap.add_argument("--radius", type=int, default=None, help="largest offset in cells, >= 8 (default 8)")
    args = ap.parse_args(argv)
    t0 = time.time()
    sc = dict(SCALES[args.scale])
    if args.radius is not None:
        if args.radius < 1:
            raise SystemExit(f"--radius: must be >= 1, got {args.radius}")
        sc["radius"] = args.radius
    if sc["radius"] % sc["step"]:
        raise SystemExit(f"--radius: must be a multiple of the grid step {sc['step']}, got {sc['radius']}")
    run, spread = various_agent(args.work, args.scale)
    cfg = fc.config(run)["train"]
    from oc_mappo_jax.env import EnvParams

    base = EnvParams.from_dict(cfg["env"])
    preset = cfg["preset"]
    axis, cells = offsets(base, sc["radius"], sc["step"])
    work = fc.Path(args.work) / "fig11_12"
    work.mkdir(parents=True, exist_ok=True)
    scen_file = work / f"scenarios_{args.scale}.json"
    scen_file.write_text(json.dumps([{"target_start": [r, c]} for _, _, r, c in cells]))
    n, walks = len(cells), str(sc["walks"])
    common = ["--scenarios", str(scen_file), "--num-walks", walks]
    dirs = {
        "mappo": fc.cached(args.work, f"fig11_12/{args.scale}_mappo", ["eval", "--run", str(run), *common]),
        "lookahead": fc.cached(args.work, f"fig11_12/{args.scale}_lookahead",
                               ["eval", "--run", str(run), *sc["lookahead"], *common]),
        "beam": fc.cached(args.work, f"fig11_12/{args.scale}_beam",
                          ["eval", "--policy", "beam", "--beam-width", str(sc["beam"]), "--preset", preset,
                           *sc["flags"], *common]),
        "greedy": fc.cached(args.work, f"fig11_12/{args.scale}_greedy",
                            ["eval", "--policy", "greedy", "--preset", preset, *sc["flags"], *common]),
        "lawnmower": fc.cached(args.work, f"fig11_12/{args.scale}_lawnmower",
                               ["eval", "--policy", "lawnmower", "--preset", preset, *sc["flags"], *common]),
        "ga_replanned": fc.cached(args.work, f"fig11_12/{args.scale}_ga_replanned",
                                  ["ga", "--preset", preset, *sc["flags"], *sc["ga"], *common]),
    }
    p = {m: mc_of(d) for m, d in dirs.items()}
    # the GA planned once: its search for the unshifted start (offset (0, 0) of the grid), flown everywhere
    p["ga_once"] = ga_once_scores(dirs["ga_replanned"], cells.index(next(c for c in cells if c[:2] == (0, 0))),
                                  base, scen_file, sc["walks"])

    grid = {m: np.full((len(axis), len(axis)), np.nan) for m in METHODS}
    for i, (dr, dc, _, _) in enumerate(cells):
        for m in METHODS:
            grid[m][axis.index(dr), axis.index(dc)] = p[m][i]
    plt = fc.pyplot()
    fig, axes = plt.subplots(1, len(METHODS), figsize=(4 * len(METHODS), 4), constrained_layout=True)
    ext = [axis[0] - sc["step"] / 2, axis[-1] + sc["step"] / 2] * 2
    for ax, m in zip(axes, METHODS):
        im = ax.imshow(grid[m], origin="lower", extent=ext, vmin=0, vmax=1, cmap="viridis")
        ax.set_title(f"{TITLES[m]}\nmean {np.mean(p[m]):.3f}", fontsize=9)
        ax.set_xlabel("column offset of the target start")
        ax.add_patch(plt.Rectangle((-spread - 0.5, -spread - 0.5), 2 * spread + 1, 2 * spread + 1, fill=False,
                                   ec="w", ls="--", lw=1))
    axes[0].set_ylabel("row offset")
    fig.colorbar(im, ax=axes, shrink=0.8, label=f"Monte Carlo P ({walks} walks)")

    gain_rel = float(100 * np.mean((p["mappo"] - p["ga_once"]) / np.maximum(p["ga_once"], 1e-9)))
    gain_of_means = float(100 * (np.mean(p["mappo"]) / max(np.mean(p["ga_once"]), 1e-9) - 1))
    gain_pts = float(np.mean(p["mappo"] - p["ga_once"]))
    members = fc.summary(dirs["mappo"])["per_seed"]
    member_means = [m["detection_prob_monte_carlo"] for m in members]
    means = {m: float(np.mean(v)) for m, v in p.items()}
    breaches = {m: fc.summary(d)["separation_violations"] for m, d in dirs.items()}
    data = {
        "scale": args.scale, "agent": str(run), "agent_config": fc.config(run), "training_spread": spread,
        "offsets": axis, "cells": cells, "walks": sc["walks"], "runs": {m: str(d) for m, d in dirs.items()},
        "per_scenario": {m: v.tolist() for m, v in p.items()}, "mean": means, "breaches_per_episode": breaches,
        "vs_best_known": {m: float(np.mean(v - p["beam"])) for m, v in p.items()},
        "mappo_members_mean": member_means,
        "gain_over_ga_once_pct": gain_rel, "gain_of_means_pct": gain_of_means, "gain_over_ga_once_points": gain_pts,
        "claims": [
            fc.claim("OC-MAPPO beats the GA planned once when the target start deviates (Figs. 11-12)",
                     f"+{PAPER_GAIN} % success rate",
                     f"{gain_rel:+.1f} % (mean of per-scenario ratios; ratio of means {gain_of_means:+.1f} %, "
                     f"{gain_pts:+.3f} points) over {n} starts within +-{sc['radius']}",
                     bool(gain_rel > 0), f"{gain_rel - PAPER_GAIN:+.1f} points of % from the paper's figure"),
            fc.claim("OC-MAPPO against the greedy planner on the same starts", "(no greedy in the paper)",
                     f"{means['mappo']:.3f} vs greedy {means['greedy']:.3f}", None,
                     f"{means['mappo'] - means['greedy']:+.3f}"),
            fc.claim("OC-MAPPO against the GA re-planned for each start (offline upper bound)", "(not in the paper)",
                     f"{means['mappo']:.3f} vs {means['ga_replanned']:.3f}", None,
                     f"{means['mappo'] - means['ga_replanned']:+.3f}"),
            fc.claim("OC-MAPPO, and with its lookahead, against the best-known plan (beam search per start)",
                     "(not in the paper)",
                     f"{means['mappo']:.3f} and {means['lookahead']:.3f} vs beam {means['beam']:.3f}; "
                     f"breaches per episode {breaches['mappo']:.2f}, {breaches['lookahead']:.2f} and "
                     f"{breaches['beam']:.2f}", None,
                     f"{means['mappo'] - means['beam']:+.3f} and {means['lookahead'] - means['beam']:+.3f}"),
        ],
    }
    fc.write(args.out_dir, FIGURE, fig, data, t0, argv)
    print("mean P: " + ", ".join(f"{m} {v:.3f}" for m, v in means.items())
          + f"; gain over GA once {gain_rel:+.1f} % (paper +{PAPER_GAIN} %)")
    return 0


def ga_once_scores(ga_dir, i0: int, base, scen_file, walks: int) -> np.ndarray:
    """Monte Carlo P of the GA's plan for scenario i0 (the unshifted start) flown unchanged on every
    scenario of the file."""
    import jax
    import jax.numpy as jnp

    from oc_mappo_jax.evaluate import load_scenarios, score_plans

    line = json.loads((ga_dir / "plans.jsonl").read_text().splitlines()[i0])
    if tuple(line["scenario"]["target_start"]) != tuple(base.target_start):
        raise SystemExit(f"{ga_dir}: plan {i0} is not the unshifted scenario's")
    plan = jnp.asarray(line["actions"], jnp.int32)
    scen = load_scenarios(scen_file, base)
    ev = score_plans(scen, jnp.broadcast_to(plan, (len(scen), *plan.shape)), jax.random.PRNGKey(7), walks)
    return np.asarray(ev.monte_carlo)


if __name__ == "__main__":
    sys.exit(main())

"""Beyond the paper: what the choices the paper fixes are worth, each judged by Monte Carlo (the
target's true motion, not the learner's own map) against the planners on the same scenario.

- ratio: the paper's `joint` PPO ratio (Eq. 14, one ratio for the team's joint action) against
  standard MAPPO's `per_agent` ratios;
- Bayes model used for training: `exact` (the posterior of one target) against the paper's Eq. 2
  (`--bayes paper`, every scanned cell updated on its own, the map never renormalised). A learner
  trained on the paper's map is scored by Monte Carlo, since its own predicted P under-counts;
- team size: 2 (the quick preset), 3 and 5 UAVs on the same 16x16 grid and horizon, each against
  greedy, the lawnmower sweep and the GA (Table 3's budget, 3 seeds) for that team.

Every learner trains S seeds as one vmapped run (`oc-mappo train --num-seeds S`); the default
variant's run is Fig. 6's OC-MAPPO run, reused when the command is the same.

    python experiments/fig_beyond_paper.py                  # quick preset, 3 seeds, 30 updates per variant
    python experiments/fig_beyond_paper.py --scale paper    # paper preset, 10 seeds, 70 updates
"""

from __future__ import annotations

import sys

import numpy as np

import fig_common as fc
from oc_mappo_jax.env import get_preset

FIGURE = "fig_beyond_paper"
SCALES = {"default": dict(preset="quick", seeds=3, updates=30, log_every=3, extra=[], ga_seeds=3),
          "paper": dict(preset="paper", seeds=10, updates=70, log_every=5, extra=[], ga_seeds=3),
          "smoke": dict(preset="quick", seeds=1, updates=2, log_every=1, extra=fc.SMOKE_TRAIN, ga_seeds=1)}
# teams beyond the preset's own: start cells on the preset's corner, each pair >= 2 apart (Chebyshev)
TEAMS = {2: ("0,0;0,2", "1,1"), 3: ("0,0;0,2;2,0", "1,1,1"), 5: ("0,0;0,2;2,0;2,2;0,4", "1,1,1,1,1")}


def team_flags(u: int, own: int) -> list[str]:
    """Flags for a team of u UAVs on a preset whose own team has `own` (none for its own team)."""
    if u == own:
        return []
    starts, headings = TEAMS[u]
    return ["--num-uavs", str(u), "--uav-starts", starts, "--uav-headings", headings]


def mc(s: dict) -> tuple[list[float], list[float]]:
    """A run's or an eval's Monte Carlo P per seed (or the one plan) and its stderr."""
    rows = s.get("per_seed", [s])
    return [m["detection_prob_monte_carlo"] for m in rows], [m["stderr"] for m in rows]


def main(argv=None) -> int:
    ap = fc.parser(__doc__, "about 10 min on 2 idle CPU cores (4 new runs of 3 seeds x 30 updates on quick, "
                            "planners and 6 GA runs)", SCALES)
    args, sc, t0 = fc.parse(ap, argv, SCALES)
    seeds, updates = fc.budget(args, sc)
    preset, scen = sc["preset"], fc.scenario_flags(sc)
    log = fc.train_flags(sc, updates)
    own = get_preset(preset).env.num_uavs
    base = f"default (joint ratio, exact Bayes, {own} UAVs)"
    variants = {base: [], "per_agent ratio": ["--ratio", "per_agent"],
                "trained on the paper's Bayes (Eq. 2)": ["--bayes", "paper"],
                **{f"{u} UAVs": team_flags(u, own) for u in TEAMS if u != own}}
    team_of = {name: int(name.split()[0]) if name[0].isdigit() else own for name in variants}
    if args.scale == "smoke":  # CI: the default variant only (Fig. 6's run, reused): the others differ by flags
        variants = {base: []}
    runs, learned = {}, {}
    for name, flags in variants.items():
        tag = name.split(" ")[0].replace("(", "").replace("'", "")
        run = fc.train(args.work, f"fig06/{preset}_oc" if not flags else f"beyond/{preset}_{tag}_{len(flags)}",
                       preset, seeds, updates, [*log, *flags])
        runs[name] = str(run)
        learned[name] = dict(zip(("mc", "stderr"), mc(fc.summary(run))))
        learned[name]["predicted"] = [m["detection_prob_predicted"] for m in fc.summary(run)["per_seed"]]

    teams = sorted({team_of[name] for name in variants})
    smoke = args.scale == "smoke"  # CI: greedy only (reused from Fig. 6), no GA or lawnmower (each is a compile)
    planners = {}
    for u in teams:
        flags = ["--preset", preset, *scen, *team_flags(u, own)]
        row = {}
        for pol in ("greedy",) if smoke else ("greedy", "lawnmower"):
            row[pol] = mc(fc.summary(fc.cached(args.work, f"beyond/{preset}_{u}uav_{pol}",
                                               ["eval", "--policy", pol, *flags])))[0][0]
        row["ga"] = [] if smoke else [  # (the GA's path is in Fig. 11-12's smoke run)
            mc(fc.summary(fc.cached(args.work, f"beyond/{preset}_{u}uav_ga{s}",
                                    ["ga", *flags, "--seed", str(s)])))[0][0]
            for s in range(sc["ga_seeds"])]
        planners[u] = row

    plt = fc.pyplot()
    fig, ax = plt.subplots(figsize=(10, 4.5))
    names = list(learned)
    for i, name in enumerate(names):
        v = np.asarray(learned[name]["mc"])
        ax.bar(i, v.mean(), color="C0" if team_of[name] == own else "C2", alpha=0.8)
        ax.plot([i] * len(v), v, "k.", ms=6)
        u = team_of[name]
        ax.plot(i, planners[u]["greedy"], "_", color="C3", ms=30, mew=2.5, label="greedy" if i == 0 else None)
        if "lawnmower" in planners[u]:  # far below the rest: a number at the foot of the bar
            ax.annotate(f"lawnmower {planners[u]['lawnmower']:.3f}", (i, 0), xycoords=("data", "axes fraction"),
                        xytext=(0, 4), textcoords="offset points", ha="center", fontsize=8, color="k")
        if planners[u]["ga"]:
            ax.plot(i, np.median(planners[u]["ga"]), "x", color="C1", ms=10, mew=2,
                    label="GA (median of seeds)" if i == 0 else None)
    ax.set_xticks(range(len(names)), [n.replace(" (", "\n(") for n in names], fontsize=8)
    ax.set_ylabel("Monte Carlo detection probability")
    shown = ([x for v in learned.values() for x in v["mc"]]
             + [x for r in planners.values() for x in [r["greedy"], *r["ga"]]])
    ax.set_ylim(max(0.0, min(shown) - 0.04), min(1.0, max(shown) + 0.01))  # the bars differ by hundredths
    ax.set_title(f"Beyond the paper ({preset}, {seeds} seeds x {updates} updates each; dots: seeds)")
    ax.legend(fontsize=8, loc="upper left")

    def mean(name):
        return float(np.mean(learned[name]["mc"]))

    claims = []
    if "per_agent ratio" in learned:
        d = mean("per_agent ratio") - mean(base)
        claims.append(fc.claim("the joint PPO ratio (Eq. 14) against per-agent ratios", "joint ratio (no comparison)",
                               f"Monte Carlo P joint {mean(base):.3f} vs per_agent {mean('per_agent ratio'):.3f}",
                               None, f"{d:+.3f}"))
    if "trained on the paper's Bayes (Eq. 2)" in learned:
        k = "trained on the paper's Bayes (Eq. 2)"
        claims.append(fc.claim("training on the paper's Bayes update (Eq. 2) against the exact posterior",
                               "Eq. 2", f"Monte Carlo P exact {mean(base):.3f} vs paper {mean(k):.3f} "
                               f"(paper-trained predicts {np.mean(learned[k]['predicted']):.3f} for itself)",
                               None, f"{mean(k) - mean(base):+.3f}"))
    for u in teams:
        name = base if u == own else f"{u} UAVs"
        g = planners[u]
        others = [f"GA median {np.median(g['ga']):.3f} ({len(g['ga'])} seeds)"] if g["ga"] else []
        others += [f"lawnmower {g['lawnmower']:.3f}"] if "lawnmower" in g else []
        claims.append(fc.claim(f"OC-MAPPO with {u} UAVs against the planners", "(3 UAVs only; no planners)",
                               f"Monte Carlo P {mean(name):.3f} vs "
                               + ", ".join([f"greedy {g['greedy']:.3f}", *others]),
                               None, f"{mean(name) - g['greedy']:+.3f} vs greedy"))
    data = {"scale": args.scale, "preset": preset, "seeds": list(range(seeds)), "updates": updates,
            "runs": runs, "configs": {k: fc.config(v) for k, v in runs.items()}, "learned": learned,
            "planners": {str(u): v for u, v in planners.items()}, "claims": claims,
            "notes": "Judged by Monte Carlo with the run's evaluation walks. The paper-Bayes learner is trained and "
                     "evaluated on its own map, so its own predicted P is low (Fig. 7); its Monte Carlo figure is "
                     "what its plans find. 3 and 5 UAVs keep the preset's grid and horizon."}
    fc.write(args.out_dir, FIGURE, fig, data, t0, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Figs. 11-12, the paper's headline: detection probability when the target starts away from the
training start, for OC-MAPPO trained on the varying-start distribution against the genetic
algorithm, with the planners and the other learned policies beside them.

Scenarios: a grid of target-start offsets (dr, dc) within +-R cells (R >= 8) of the nominal start,
offsets that leave the grid skipped, at the scenario's own time since lost (the heatmaps); and,
where the scale gives times, the offsets of a coarser grid (step 8: the centre, the edges and the
corners of the square) at every time since lost in the list (the time panel). On every scenario,
the predicted P of the exact belief: the trajectory's true detection probability, no walk noise
(Fig. 7 shows Monte Carlo agreeing with it), so methods compare scenario by scenario.

Methods, each under its own run's or preset's separation rule, breaches per episode beside P:
- OC-MAPPO trained on `various` (the best of Fig. 9's learners on equal env-steps), every member, argmax, and with a
  lookahead of K steps over M candidates and its own critic (planners/lookahead.py);
- the specialist: OC-MAPPO trained on the fixed scenario (Fig. 6's run), every member;
- with --generalist RUN (default at paper-cpu and paper: pretrained/generalist): the generalist's
  members, argmax, with the same lookahead, and with the rollout to the end (every joint action
  rolled to the episode's end by the member's argmax, no critic);
- the GA planned once for the unshifted scenario and flown unchanged (the paper's comparison; the
  plan is the re-planned GA's for offset (0, 0));
- the greedy 3-step lookahead planner and the lawnmower sweep, closed loop;
- the GA re-planned for each scenario and the beam search per scenario (fig_common.BEAM_WIDTH, 64), offline plans
  that know the true start; the best-known plan is the best of greedy, the beam and the re-planned
  GA per scenario.
A learned method's P per scenario is its members' mean; its spread is the min-max of the members'
means. Heatmaps per method, the time panel, and the paper's +26.97 % claim set against each opponent.

    python experiments/fig11_12_offsets_heatmap.py                    # quick, offsets +-8 step 2
    python experiments/fig11_12_offsets_heatmap.py --scale paper-cpu  # paper, +-8 step 2, lost 0-10
    python experiments/fig11_12_offsets_heatmap.py --scale paper      # paper, +-8 step 1, lost 0-10
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

import fig_common as fc
from fig06_oc_vs_sparse import oc_agent
from fig09_envs_various import various_agent

FIGURE = "fig11_12_offsets_heatmap"
PAPER_GAIN = 26.97  # %, paper Sec. 6.4
GENERALIST = str(fc.ROOT / "pretrained" / "generalist")
TIMES = (0, 2, 4, 6, 8, 10)
SCALES = {"default": dict(radius=8, step=2, ga=[], flags=[], beam=fc.BEAM_WIDTH, lookahead=(5, 3), times=(),
                          generalist=[]),
          "paper-cpu": dict(radius=8, step=2, ga=[], flags=[], beam=fc.BEAM_WIDTH, lookahead=(8, 3), times=TIMES,
                            generalist=[GENERALIST],
                            expect="about 30 min on 2 idle CPU cores once Figs. 6 and 9's agents are there: "
                                   "the GA re-planned for 126 scenarios takes 20 (cached after), the generalist's "
                                   "rollout to the end about 3 per member"),
          "paper": dict(radius=8, step=1, ga=[], flags=[], beam=fc.BEAM_WIDTH, lookahead=(8, 3), times=TIMES,
                        generalist=[GENERALIST]),
          "smoke": dict(radius=8, step=8, flags=fc.SMOKE_ENV, beam=8, lookahead=(1, 2), times=(0, 4), generalist=[],
                        ga=["--iterations", "3", "--population", "8", "--parents", "4", "--elites", "2"])}
TIME_STEP = 8  # the time panel's offsets: every 8 cells of the +-R square
PLANNERS = ("ga_once", "greedy", "ga_replanned", "beam", "lawnmower")
TITLES = {"mappo": "OC-MAPPO (trained on various)", "lookahead": "OC-MAPPO + lookahead over its critic",
          "specialist": "OC-MAPPO (trained on the fixed scenario)", "generalist": "the generalist",
          "generalist_lookahead": "the generalist + lookahead",
          "generalist_rollout": "the generalist + rollout to the end", "ga_once": "GA planned once (unshifted)",
          "greedy": "greedy lookahead (closed loop)", "ga_replanned": "GA re-planned per scenario",
          "beam": "beam search per scenario", "lawnmower": "lawnmower (closed loop)",
          "best_known": "best-known plan (best of greedy, beam, GA re-planned)"}


def offsets(base, radius: int, step: int):
    """-> (axis of offsets, [(dr, dc, row, col)] of the offsets whose start lies on the grid)."""
    r0, c0 = base.target_start
    cells = [(r - r0, c - c0, r, c) for r, c in fc.square_starts(base, radius, step)]
    return list(range(-radius, radius + 1, step)), cells


def scenario_lists(base, sc: dict) -> tuple[list, list, list[dict]]:
    """-> (axis, heat cells [(dr, dc, row, col)], every scenario as overrides: the heat cells at the
    base's time since lost, then the time panel's starts at each other time of the scale)."""
    axis, heat = offsets(base, sc["radius"], sc["step"])
    entries = [{"target_start": [r, c]} for _, _, r, c in heat]
    if sc["times"]:
        _, starts = offsets(base, sc["radius"], TIME_STEP)
        entries += [{"target_start": [r, c], "time_since_lost": t} for t in sc["times"]
                    if t != base.time_since_lost for _, _, r, c in starts]
    return axis, heat, entries


def time_panel(base, sc: dict, heat: list, entries: list[dict]) -> dict:
    """-> {time since lost: [scenario index] of the time panel's starts} (the base's time: heat cells)."""
    _, starts = offsets(base, sc["radius"], TIME_STEP)
    keys = [tuple(e["target_start"]) + (e.get("time_since_lost", base.time_since_lost),) for e in entries]
    return {t: [keys.index((r, c, t)) for _, _, r, c in starts] for t in sc["times"]}


def score_learned(runs: dict, entries: list[dict], lookahead: tuple[int, int]) -> dict:
    """{method: [run dir]} -> {method: {"members": {label: scores}}} on every scenario, each run under
    its own config's scenario base (so its own separation rule); "<method>_lookahead" (and "lookahead"
    for "mappo") with the lookahead; "generalist_rollout", the generalist with the rollout to the end."""
    from oc_mappo_jax.env import EnvParams
    from oc_mappo_jax.scenarios import apply_overrides

    out = {}
    for method, dirs in runs.items():
        ahead = "lookahead" if method == "mappo" else f"{method}_lookahead"
        for run in dirs:
            base = EnvParams.from_dict(fc.config(run)["train"]["env"])
            scen = [apply_overrides(base, e, f"scenario {i}") for i, e in enumerate(entries)]
            _, members = fc.learned(Path(run), lookahead if method != "specialist" else (0, 0),
                                 to_end=method == "generalist")
            for label, make, params in members:
                name = ahead if " + lookahead" in label else method
                name = f"{method}_rollout" if label.endswith(" + rollout to the end") else name
                out.setdefault(name, {"members": {}})["members"][label] = fc.score_policy(make, params, scen)
    return out


def score_planners(args, sc: dict, base, preset: str, entries: list[dict], scen_file: Path) -> dict:
    from oc_mappo_jax.scenarios import apply_overrides

    scen = [apply_overrides(base, e, f"scenario {i}") for i, e in enumerate(entries)]
    out = {name: fc.score_planner(name, scen) for name in ("greedy", "lawnmower")}
    out["beam"] = fc.score_beam(scen, sc["beam"])
    ga = fc.cached(args.work, f"fig11_12/{args.scale}_ga_replanned",
                   ["ga", "--preset", preset, *sc["flags"], *sc["ga"], "--scenarios", str(scen_file)])
    lines = [json.loads(x) for x in (ga / "plans.jsonl").read_text().splitlines()]
    def key(target_start, time_since_lost):
        return list(target_start), int(time_since_lost)

    if ([key(x["scenario"]["target_start"], x["scenario"]["time_since_lost"]) for x in lines]
            != [key(s.target_start, s.time_since_lost) for s in scen]):
        raise SystemExit(f"{ga}: its plans are for other scenarios than {scen_file}'s; remove it and rerun")
    plans = [x["actions"] for x in lines]
    out["ga_replanned"] = fc.score_plans(scen, plans)
    # the GA planned once: its plan for the unshifted start, flown unchanged everywhere
    i0 = entries.index({"target_start": list(base.target_start)})
    out["ga_once"] = fc.score_plans(scen, [plans[i0]] * len(scen))
    return {k: {"members": {k: v}} for k, v in out.items()}, ga


def summarise(scores: dict, idx: list[int], best: np.ndarray, greedy: np.ndarray) -> dict:
    """One method on the scenarios idx: P (members' mean per scenario, then over scenarios), the
    spread of the members' means, breaches per episode, the distance to greedy and the best-known."""
    p = np.array([np.asarray(m["p"])[idx] for m in scores["members"].values()])
    br = np.array([np.mean(np.asarray(m["breaches"])[idx]) for m in scores["members"].values()])
    per = p.mean(0)
    return {"mean_p": float(per.mean()), "min_p": float(p.mean(1).min()), "max_p": float(p.mean(1).max()),
            "members": len(p), "breaches_per_episode": float(br.mean()), "breaches_min": float(br.min()),
            "breaches_max": float(br.max()), "vs_greedy": float((per - greedy[idx]).mean()),
            "worst_vs_greedy": float((per - greedy[idx]).min()), "vs_best_known": float((per - best[idx]).mean())}


def gains(p: np.ndarray, q: np.ndarray) -> dict:
    """The gain of p over q: relative as the paper gives it (the ratio of the means, %), the mean of
    the per-scenario ratios (%, which a few scenarios where q is near 0 can swing), and in points."""
    return {"pct": float(100 * (np.mean(p) / max(float(np.mean(q)), 1e-9) - 1)),
            "pct_per_scenario": float(100 * np.mean((p - q) / np.maximum(q, 1e-9))), "points": float(np.mean(p - q))}


def main(argv=None) -> int:
    ap = fc.parser(__doc__, "about 6 min on 2 shared CPU cores once Figs. 6 and 9's agents are there "
                            "(else + their training)", SCALES)
    ap.add_argument("--radius", type=int, default=None, help="largest offset in cells, >= 8 (default 8)")
    ap.add_argument("--generalist", action="append", default=None, metavar="RUN",
                    help="a generalist run directory to score too (repeatable; default at paper-cpu and paper: "
                         "pretrained/generalist)")
    args, sc, t0 = fc.parse(ap, argv, SCALES)
    if args.radius is not None:
        if args.radius < 1:
            raise SystemExit(f"--radius: must be >= 1, got {args.radius}")
        sc["radius"] = args.radius
    if sc["radius"] % sc["step"]:
        raise SystemExit(f"--radius: must be a multiple of the grid step {sc['step']}, got {sc['radius']}")
    generalists = sc["generalist"] if args.generalist is None else args.generalist
    for g in generalists:
        if not (Path(g) / "summary.json").is_file():
            raise SystemExit(f"--generalist {g}: not a finished run directory (no summary.json)")
    run, spread = various_agent(args.work, args.scale)
    specialist = oc_agent(args.work, args.scale)
    cfg = fc.config(run)["train"]
    from oc_mappo_jax.env import EnvParams

    base = EnvParams.from_dict(cfg["env"])
    axis, heat, entries = scenario_lists(base, sc)
    work = Path(args.work) / "fig11_12"
    work.mkdir(parents=True, exist_ok=True)
    scen_file = work / f"scenarios_{args.scale}_r{sc['radius']}.json"  # the GA's cached run is found by this name
    scen_file.write_text(json.dumps(entries))
    learned_runs = {"mappo": [run], "specialist": [specialist]}
    if generalists:
        learned_runs["generalist"] = list(generalists)
    t1 = time.time()
    scores = score_learned(learned_runs, entries, sc["lookahead"])
    t2 = time.time()
    planned, ga_dir = score_planners(args, sc, base, cfg["preset"], entries, scen_file)
    scores.update(planned)
    wall = {"learned_s": t2 - t1, "planners_s": time.time() - t2}
    per = {m: np.mean([v["p"] for v in s["members"].values()], 0) for m, s in scores.items()}
    # the best-known plan per scenario is the best planner's, and so are its breaches
    best_of = ("greedy", "beam", "ga_replanned")
    which = np.argmax([per[m] for m in best_of], 0)
    best = np.max([per[m] for m in best_of], 0)
    breaches = np.array([scores[m]["members"][m]["breaches"] for m in best_of])[which, np.arange(len(best))]
    scores["best_known"] = {"members": {"best_known": {"p": best.tolist(), "breaches": breaches.tolist()}}}
    per["best_known"] = best
    methods = [m for m in TITLES if m in scores]
    sets = {"offsets": list(range(len(heat)))}
    panel = time_panel(base, sc, heat, entries) if sc["times"] else {}
    if panel:
        sets["times"] = sorted(i for v in panel.values() for i in v)
    summary = {name: {m: summarise(scores[m], idx, best, per["greedy"]) for m in methods}
               for name, idx in sets.items()}

    plt = fc.pyplot()
    cols = 4 if panel else 6
    rows = -(-(len(methods) + bool(panel)) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.4 * rows), squeeze=False, constrained_layout=True)
    axes = axes.ravel()
    ext = [axis[0] - sc["step"] / 2, axis[-1] + sc["step"] / 2] * 2
    # where most methods find most of the mass, a colour scale from 0 would hide their differences
    vmin = 0.75 if np.median([per[m][sets["offsets"]] for m in methods]) >= 0.85 else 0
    for ax, m in zip(axes, methods):
        grid = np.full((len(axis), len(axis)), np.nan)
        for i, (dr, dc, _, _) in enumerate(heat):
            grid[axis.index(dr), axis.index(dc)] = per[m][i]
        im = ax.imshow(grid, origin="lower", extent=ext, vmin=vmin, vmax=1, cmap="viridis")
        s_ = summary["offsets"][m]
        ax.set_title(f"{TITLES[m]}\nmean {s_['mean_p']:.3f}, breaches {s_['breaches_per_episode']:.2f}", fontsize=8)
        ax.set_xlabel("column offset of the target start", fontsize=8)
        ax.add_patch(plt.Rectangle((-spread - 0.5, -spread - 0.5), 2 * spread + 1, 2 * spread + 1, fill=False,
                                   ec="w", ls="--", lw=1))
    axes[0].set_ylabel("row offset")
    fig.colorbar(im, ax=list(axes[:len(methods)]), shrink=0.6,
                 label="predicted P (exact belief)" + (f"; {vmin} and below: the darkest" if vmin else ""))
    if panel:
        # the time panel takes the rest of its row; where the heatmaps' scale starts at vmin, the
        # methods below it (the lawnmower, the GA planned once) are named off the panel
        i = len(methods)
        row, col = divmod(i, cols)
        for extra in axes[i:(row + 1) * cols]:
            extra.remove()
        ax = fig.add_subplot(axes[0].get_gridspec()[row, col:])
        times = sorted(panel)
        below, lows = [], []
        for m in methods:
            members = np.array([[np.mean(np.asarray(v["p"])[panel[t]]) for t in times]
                                for v in scores[m]["members"].values()])
            if vmin and members.max() < vmin:
                below.append(f"{TITLES[m]} {members.mean():.2f}")
                continue
            lows.append(members.min())
            # learned methods solid, planners dashed: more lines than the colour cycle has colours
            fc.band(ax, times, members.T, TITLES[m], lw=1, ls="--" if m in PLANNERS + ("best_known",) else "-")
        if vmin:
            ax.set_ylim(min(lows) - 0.005, None)
        ax.set_xlabel("time since lost (steps)" + (f"; below {vmin}: " + ", ".join(below) if below else ""),
                      fontsize=8)
        ax.set_ylabel(f"mean P over {len(panel[times[0]])} starts", fontsize=8)
        ax.legend(fontsize=6, ncol=2)
    for ax in axes[len(methods) + bool(panel):]:
        if ax.axes is not None:  # those the time panel took are removed
            ax.axis("off")

    heat_idx = sets["offsets"]
    against = {o: {m: gains(per[m][heat_idx], per[o][heat_idx]) for m in methods if m not in PLANNERS + ("best_known",)}
               for o in ("ga_once", "greedy", "ga_replanned", "best_known")}
    s = summary["offsets"]
    g_once = against["ga_once"]["mappo"]
    claims = [
        fc.claim("OC-MAPPO beats the GA planned once when the target start deviates (Figs. 11-12)",
                 f"+{PAPER_GAIN} % success rate",
                 f"{g_once['pct']:+.1f} % (ratio of the means; {g_once['points']:+.3f} points; the mean of the "
                 f"per-scenario ratios {g_once['pct_per_scenario']:+.1f} %) over {len(heat)} starts within "
                 f"+-{sc['radius']}: P {s['mappo']['mean_p']:.3f} vs {s['ga_once']['mean_p']:.3f}",
                 bool(g_once["pct"] > 0),
                 f"{g_once['pct'] - PAPER_GAIN:+.1f} points of % from the paper's figure"),
    ]
    for o, name in (("greedy", "the greedy planner (closed loop)"), ("ga_replanned", "the GA re-planned per start"),
                    ("best_known", "the best-known plan per start")):
        ours = "; ".join(f"{m} {against[o][m]['pct']:+.1f} %" for m in against[o])
        claims.append(fc.claim(f"... and against {name}", "(not in the paper)", ours, None,
                               f"OC-MAPPO {against[o]['mappo']['points']:+.3f} points"))
    claims.append(fc.claim("P over the starts (min-max over a learner's seeds) and breaches per episode",
                           "(breaches not reported)", "; ".join(
                               f"{m} {s[m]['mean_p']:.3f}" + (f" ({s[m]['min_p']:.3f}-{s[m]['max_p']:.3f})"
                                                              if s[m]["members"] > 1 else "")
                               + f", {s[m]['breaches_per_episode']:.2f}" for m in methods), None, ""))
    if panel:
        t_lo, t_hi = min(panel), max(panel)
        at = {m: [float(per[m][panel[t]].mean()) for t in (t_lo, t_hi)] for m in methods}
        claims.append(fc.claim(f"P as the time since lost grows from {t_lo} to {t_hi} (the time panel's "
                               f"{len(panel[t_lo])} starts)", "(not in the paper)",
                               "; ".join(f"{m} {a:.3f} -> {b:.3f}" for m, (a, b) in at.items()), None, ""))
    data = {
        "scale": args.scale, "agent": str(run), "agent_config": fc.config(run), "training_spread": spread,
        "specialist": str(specialist), "generalists": [str(g) for g in generalists],
        "lookahead": {"k": sc["lookahead"][0], "candidates": sc["lookahead"][1]}, "beam_width": sc["beam"],
        "offsets": axis, "cells": heat, "scenarios": entries, "sets": sets,
        "time_panel": {str(t): v for t, v in panel.items()}, "ga_run": str(ga_dir),
        # what it evaluates, and the GA's search, with what each took when made (the results page's cost)
        "runs": {"agent": str(run), "specialist": str(specialist), "ga_replanned": str(ga_dir)},
        "per_scenario": {m: per[m].tolist() for m in methods},
        "per_member": {m: {k: v["p"] for k, v in scores[m]["members"].items()} for m in methods},
        "summary": summary, "mean": {m: s[m]["mean_p"] for m in methods},
        "breaches_per_episode": {m: s[m]["breaches_per_episode"] for m in methods},
        "vs_best_known": {m: s[m]["vs_best_known"] for m in methods}, "gains": against, "method_wall_s": wall,
        "claims": claims,
    }
    fc.write(args.out_dir, FIGURE, fig, data, t0, argv)
    print("mean P over the offsets: " + ", ".join(f"{m} {v:.3f}" for m, v in data["mean"].items())
          + f"; gain over GA once {g_once['pct']:+.1f} % (paper +{PAPER_GAIN} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

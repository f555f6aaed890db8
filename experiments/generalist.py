"""The generalist against its yardsticks: one trained policy for any lost-target case, scored beside
greedy, the best-known plan (the beam search) and the paper-trained specialist on the same scenarios.

    python experiments/generalist.py --run runs/gen600 [--run runs/gen600_s1 ...]   # ~3 min on 2 cores
    python experiments/generalist.py --run DIR --smoke                              # 8 scenarios per set
    python experiments/generalist.py --run A --run B --reuse results/generalist.json  # planners' scores kept

Scenario sets, every one flown under the separation shield (the generalist preset's rule, the same
for every method):
- space: the generalist space's committed evaluation set (oc_mappo_jax/data/generalist_eval.json);
- paper: the paper's own scenario;
- outside: 32 scenarios of each kind the space never draws, made with a fixed seed from its draws
  (experiments/scenarios/generalist_outside_*.json): the time since lost 10-12 ("late"), the target
  1-3 cells from a border ("border"), and the formation starting at the middle of an edge, headed
  inward ("mid_edge").

Methods: every member of every --run (argmax, and with a lookahead of K = 8 steps over M = 3
candidates and its own critic, planners/lookahead.py; with --propose greedy, also that lookahead with
greedy's joint action as one more candidate; with --to-end, also the rollout algorithm: every joint
action rolled to the episode's end by the member's argmax, no critic), pretrained/paper (the
specialist, trained on the paper's scenario alone), greedy (3-step lookahead) and the beam search at
width 64. On the border targets, where greedy beats the beam, also the beam unmerged and 4x as wide.
Per method and set: mean predicted P, the spread over members, breaches and shielded steps per
episode, the distance to greedy and to the beam (mean, and the worst scenario); per set, the mean
of each scenario's best P over every method and member (best_of_methods). Writes
results/generalist.json and results/generalist.png.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from oc_mappo_jax import files
from oc_mappo_jax.bench.common import machine

import fig_common as fc
from fig_common import (BEAM_WIDTH, OUTSIDE_SEED, best_of_methods, generalist_sets, learned, score_beam, score_planner,
                        over_members, score_policy, summarise)

HERE, ROOT = fc.HERE, fc.ROOT
KINDS = ("generalist", "lookahead", "lookahead_propose", "rollout")


def kind_of(label: str, propose: str | None) -> str:
    """A member's method (KINDS): its argmax, with the lookahead, with the lookahead and the
    proposals, or with the rollout to the end."""
    if label.endswith(" + rollout to the end"):
        return "rollout"
    if " + lookahead" not in label:
        return "generalist"
    return "lookahead_propose" if propose and label.endswith(f" + {propose}") else "lookahead"


def reused(path: str, res: dict, specialist: str) -> dict:
    """The earlier results file, checked to score the same sets with the same beam and specialist."""
    old = files.read_json(path)
    same = (old.get("sets") == res["sets"] and old.get("beam_width") == res["beam_width"]
            and old.get("outside_seed") == res["outside_seed"]
            and (ROOT / old.get("specialist", "pretrained/paper")).resolve() == Path(specialist).resolve())
    if not same:
        raise SystemExit(f"--reuse {path}: scores other sets, another beam width or another specialist; "
                         "run without --reuse")
    # where the planners' scores were measured (an earlier --reuse run passes its own source on)
    res["reused_from"] = old.get("reused_from") or {"path": str(path), "command": old["command"],
                                                    "wall_s": old.get("wall_s"), "machine": old.get("machine")}
    return old


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", action="append", default=[], help="a generalist training run directory (repeatable)")
    ap.add_argument("--specialist", default=str(ROOT / "pretrained" / "paper"),
                    help="the paper-trained policy to compare (a run directory)")
    ap.add_argument("--lookahead", type=int, default=8, metavar="K",
                    help="also fly every member with a lookahead of K steps over its critic (0: not)")
    ap.add_argument("--candidates", type=int, default=3, metavar="M", help="--lookahead: joint actions rolled")
    ap.add_argument("--propose", choices=("greedy", "lawnmower"), default=None,
                    help="--lookahead: also fly every member's lookahead with this planner's joint action as one "
                         "more candidate")
    ap.add_argument("--to-end", action="store_true",
                    help="also fly every member with the rollout algorithm (every joint action rolled to the "
                         "episode's end by its argmax, scored by P): 3^U x the steps left per decision")
    ap.add_argument("--smoke", action="store_true", help="8 scenarios per set (a check that the script runs)")
    ap.add_argument("--reuse", metavar="JSON", default=None,
                    help="take greedy's, the beam's and the specialist's scores from this earlier results file "
                         "(same sets, beam width and specialist; they do not depend on --run): minutes saved")
    ap.add_argument("--out", default=str(HERE / "results" / "generalist.json"))
    ap.add_argument("--rederive", action="store_true",
                    help="measure nothing: recompute what --out's JSON derives from its per-scenario scores "
                         "(best_of_methods) and redraw its figure")
    args = ap.parse_args(argv)
    fc.check_paths(args, args.out)
    if args.rederive:
        res = files.read_json(args.out)
        res["best_of_methods"] = best_of_methods(res)
        fc.write_results(args.out, res)
        plot(res, Path(args.out).with_suffix(".png"))
        return 0
    if not args.run:
        ap.error("--run: give at least one generalist training run")
    t_start = time.perf_counter()
    sets = generalist_sets(8 if args.smoke else None)
    res = {"command": fc.command("generalist.py", argv),
           "machine": machine(), "beam_width": BEAM_WIDTH, "outside_seed": OUTSIDE_SEED,
           "sets": {k: len(v) for k, v in sets.items()}, "runs": {}, "per_scenario": {}, "summary": {}}
    methods = []
    for run in map(Path, args.run):
        config, members = learned(run, (args.lookahead, args.candidates), args.propose, args.to_end)
        summary = files.read_json(run / "summary.json") if (run / "summary.json").is_file() else {}
        res["runs"][run.name] = {"path": str(run), "preset": config.preset, "num_updates": config.num_updates,
                                 "wall_s": summary.get("wall_s"), "env_steps_per_s": summary.get("env_steps_per_s")}
        methods += [(kind_of(m[0], args.propose), *m) for m in members]
    special_label = "specialist (pretrained/paper)"
    old = reused(args.reuse, res, args.specialist) if args.reuse else None
    if old is None:
        _, special = learned(Path(args.specialist))
        methods.append(("specialist", special_label, *special[0][1:]))
    res["specialist"] = str(args.specialist)
    for name, scen in sets.items():
        t0 = time.perf_counter()
        if old is None:
            per = {"greedy": score_planner("greedy", scen),
                   "beam": score_beam(scen)}
        else:
            per = {k: old["per_scenario"][name][k] for k in ("greedy", "beam", special_label)}
        wall = {}
        for _, label, make, params in methods:
            t1 = time.perf_counter()
            per[label] = score_policy(make, params, scen)
            wall[label] = time.perf_counter() - t1
        res["per_scenario"][name] = per
        res.setdefault("method_wall_s", {})[name] = wall  # each learned method's play, its compile included
        res["summary"][name] = {label: summarise(v, per["greedy"], per["beam"]) for label, v in per.items()}
        s = res["summary"][name]
        for kind in KINDS:
            labels = [label for k, label, *_ in methods if k == kind]
            if labels:
                s[kind] = over_members(s, labels)
        ahead = f", + lookahead {s['lookahead']['mean_p']:.4f}" if "lookahead" in s else ""
        ahead += (f", + lookahead + {args.propose} {s['lookahead_propose']['mean_p']:.4f}"
                  if "lookahead_propose" in s else "")
        ahead += f", rollout to the end {s['rollout']['mean_p']:.4f}" if "rollout" in s else ""
        print(f"{name} ({len(scen)} scenarios, {time.perf_counter() - t0:.0f} s): generalist "
              f"{s['generalist']['mean_p']:.4f} ({s['generalist']['min_p']:.4f}-{s['generalist']['max_p']:.4f})"
              f"{ahead}, greedy {s['greedy']['mean_p']:.4f}, beam {s['beam']['mean_p']:.4f}"
              f", specialist {s['specialist (pretrained/paper)']['mean_p']:.4f}", flush=True)
    # where greedy beats the beam: is it the beam's merging of entries, or its width?
    res["beam_variants"] = (old or {}).get("beam_variants") or {"border": {
        f"width {w}{'' if merge else ', no merging'}": float(np.mean(score_beam(sets["border"], w, merge)["p"]))
        for w, merge in ((BEAM_WIDTH, False), (4 * BEAM_WIDTH, True))}}
    print(f"border targets, other beams: {res['beam_variants']['border']}", flush=True)
    res["best_of_methods"] = best_of_methods(res)
    res["wall_s"] = time.perf_counter() - t_start
    res["machine"]["load_average_end"] = list(os.getloadavg())
    fc.write_results(args.out, res)
    plot(res, Path(args.out).with_suffix(".png"))
    return 0


FLOOR = -0.06  # the plot's lowest difference: the few worse scenarios are drawn on it, so the
# methods' differences near greedy stay visible


def plot(res: dict, path: Path) -> None:
    """Per set, each scenario's P of the first generalist member (argmax, and with the lookahead and
    the rollout), the beam and the specialist, against greedy's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(res["per_scenario"])
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.4), squeeze=False)
    for ax, name in zip(axes[0], names):
        per = res["per_scenario"][name]
        g = np.asarray(per["greedy"]["p"])
        members = [k for k in per if k not in ("greedy", "beam") and not k.startswith("specialist")]
        gen = members[0]
        ahead = [k for k in members if k.startswith((gen + " + lookahead", gen + " + rollout"))]
        for label, marker in ((gen, "o"), *zip(ahead, "^v*"), ("beam", "x"),
                              ("specialist (pretrained/paper)", ".")):
            ax.scatter(g, np.maximum(np.asarray(per[label]["p"]) - g, FLOOR), s=12, marker=marker, label=label)
        ax.axhline(0, color="k", lw=0.8)
        ax.set_ylim(FLOOR - 0.005, None)
        ax.set_title(f"{name} ({len(g)})")
        ax.set_xlabel("greedy's P")
    axes[0][0].set_ylabel(f"P - greedy's P ({FLOOR} and below: on {FLOOR})")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())

"""Write experiments/README.md from the figure scripts' JSON (experiments/results/fig*.json).

    python experiments/make_readme.py            # the page is generated, never edited by hand

Every figure is embedded with its command, budget and wall time, and every claim of the paper the
script checks is a row of one table: the paper's claim, our figure, agree or not, by how much, and
the command that regenerates it. A figure whose JSON is missing is listed with the command that
makes it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from fig_common import BEAM_WIDTH, HERE

# figure -> (title, what the paper shows)
FIGURES = {
    "fig06_oc_vs_sparse": ("Fig. 6: OC reward against the sparse reward",
                           "OC-MAPPO's detection probability rises far faster than sparse-reward MAPPO's."),
    "fig07_predicted_vs_mc": ("Fig. 7: predicted against Monte Carlo detection probability",
                              "over 200 runs the predicted (theoretical) P and the simulated one agree."),
    "fig08_envs_fixed": ("Fig. 8: 768 environments x 1 round against 10 x 40 rounds, fixed scenario",
                         "768 GPU environments reach the same P as 10 CPU environments, much faster."),
    "fig09_envs_various": ("Fig. 9: 10 against 768 environments, varying target start",
                           "with varying starts, 768 environments learn better than 10."),
    "fig10_d3qn_vs_mappo": ("Fig. 10: D3QN against OC-MAPPO by wall time",
                            "OC-MAPPO's best and mean P are above D3QN's."),
    "fig11_12_offsets_heatmap": ("Figs. 11-12: target start offsets and time since lost, OC-MAPPO against the "
                                 "GA, the planners, the specialist and the generalist",
                                 "OC-MAPPO trained on various beats the GA by +26.97 % when the start deviates."),
    "fig_beyond_paper": ("Beyond the paper: the joint ratio, the Bayes model trained on, 2, 3 and 5 UAVs",
                         "the paper fixes the joint ratio (Eq. 14), trains on its Eq. 2 and flies 3 UAVs; it compares "
                         "none of these choices."),
}
OTHERS = {
    "baselines_table.py": "every baseline (random, lawnmower, greedy, the beam search, GA, OC-MAPPO, sparse MAPPO, "
                          "D3QN) on one preset through the same evaluation, as one table with each method's "
                          "distance to the beam's best-known plan.",
    "probes/": "one-off measurements that figures in docs/ quote (memory per run, member batching, devices, a "
               "profile of learning, the GPU bench, the draw of the generalist's evaluation set); see "
               "`probes/README.md`.",
    "learning_curves.py": "learning curves of the default trainer against `--paper-settings`, greedy as the "
                          "yardstick (`results/learning_*`).",
    "scenarios/": "scenario lists for `oc-mappo eval --scenarios`: the three sets outside the generalist space "
                  "that `generalist.py` scores.",
    "sweeps/": "hyperparameter studies with `oc-mappo sweep` (the study that chose the learning defaults, Table 1 "
               "against the chosen settings, ent_coef x lr sensitivity); see `sweeps/README.md`.",
}
MINE = {"fig_common.py", "make_readme.py", "README.md"}


def _first_line(path: Path) -> str:
    """A script's own summary: its docstring's first sentence, or a shell script's first comment."""
    text = path.read_text()
    if path.suffix == ".py" and text.lstrip().startswith('"""'):
        body = text.lstrip()[3:].split('"""')[0]
        return " ".join(body.split("\n\n")[0].split())
    lines = [ln[1:].strip() for ln in text.splitlines()[1:] if ln.startswith("#")]
    return lines[0] if lines else ""


def others(root: Path = HERE) -> list[tuple[str, str]]:
    """Every entry of experiments/ that is not a figure script, this page's machinery, results or runs:
    the known ones with their descriptions, the rest with their own first line."""
    out = dict(OTHERS)
    for p in sorted(root.iterdir()):
        name = p.name + ("/" if p.is_dir() else "")
        if (name in out or p.name in MINE or p.name.startswith(("fig", ".", "_")) or p.name in ("results", "runs")
                or (p.is_file() and p.suffix not in (".py", ".sh"))):
            continue
        out[name] = _first_line(p) if p.is_file() else ""
    return sorted(out.items())


def made_by(d: dict) -> str:
    """The commands that make the runs a figure reads and the repo does not hold (its "made_by")."""
    made = d.get("made_by", {})
    return "".join(f" `{run}` is made by `{cmd}`." for run, cmd in made.items())


def _agree(a) -> str:
    return {True: "agree", False: "**disagree**", None: "n/a"}[a]


def _cell(s) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def page(results: Path) -> str:
    data = {}
    for name in FIGURES:
        f = results / f"{name}.json"
        if f.is_file():
            data[name] = json.loads(f.read_text())
    out = ["<!-- generated by `python experiments/make_readme.py` from results/fig*.json: do not edit -->",
           "# experiments/", "",
           "One script per figure of the paper's Section 6, each with `--help` and four scales: `paper-cpu`, the "
           "paper's scenario (32x32 grid, 3 UAVs, 60 steps; Figs. 9, 7 and 11-12 with the target start within +-6 "
           "of (20, 20)) at 3 seeds on budgets that fit 2 CPU cores; `default`, the `quick` preset (16x16, 2 UAVs, "
           "24 steps) for quick looks; `paper`, the paper's seed counts and budgets (an accelerator, not run "
           "here); `smoke`, for CI. Each writes "
           "`results/<figure>.png` and `results/<figure>.json` (configs, seeds, commands, curves, the claims "
           "below); this page is generated from the JSON by `python experiments/make_readme.py`. Training runs "
           "go to `experiments/runs/experiments/` (git-ignored) and are reused when the command is the same "
           "(Fig. 10 reuses Fig. 6's OC-MAPPO run; Figs. 7 and 11-12 evaluate the best of Fig. 9's agents, and "
           "Figs. 11-12 Fig. 6's as the specialist). Every row says its scale; the yardsticks are greedy (3-step "
           f"lookahead, closed loop) and the beam search at width {BEAM_WIDTH} per scenario, the best-known plan, on "
           "the learner's own evaluation scenarios, computed in the script's process. The scripts are built on "
           "one library, `fig_common.py`: the run cache, the yardsticks and the scorers behind them, the "
           "scenario generator, and the results writer, which records paths relative to the repo. The cost of "
           "each figure (wall time, env-steps of its training "
           "runs, all seeds together) is under it, with the load average the JSON kept. The GA is ours "
           "(planners/ga.py: Table 3's budget, "
           "operators chosen to give the best plan), not the paper's.", "",
           "Scales of the committed figures: " + ", ".join(f"{n.split('_')[0] if n[3:4].isdigit() else 'extras'} "
                                                           f"`{d.get('scale')}`" for n, d in data.items()) + ".", "",
           "Other entries:", ""]
    out += [f"- `{f}`: {d}" if d else f"- `{f}`" for f, d in others()]
    out += ["", "## Our figures against the paper's claims", "",
            "| figure | scale | claim | paper | ours | agree? | by | regenerate |", "|---|---|---|---|---|---|---|---|"]
    for name, (title, _) in FIGURES.items():
        d = data.get(name)
        if d is None:
            out.append(f"| {name} | | {_cell(title)} | | not produced yet | | | `python experiments/{name}.py` |")
            continue
        for c in d.get("claims", []):
            short = name.split("_")[0] if name[3:4].isdigit() else "extras"
            out.append(f"| [{short}](#{name}) | `{d.get('scale')}` | {_cell(c['claim'])} | {_cell(c['paper'])} | "
                       f"{_cell(c['ours'])} | {_agree(c['agree'])} | {_cell(c['by'])} | "
                       f"`{_cell(d['command'].strip())}` |")
    for name, (title, paper) in FIGURES.items():
        out += ["", f"<a id=\"{name}\"></a>", f"## {title}", "", f"Paper: {paper}", ""]
        d = data.get(name)
        if d is None:
            out += [f"Not produced yet: `python experiments/{name}.py` (see `--help` for its budget)."]
            continue
        load = ", ".join(f"{x:.1f}" for x in d.get("load_average", []))
        made = {k: v for k, v in d.get("runs_wall_s", {}).items() if v is not None}
        steps = d.get("runs_env_steps", {})
        made_s = ("; its training runs took " + ", ".join(
            f"{k} {v:.0f} s" + (f" for {steps[k] / 1e6:.2f} M env-steps" if steps.get(k) else "")
            for k, v in made.items()) + " when they were made") if made else ""
        out += [f"![{name}](results/{name}.png)", "",
                f"`{d['command'].strip()}` (scale `{d.get('scale')}`): {d['wall_s']:.0f} s wall for this invocation on "
                f"{d.get('cpu_count')} cores, load average {load}{made_s}; numbers in "
                f"[`results/{name}.json`](results/{name}.json)." + made_by(d), ""]
        for c in d.get("claims", []):
            out.append(f"- {_agree(c['agree'])}: {c['claim']}. Paper: {c['paper']}. Ours: {c['ours']}"
                       + (f" ({c['by']})." if c["by"] else "."))
        if d.get("notes"):
            out += ["", d["notes"]]
    out += generalist_section(results)
    out += improve_section(results)
    return "\n".join(out) + "\n"


GENERALIST_SETS = {"space": "the space's evaluation set", "paper": "the paper's scenario",
                   "late": "outside: lost 10-12 steps before", "border": "outside: target 1-3 cells from a border",
                   "mid_edge": "outside: the formation mid-edge"}
GENERALIST_KINDS = {"generalist": "argmax", "lookahead": "+ lookahead over its critic",
                    "lookahead_propose": "+ lookahead + greedy's proposal", "rollout": "+ rollout to the end"}


def _section(results: Path, name: str, title: str) -> tuple[list[str], dict | None]:
    """A beyond-the-paper section's head and its script's JSON (None, said in the head, if missing)."""
    out = ["", f'<a id="{name}"></a>', f"## Beyond the paper: {title}", ""]
    f = results / f"{name}.json"
    if not f.is_file():
        return out + [f"Not produced yet: `python experiments/{name}.py --run RUN` (see `--help`)."], None
    return out, json.loads(f.read_text())


def generalist_section(results: Path) -> list[str]:
    """The generalist (experiments/generalist.py's JSON) against greedy, the beam and the specialist,
    per scenario set, with its training cost."""
    out, d = _section(results, "generalist", "the generalist, one policy for any lost-target case")
    if d is None:
        return out
    load = ", ".join(f"{x:.1f}" for x in d["machine"].get("load_average_end", []))
    trained = [f"{name} {r['num_updates']} updates" + (f", {r['wall_s']:.0f} s at {r['env_steps_per_s']:,.0f} "
                                                        "env-steps/s" if r.get("wall_s") else ", its time not kept")
               for name, r in d["runs"].items()]
    out += ["![generalist](results/generalist.png)", "",
            f"`{d['command'].strip()}`: {d['wall_s']:.0f} s wall on {d['machine'].get('cpu_count')} cores, load "
            f"average at the end {load}; numbers in [`results/generalist.json`](results/generalist.json). The runs "
            f"({', '.join(trained)}) are `oc-mappo train --preset generalist --num-updates 600` (docs/learning.md)."
            f"{made_by(d)} "
            "Mean predicted P over the seeds (min-max), breaches per episode (mean over the seeds) in brackets; "
            "every method under the shield.", ""]
    kinds = [k for k in GENERALIST_KINDS if k in d["summary"]["space"]]
    head = [GENERALIST_KINDS[k] for k in kinds] + ["greedy", "beam", "specialist", "best of every method"]
    out += ["| set (scenarios) | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    for name, label in GENERALIST_SETS.items():
        s = d["summary"].get(name)
        if s is None:
            continue
        cells = [f"{s[k]['mean_p']:.4f} ({s[k]['min_p']:.4f}-{s[k]['max_p']:.4f}) "
                 f"({s[k]['breaches_per_episode']:.2g})" for k in kinds]
        special = next(k for k in s if k.startswith("specialist"))
        cells += [f"{s[k]['mean_p']:.4f} ({s[k]['breaches_per_episode']:.2g})" for k in ("greedy", "beam", special)]
        cells.append(f"{d['best_of_methods'][name]['mean_p']:.4f}" if "best_of_methods" in d else "")
        out.append(f"| {label} ({d['sets'][name]}) | " + " | ".join(cells) + " |")
    s, best = d["summary"]["space"], d.get("best_of_methods", {}).get("space")
    if "rollout" in s and best:
        out += ["", f"On the space the rollout to the end is {s['rollout']['mean_p'] - s['greedy']['mean_p']:+.4f} "
                    f"from greedy and {s['rollout']['mean_p'] - s['beam']['mean_p']:+.4f} from the beam; the best P "
                    f"any of the {best['methods']} methods and members found, scenario by scenario, is "
                    f"{best['mean_p'] - s['greedy']['mean_p']:+.4f} from greedy."]
    return out


IMPROVE_GROUPS = {"student": "student, argmax", "student_by_agent": "+ rollout agent by agent",
                  "student_rollout": "+ rollout", "generalist": "today's generalist",
                  "generalist_rollout": "+ rollout", "greedy": "greedy", "beam": "beam"}


def improve_section(results: Path) -> list[str]:
    """Expert iteration's students (experiments/improve.py's JSON) per set beside today's generalist,
    greedy and the beam, and issue 31's thresholds."""
    out, d = _section(results, "improve", "expert iteration, the rollout distilled into the policy")
    if d is None:
        return out
    out += ["![improve](results/improve.png)", "",
            f"`{d['command'].strip()}`: {d['wall_s']:.0f} s wall on {d['machine'].get('cpu_count')} cores; numbers "
            "in [`results/improve.json`](results/improve.json). Mean predicted P over the seeds (min-max), breaches "
            "per episode in brackets; every method under the shield.", ""]
    head = list(IMPROVE_GROUPS.values()) + ["best of every method"]
    out += ["| set (scenarios) | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    for name, s in d["groups"].items():
        cells = [f"{s[k]['mean_p']:.4f} ({s[k]['min_p']:.4f}-{s[k]['max_p']:.4f}) ({s[k]['breaches_per_episode']:.2g})"
                 for k in IMPROVE_GROUPS]
        best = d["best_of_methods"][name]["mean_p"]
        out.append(f"| {name} ({d['sets'][name]}) | " + " | ".join(cells) + f" | {best:.4f} |")
    out += [""] + [f"- {_agree(c['agree'])}: {c['claim']}. Issue 31: {c['paper']}. Ours: {c['ours']}"
                   + (f" ({c['by']})." if c["by"] else ".") for c in d["claims"]]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--results", default=str(HERE / "results"), help="where the fig*.json are")
    ap.add_argument("--out", default=str(HERE / "README.md"), help="the page to write")
    args = ap.parse_args(argv)
    text = page(Path(args.results))
    Path(args.out).write_text(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Expert iteration's results: the students of `oc-mappo improve` runs, round by round, beside
today's generalist, greedy and the beam, on every set, with issue 31's thresholds checked.

    python experiments/improve.py --run runs/imp_s0 --run runs/imp_s1 --run runs/imp_s2
    python experiments/improve.py --run runs/imp_smoke --smoke --out runs/imp_smoke_results/improve.json
    python experiments/improve.py --rederive                     # tables, claims, figure from the JSON

Sets, every one flown under the shield (--separation picks the rule, docs/model.md): the four
strata of the `anywhere` evaluation set (oc_mappo_jax/data/anywhere_eval.json: the target within 2
cells of a border, else the formation on an edge, else lost 8-12 steps, else the rest; 64 each),
the generalist's 256, the paper's scenario and the three sets outside the generalist space
(fig_common.generalist_sets).

Methods, scored per scenario on the predicted P: each --run's student by its argmax at every round
(the round's checkpoint: round 0 is the policy it started from; a round the run undid holds the
student it kept), and the final student (the last round's) also by the rollout to the end over
every joint action and agent by agent (planners/lookahead.py); today's generalist (--generalist,
argmax and rollout to the end), greedy and the beam at fig_common.BEAM_WIDTH. Every score but the
improve runs' is kept in the run cache (fig_common.scored): a second call spends minutes only on
what is new. Per set and method: mean P over the members of every --run (the seeds) with its
min-max, breaches per episode, the worst scenario against greedy; per set the best of all methods
per scenario. Per round, from each run's metrics.jsonl: the teacher's P and the student's on the
validation set (not the evaluation sets above: the run chose its rounds on it) and the round's
wall time. The rollout's and the agent-by-agent rollout's cost: wall time after compilation, timed
side by side in this process on --cost-scenarios scenarios of the 256 and of the anywhere set.

Claims: the thresholds of issue 31's "Done when" that these figures decide, each passed or not
(a threshold above the best of every method on its set is waived, and said so). Writes
results/improve.json and results/improve.png.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time
from pathlib import Path

import numpy as np

from oc_mappo_jax import files
from oc_mappo_jax.bench.common import machine

import fig_common as fc
from fig_common import BEAM_WIDTH, best_of_methods, learned, over_members, score_beam, score_planner, score_policy

ANYWHERE = ("border", "edge", "lost_long", "rest")  # the strata of anywhere_eval.json, in its order
OUTSIDE = ("late", "border", "mid_edge")
SET_NAMES = {**{f"anywhere_{s}": f"anywhere: {s.replace('_', ' ')}" for s in ANYWHERE},
             "generalist_space": "the generalist's 256", "paper": "the paper's scenario",
             **{f"outside_{s}": f"outside: {s.replace('_', ' ')}" for s in OUTSIDE}, "anywhere": "the anywhere set"}

# issue 31's "Done when"
HALF_GAP = 0.5  # the argmax closes at least this share of the gap from greedy to the best-known plan
ARGMAX_256 = 0.953
ARGMAX_PAPER = 0.936
BELOW_GREEDY = 0.03  # no scenario this much below greedy
ROLLOUT_256 = 0.9586
BY_AGENT_GAP = 0.003  # agent by agent within this of the full rollout's seed mean
BY_AGENT_COST = 0.40  # ... at most this share of its wall time
WORST_SEED = 0.005  # the worst seed within this of a threshold
TEACHER_NOISE = 0.002  # "to noise": a round's teacher may fall this much (64 validation scenarios)
TEACHER_ROUNDS = 3


def scenario_sets(first: int | None, separation: str = "shield") -> dict[str, list]:
    """The sets of the module docstring, each set's first `first` scenarios only if given, flown
    under the shield rule `separation`."""
    from oc_mappo_jax.env import get_preset
    from oc_mappo_jax.scenarios import load_strata, space_eval_file

    strata = load_strata(space_eval_file("anywhere"), get_preset("anywhere").env)
    sets = {f"anywhere_{s}": strata[s][:first] for s in ANYWHERE}
    named = {"space": "generalist_space", "paper": "paper", **{s: f"outside_{s}" for s in OUTSIDE}}
    sets.update({named[k]: v for k, v in fc.generalist_sets(first).items()})
    return {name: [s.replace(separation=separation) for s in scen] for name, scen in sets.items()}


def digest(path: Path) -> str:
    """What a run's scores depend on beside its path: its summary.json (a new run, a new digest)."""
    return hashlib.sha1((Path(path) / "summary.json").read_bytes()).hexdigest()[:16]


def finished(run: Path, what: str) -> Path:
    if not (run / "summary.json").is_file():
        raise SystemExit(f"--{what} {run}: no summary.json; not a finished run")
    return run


def student_methods(run: Path) -> list[tuple[str, dict, object, object, int]]:
    """Every member of an improve run at every round, and its final student's rollouts ->
    [(label, meta: {"groups", "run", "member"}, make, params, checkpoint step)]."""
    from oc_mappo_jax.training.checkpoint import committed_steps
    from oc_mappo_jax.training.runs import MetricsLog

    rounds = [r["round"] for r in MetricsLog(run / "metrics.jsonl").read()]
    last, kept = max(rounds), set(committed_steps(run / "checkpoints"))
    out = []
    for r in rounds[:-1]:
        if r not in kept:  # a run made before improve kept every round's checkpoint
            print(f"note: {run} round {r}: no checkpoint kept, its student not scored", file=sys.stderr)
            continue
        _, members = learned(run, step=r)
        out += [(f"{label} round {r}", {"groups": [f"round {r}"], "run": run.name, "member": i}, make, params, r)
                for i, (label, make, params) in enumerate(members)]
    _, members = learned(run, to_end=True, by_agent=True)
    n = len(members) // 3
    for j, (label, make, params) in enumerate(members):
        groups = [["student", f"round {last}"], ["student_rollout"], ["student_by_agent"]][j // n]
        out.append((label, {"groups": groups, "run": run.name, "member": j % n}, make, params, last))
    return out


def round_figures(run: Path) -> dict:
    """From an improve run's metrics.jsonl: per round, the validation set's figures and the round's
    wall time (lists over rounds; the P and agreement also over members)."""
    from oc_mappo_jax.training.runs import MetricsLog

    recs = MetricsLog(run / "metrics.jsonl").read()
    keys = ("round", "valid_student_p", "valid_teacher_p", "valid_agreement", "round_wall_s", "undone",
            "kept_student_p")
    out = {k: [r.get(k) for r in recs] for k in keys}
    out["validation"] = files.read_json(run / "config.json").get("validation", {})
    return out


def cost(scen: list, methods: list) -> dict:
    """Wall time after compilation of each (name, make, params) on `scen`, played twice side by
    side (the second play timed)."""
    out = {}
    for name, make, params in methods:
        score_policy(make, params, scen)  # compiles
        t0 = time.perf_counter()
        score_policy(make, params, scen)
        out[name] = time.perf_counter() - t0
    return out


def today_methods(gen: Path, methods: dict) -> list:
    """Today's generalist, argmax and rollout to the end, as score_sets takes them (its labels'
    groups recorded in `methods`)."""
    _, today = learned(gen, to_end=True)
    n, out = len(today) // 2, []
    for j, (label, make, params) in enumerate(today):
        methods[label] = {"groups": ["generalist" if j < n else "generalist_rollout"], "run": gen.name, "member": j % n}
        out.append((label, [label, "--run", str(gen), "--summary", digest(gen)], make, params))
    return out


def score_sets(work, sets: dict, methods: list) -> dict:
    """Greedy, the beam and every (label, words its scores depend on, make, params) on every set,
    through the score store -> per set, label: per-scenario scores."""
    out = {}
    for name, scen in sets.items():
        t0 = time.perf_counter()
        per = {"greedy": fc.scored(work, ["greedy"], scen, lambda s: score_planner("greedy", s)),
               "beam": fc.scored(work, ["beam", "--width", str(BEAM_WIDTH)], scen, score_beam)}
        for label, what, make, params in methods:
            per[label] = fc.scored(work, what, scen, lambda s, make=make, params=params: score_policy(make, params, s))
        out[name] = per
        print(f"{name} ({len(scen)} scenarios, {time.perf_counter() - t0:.0f} s)", flush=True)
    return out


# --------------------------------------------------------------------------- tables and claims (pure)
def group_tables(res: dict) -> dict:
    """Per set and group of methods (res["methods"][label]["groups"]): over_members of its labels."""
    groups: dict[str, list[str]] = {}
    for label, meta in res["methods"].items():
        for g in meta["groups"]:
            groups.setdefault(g, []).append(label)
    return {name: {g: over_members(res["summary"][name], labels) for g, labels in groups.items()}
            for name in res["summary"]}


def round_table(res: dict) -> list[dict]:
    """Per round: the students' mean P on every set (its argmax at that round, over the runs'
    members), and from metrics.jsonl the validation set's P of the teacher and of the round's
    student (both before an undo), of the student kept (the one its checkpoint holds), and the
    round's wall time (round 0's holds the compilation)."""
    rounds = sorted({int(g.split()[1]) for s in res["groups"].values() for g in s if g.startswith("round ")})
    out = []
    for r in rounds:
        row = {"round": r, "student_p": {name: s[f"round {r}"]["mean_p"] for name, s in res["groups"].items()
                                         if f"round {r}" in s},
               # over every set: the scenarios where the round's argmax lost the target (fig_common.COLLAPSE)
               "collapses": float(sum(s[f"round {r}"]["collapses"] for s in res["groups"].values()
                                      if f"round {r}" in s))}
        for k in ("valid_teacher_p", "valid_student_p", "kept_student_p", "round_wall_s"):
            vals = [np.mean(f[k][i]) for f in res["rounds"].values() for i, rr in enumerate(f["round"])
                    if rr == r and f.get(k) and f[k][i] is not None]
            row[k] = float(np.mean(vals)) if vals else None
        out.append(row)
    return out


def _at_least(what: str, issue: str, group: dict, threshold: float, best: float | None = None) -> dict:
    """A seed mean at `threshold` or above, its worst seed within WORST_SEED; waived (agree None)
    where the best of every method on the set is below the threshold."""
    ours = f"{group['mean_p']:.4f} (seeds {group['min_p']:.4f}-{group['max_p']:.4f}) against {threshold:.4f}"
    if best is not None and best < threshold:
        return fc.claim(what, issue, ours, None, f"waived: the best of every method there is {best:.4f}")
    agree = group["mean_p"] >= threshold and group["min_p"] >= threshold - WORST_SEED
    return fc.claim(what, issue, ours, bool(agree), f"{group['mean_p'] - threshold:+.4f}")


def _anywhere(res: dict, g: str) -> float:
    """A group's mean P over the whole anywhere set (its strata's means, weighted by their size)."""
    names = [n for n in res["groups"] if n.startswith("anywhere_")]
    return float(np.average([res["groups"][n][g]["mean_p"] for n in names], weights=[res["sets"][n] for n in names]))


def claims(res: dict) -> list[dict]:
    """Issue 31's thresholds (module docstring) on res's groups, best_of_methods, per_scenario,
    cost and rounds."""
    g, best, out = res["groups"], res["best_of_methods"], []
    for name in g:
        if name == "paper":
            continue
        greedy, top = g[name]["greedy"]["mean_p"], best[name]["mean_p"]
        need = greedy + HALF_GAP * (top - greedy)
        c = _at_least(f"the argmax closes half the gap from greedy to the best-known plan: {SET_NAMES[name]}",
                      f"greedy {greedy:.4f} -> best of every method {top:.4f}", g[name]["student"], need)
        out.append(c)
    out.append(_at_least("the argmax on the generalist's 256", f">= {ARGMAX_256}", g["generalist_space"]["student"],
                         ARGMAX_256, best["generalist_space"]["mean_p"]))
    out.append(_at_least("the argmax on the paper's scenario", f">= {ARGMAX_PAPER}", g["paper"]["student"],
                         ARGMAX_PAPER, best["paper"]["mean_p"]))
    worst = {name: s["student"]["worst_vs_greedy"] for name, s in g.items()}
    low = min(worst, key=worst.get)
    out.append(fc.claim("no scenario of any set more than 0.03 below greedy (the argmax)", f">= -{BELOW_GREEDY}",
                        f"worst {worst[low]:+.4f} ({SET_NAMES[low]})", worst[low] >= -BELOW_GREEDY))
    out.append(_at_least("the final student's rollout on the generalist's 256", f">= {ROLLOUT_256}",
                         g["generalist_space"]["student_rollout"], ROLLOUT_256, best["generalist_space"]["mean_p"]))
    yard = ("greedy", "beam", "generalist", "generalist_rollout")
    short = [f"{SET_NAMES[n]} (vs {', '.join(y for y in yard if s['student_rollout']['mean_p'] <= s[y]['mean_p'])})"
             for n, s in g.items() if any(s["student_rollout"]["mean_p"] <= s[y]["mean_p"] for y in yard)]
    out.append(fc.claim("the final student's rollout above greedy, beam, the generalist's argmax and its rollout, "
                        "on every set", "above each on every set",
                        "above on every set" if not short else "not above on " + "; ".join(short), not short))
    for where, full, ours in (("the generalist's 256", g["generalist_space"]["student_rollout"]["mean_p"],
                               g["generalist_space"]["student_by_agent"]["mean_p"]),
                              ("the anywhere set", _anywhere(res, "student_rollout"),
                               _anywhere(res, "student_by_agent"))):
        out.append(fc.claim(f"agent by agent within {BY_AGENT_GAP} of the full rollout: {where}",
                            f"|difference| <= {BY_AGENT_GAP}", f"{ours:.4f} against {full:.4f}",
                            abs(ours - full) <= BY_AGENT_GAP, f"{ours - full:+.4f}"))
    for where, c in res.get("cost", {}).items():
        share = c["student_by_agent"] / c["student_rollout"]
        out.append(fc.claim(f"agent by agent at most 40 % of the full rollout's cost: {SET_NAMES[where]}, "
                            f"{c['scenarios']} scenarios after compilation", f"<= {BY_AGENT_COST:.0%}",
                            f"{c['student_by_agent']:.2f} s against {c['student_rollout']:.2f} s: {share:.0%}",
                            share <= BY_AGENT_COST))
    below = []
    for label, meta in res["methods"].items():
        if "student_by_agent" in meta["groups"]:
            base = next(k for k, m in res["methods"].items() if "student" in m["groups"]
                        and (m["run"], m["member"]) == (meta["run"], meta["member"]))
            for name, per in res["per_scenario"].items():
                gap = float(np.min(np.asarray(per[label]["p"]) - np.asarray(per[base]["p"])))
                if gap < -1e-6:
                    below.append(f"{label} on {SET_NAMES[name]} ({gap:+.4f})")
    out.append(fc.claim("agent by agent never below its base policy (the final argmax), on any scenario",
                        "never below", "never below" if not below else "; ".join(below), not below))
    falls, short_runs = [], []
    for run, f in res["rounds"].items():
        t = np.asarray(f["valid_teacher_p"], float)  # [rounds + 1, members]
        if len(t) - 1 < TEACHER_ROUNDS:
            short_runs.append(f"{run} ({len(t) - 1} rounds)")
        drops = np.diff(t, axis=0)
        if drops.size and drops.min() < -TEACHER_NOISE:
            falls.append(f"{run} (by {-drops.min():.4f})")
    ours = "; ".join(p for p in (("falls: " + ", ".join(falls)) if falls else "",
                                 ("fewer than 3 rounds: " + ", ".join(short_runs)) if short_runs else "") if p)
    out.append(fc.claim("the teacher improves: each round's teacher P on the validation set at least the round "
                        f"before's (to {TEACHER_NOISE}), over at least {TEACHER_ROUNDS} rounds", "never falls",
                        ours or "never falls", not falls and not short_runs))
    breached = [f"{SET_NAMES[n]}: {k} {s[k]['breaches_per_episode']:.3f}" for n, s in g.items()
                for k in ("student", "student_by_agent", "student_rollout") if s[k]["breaches_per_episode"] > 0]
    out.append(fc.claim("0 breaches for the final student (argmax and both rollouts), every set and seed", "0",
                        "0" if not breached else "; ".join(breached), not breached))
    return out


def derive(res: dict) -> dict:
    """What the JSON derives from its per-scenario scores: summaries, groups, best of methods,
    the round table and the claims."""
    res["summary"] = {name: {label: fc.summarise(v, per["greedy"], per["beam"]) for label, v in per.items()}
                      for name, per in res["per_scenario"].items()}
    res["groups"] = group_tables(res)
    res["best_of_methods"] = best_of_methods(res)
    res["round_table"] = round_table(res)
    res["claims"] = claims(res)
    return res


def report_lines(res: dict) -> list[str]:
    """What the script prints: per set and group, the mean P (breaches per episode, the median
    scenario against greedy, the collapses: scenarios more than fig_common.COLLAPSE below it),
    then the claims."""
    out = []
    for name, groups in res["groups"].items():
        out.append(f"{SET_NAMES[name]} ({res['sets'][name]} scenarios):")
        for g, x in groups.items():
            out.append(f"  {g:<22} P {x['mean_p']:.4f}  breaches {x['breaches_per_episode']:.3f}  "
                       f"median vs greedy {x['median_vs_greedy']:+.4f}  collapses {x['collapses']:g}")
    return out + [f"{ {True: 'pass', False: 'FAIL', None: 'waived'}[c['agree']]}: {c['claim']}: {c['ours']}"
                  for c in res["claims"]]


COLUMNS = (("greedy", "greedy"), ("beam", f"beam {BEAM_WIDTH}"), ("generalist", "generalist argmax"),
           ("generalist_rollout", "generalist rollout"), ("round 0", "start argmax (round 0)"),
           ("student", "final argmax"), ("student_by_agent", "final by agent"), ("student_rollout", "final rollout"))
DOC_BLOCK = ("<!-- results:improve generated by experiments/improve.py --render-docs; do not edit -->",
             "<!-- /results:improve -->")


def _seeds(res: dict) -> int:
    """The most members any group has: the runs' seeds together."""
    return max(x["members"] for s in res["groups"].values() for x in s.values())


def _cell(x: dict) -> str:
    """A group's mean P, its min-max over the seeds where it has several, and in brackets the
    scenarios lost (over fig_common.COLLAPSE below greedy, a mean over seeds) and breaches per episode."""
    text = f"{x['mean_p']:.4f}"
    if x["members"] > 1:
        text += f" ({x['min_p']:.4f}-{x['max_p']:.4f})"
    notes = [f"{x['collapses']:.3g} lost"] * (x["collapses"] > 0) + [f"{x['breaches_per_episode']:.3f} br."] * (
        x["breaches_per_episode"] > 0)
    return text + (f" [{', '.join(notes)}]" if notes else "")


def markdown_table(res: dict) -> str:
    """The results table of docs/learning.md's generated block: per set, every method's mean P over
    the seeds (COLUMNS), and the best of every method per scenario; then the claims' verdicts."""
    seeds = _seeds(res)
    head = [label for _, label in COLUMNS] + ["best of all"]
    lines = [f"Mean predicted P over {seeds} seed(s) (min-max), flown under separation "
             f"`\"{res.get('separation', 'shield')}\"`; in brackets the scenarios lost (more than "
             f"{fc.COLLAPSE} below greedy's P, a mean over seeds) and breaches per episode "
             f"(`{res.get('command', 'python experiments/improve.py')}`):", "",
             "| set (scenarios) | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    for name, groups in res["groups"].items():
        cells = [_cell(groups[g]) if g in groups else "-" for g, _ in COLUMNS]
        lines.append(f"| {SET_NAMES[name]} ({res['sets'][name]}) | " + " | ".join(cells)
                     + f" | {res['best_of_methods'][name]['mean_p']:.4f} |")
    verdict = {True: "pass", False: "fail", None: "waived"}
    lines += ["", f"Issue 31's thresholds: {sum(c['agree'] is True for c in res['claims'])} of "
              f"{len(res['claims'])} pass:", ""]
    lines += [f"- {verdict[c['agree']]}: {c['claim']}: {c['ours']}" for c in res["claims"]]
    return "\n".join(lines)


README_BLOCK = ("<!-- results:improve-readme generated by experiments/improve.py --render-docs; do not edit -->",
                "<!-- /results:improve-readme -->")


def readme_paragraph(res: dict) -> str:
    """The README's sentences on expert iteration, from res: the network alone and with search on
    the generalist's 256 and on the anywhere set, beside greedy, today's generalist and the best of
    every method, and how many of issue 31's thresholds pass."""
    g, n = res["groups"], _seeds(res)

    def p(name, group):
        x = g[name][group]
        spread = f" ({x['min_p']:.3f}-{x['max_p']:.3f})" if x["members"] > 1 else ""
        return f"{x['mean_p']:.3f}{spread}"

    anywhere = {k: _anywhere(res, k) for k in ("student", "greedy", "generalist", "student_by_agent")}
    breaches = max(s["student"]["breaches_per_episode"] for s in g.values())
    passed = sum(c["agree"] is True for c in res["claims"])
    return (f"Expert iteration (`oc-mappo improve`: the network learns the rollout flown over itself, round after "
            f"round) from random initialisation, {n} seed(s): on the generalist's 256 evaluation scenarios the "
            f"network alone scores {p('generalist_space', 'student')}, against greedy's "
            f"{p('generalist_space', 'greedy')} and today's generalist's {p('generalist_space', 'generalist')}; "
            f"flown agent by agent by the rollout it scores {p('generalist_space', 'student_by_agent')}, and the "
            f"best of every method per scenario {res['best_of_methods']['generalist_space']['mean_p']:.3f}. On the "
            f"`anywhere` evaluation set (every lost-target case on the paper's grid) the network alone scores "
            f"{anywhere['student']:.3f} (greedy {anywhere['greedy']:.3f}, today's generalist "
            f"{anywhere['generalist']:.3f}, agent by agent {anywhere['student_by_agent']:.3f}), at most "
            f"{breaches:.3f} [breaches](docs/glossary.md#breach) an episode on a set. Of issue 31's "
            f"{len(res['claims'])} thresholds, {passed} pass (`experiments/results/improve.json`; the table in "
            f"[docs/learning.md](docs/learning.md)).")


def _write_block(page: Path, block: tuple[str, str], text: str) -> None:
    page_text = page.read_text()
    if block[0] not in page_text or block[1] not in page_text:
        raise SystemExit(f"--render-docs {page}: no block {block[0]} ... {block[1]} there")
    a, b = page_text.index(block[0]) + len(block[0]), page_text.index(block[1])
    page.write_text(page_text[:a] + "\n" + text + "\n" + page_text[b:])


def render_docs(res: dict, page: Path, readme: Path | None = None) -> None:
    """Write markdown_table(res) into `page`'s DOC_BLOCK, and with `readme` readme_paragraph(res)
    into its README_BLOCK."""
    _write_block(page, DOC_BLOCK, markdown_table(res))
    if readme is not None:
        _write_block(readme, README_BLOCK, readme_paragraph(res))


def block_of(text: str, block: tuple[str, str] = DOC_BLOCK) -> str:
    a, b = text.index(block[0]) + len(block[0]), text.index(block[1])
    return text[a:b].strip()


# --------------------------------------------------------------------------- the figure
PLOTTED = {"student": "student (argmax)", "student_by_agent": "student + rollout agent by agent",
           "student_rollout": "student + rollout", "generalist": "today's generalist",
           "generalist_rollout": "today's generalist + rollout", "beam": f"beam {BEAM_WIDTH}"}


def plot(res: dict, path: Path) -> None:
    """Left: per set, each method's mean P less greedy's (min-max over the seeds), and the best of
    every method. Right: the students' P per round on every set, and the teacher's on the
    validation set."""
    plt = fc.pyplot()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 4.2), gridspec_kw={"width_ratios": [3, 2]})
    names = list(res["groups"])
    x = np.arange(len(names))
    for j, (g, label) in enumerate(PLOTTED.items()):
        greedy = np.array([res["groups"][n]["greedy"]["mean_p"] for n in names])
        s = [res["groups"][n][g] for n in names]
        mean = np.array([v["mean_p"] for v in s]) - greedy
        err = [mean - (np.array([v["min_p"] for v in s]) - greedy), np.array([v["max_p"] for v in s]) - greedy - mean]
        ax.errorbar(x + (j - 3) * 0.1, mean, yerr=err, fmt="os^v*x"[j], ms=4, capsize=2, label=label)
    ax.scatter(x + 0.35, [res["best_of_methods"][n]["mean_p"] - res["best_of_methods"][n]["greedy_mean_p"]
                          for n in names], marker="_", s=120, color="k", label="best of every method, per scenario")
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(x, [SET_NAMES[n] for n in names], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("mean P - greedy's")
    ax.legend(fontsize=7, frameon=False)
    rows = res["round_table"]
    rounds = [r["round"] for r in rows]
    for n in names:
        ax2.plot(rounds, [r["student_p"].get(n, np.nan) for r in rows], marker=".", lw=1, label=SET_NAMES[n])
    ax2.plot(rounds, [r["valid_teacher_p"] for r in rows], "k--", lw=1.5, label="teacher (validation set)")
    ax2.plot(rounds, [r["kept_student_p"] for r in rows], "k:", lw=1.5, label="student kept (validation set)")
    ax2.set_xticks(rounds)
    ax2.set_xlabel("round")
    ax2.set_ylabel("student's P (argmax), mean over seeds")
    ax2.legend(fontsize=6, frameon=False, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", action="append", default=[], help="a finished `oc-mappo improve` run (repeatable: "
                    "the seeds)")
    ap.add_argument("--generalist", default=str(fc.ROOT / "pretrained" / "generalist"),
                    help="today's generalist (a training run directory)")
    ap.add_argument("--smoke", action="store_true", help="4 scenarios per set (a check that the script runs)")
    ap.add_argument("--cost-scenarios", type=int, default=16, metavar="N",
                    help="scenarios of the 256 and of the anywhere set on which the two rollouts are timed")
    ap.add_argument("--separation", choices=("shield", "shield-ahead"), default="shield",
                    help="the shield rule every set is flown under (docs/model.md; default: shield)")
    fc.add_work(ap, fc.WORK)
    ap.add_argument("--out", default=str(fc.RESULTS / "improve.json"), help="the JSON (the PNG beside it)")
    ap.add_argument("--rederive", action="store_true",
                    help="measure nothing: recompute the tables and claims of --out's JSON and redraw its figure")
    ap.add_argument("--render-docs", metavar="PAGE", nargs="?", const=str(fc.ROOT / "docs" / "learning.md"),
                    help="measure nothing: write --out's table and claims into PAGE's generated block (default: "
                         "docs/learning.md), and its paragraph into the README's")
    args = ap.parse_args(argv)
    fc.check_paths(args, args.out)
    if args.render_docs:
        render_docs(derive(files.read_json(args.out)), Path(args.render_docs), fc.ROOT / "README.md")
        print(f"wrote the results blocks of {args.render_docs} and README.md")
        return 0
    if args.rederive:
        res = derive(files.read_json(args.out))
        fc.write_results(args.out, res)
        plot(res, Path(args.out).with_suffix(".png"))
        print("\n".join(report_lines(res)))
        return 0
    if not args.run:
        ap.error("--run: give at least one finished improve run")
    if args.cost_scenarios < 1:
        ap.error(f"--cost-scenarios: must be >= 1, got {args.cost_scenarios}")
    t_start = time.perf_counter()
    runs = [finished(Path(r), "run") for r in args.run]
    gen = finished(Path(args.generalist), "generalist")
    sets = scenario_sets(4 if args.smoke else None, args.separation)
    res = {"command": fc.command("improve.py", argv), "machine": machine(), "beam_width": BEAM_WIDTH,
           "separation": args.separation,
           "outside_seed": fc.OUTSIDE_SEED, "sets": {k: len(v) for k, v in sets.items()},
           "generalist": str(gen), "runs": {}, "methods": {"greedy": {"groups": ["greedy"]},
                                                           "beam": {"groups": ["beam"]}},
           "per_scenario": {}, "rounds": {}}
    fixed = today_methods(gen, res["methods"])
    students, first = [], []
    for run in runs:
        cfg = files.read_json(run / "config.json")
        if "improve" not in cfg:
            raise SystemExit(f"--run {run}: not an improve run (its config.json has no improve settings)")
        res["runs"][run.name] = {"path": str(run), "improve": cfg["improve"],
                                 "improved_from": cfg.get("improved_from"),
                                 "wall_s": files.read_json(run / "summary.json").get("wall_s")}
        res["rounds"][run.name] = round_figures(run)
        for label, meta, make, params, step in student_methods(run):
            res["methods"][label] = meta
            if run == runs[0] and meta["member"] == 0 and meta["groups"][0] in ("student_rollout", "student_by_agent"):
                first.append((meta["groups"][0], make, params))  # the two rollouts' cost, timed below
            students.append((label, [label, "--run", str(run), "--summary", digest(run), "--step", str(step)],
                             make, params))
    res["per_scenario"] = score_sets(args.work, sets, fixed + students)
    # the two rollouts' cost, member 0 of the first run, side by side
    k = args.cost_scenarios
    per_stratum = max(1, k // len(ANYWHERE))
    for name, scen in (("generalist_space", sets["generalist_space"][:k]),
                       ("anywhere", [s for a in ANYWHERE for s in sets[f"anywhere_{a}"][:per_stratum]])):
        res.setdefault("cost", {})[name] = {**cost(scen, first), "scenarios": len(scen)}
    derive(res)
    res["wall_s"] = time.perf_counter() - t_start
    res["machine"]["load_average_end"] = list(os.getloadavg())
    fc.write_results(args.out, res)
    plot(res, Path(args.out).with_suffix(".png"))
    print("\n".join(report_lines(res)))
    print(f"wrote {args.out} ({res['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

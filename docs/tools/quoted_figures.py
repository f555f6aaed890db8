"""One source for every number the pages quote: the committed JSON.

    python docs/tools/quoted_figures.py            # rewrite the generated blocks (the README's cost table)
    python docs/tools/quoted_figures.py --check    # list the quotes that differ from their source

Two kinds of figure:
- generated blocks (`<!-- costs:figures ... -->`): written here from the JSON, checked for staleness;
- quoted figures in prose: FIGURES below, each with its source (a committed JSON, or a run directory
  the repo ships) and the places that quote it. A quote is a regular expression whose one group is
  the figure as the page prints it; every match on that page must equal the source's value.
STALE lists figures that were superseded and must not come back. tests/test_quoted_figures.py
runs all of it, so a figure changed in one place only fails there.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[2]
RESULTS = "experiments/results"


def load(path: str):
    return json.loads((ROOT / path).read_text())


def last_record(path: str) -> dict:
    """The last line of a metrics.jsonl."""
    return json.loads((ROOT / path).read_text().strip().splitlines()[-1])


def f3(x: float) -> str:
    return f"{x:.3f}"


def f4(x: float) -> str:
    return f"{x:.4f}"


def minutes(seconds: float) -> str:
    return f"{seconds / 60:.0f}"


# ------------------------------------------------------------------ the quoted figures

@dataclass(frozen=True)
class Figure:
    name: str
    source: str                       # the committed file the value comes from
    value: Callable[[], str]          # the figure as the pages print it
    quotes: tuple[tuple[str, str], ...]  # (page, regex with one group: the figure as quoted there)


def _planning_members() -> list[float]:
    entries = load(f"{RESULTS}/planning.json")["lookahead"]["entries"]
    return [e for e in entries if e["k"] == 0][0]["p_members"]


def _planning_end() -> dict:
    return [e for e in load(PLANNING)["lookahead"]["entries"] if e["k"] == "end"][0]


def _gen(set_name: str, method: str, key: str = "mean_p") -> float:
    return load(f"{RESULTS}/generalist.json")["summary"][set_name][method][key]


def _gen_seed_minutes() -> str:
    run = load(f"{RESULTS}/generalist.json")["runs"]["gen600_s12"]
    return minutes(run["wall_s"] / 2)  # two members trained together


def _worst_rollout_vs_greedy() -> str:
    s = load(f"{RESULTS}/generalist.json")["summary"]["space"]
    worst = min(v["worst_vs_greedy"] for k, v in s.items() if k.endswith("+ rollout to the end"))
    return f3(-worst)


def _bench(*keys):
    d = load("docs/bench/bench_all_cpu2.json")
    for k in keys:
        d = d[k]
    return d


def _ga_rows(mode: str) -> dict:
    return [r for r in _bench("ga", "rows") if r["mode"] == mode][0]


PLANNING = f"{RESULTS}/planning.json"
GENERALIST = f"{RESULTS}/generalist.json"
README_RESULTS = f"{RESULTS}/readme_results.json"
BENCH = "docs/bench/bench_all_cpu2.json"
DEVICES = f"{RESULTS}/devices_speedup.json"

FIGURES: tuple[Figure, ...] = (
    Figure("the paper preset's 3 seeds, argmax P", PLANNING,
           lambda: " / ".join(f4(p) for p in _planning_members()),
           (("docs/planners.md", r"\| 0 \(the argmax\) \| \| 0\.\d+ \| ([\d. /]+?) \|"),
            ("docs/learning.md", r"argmax P ([\d. /]+?) \(`experiments/results/planning\.json`"),
            ("docs/costs.md", r"argmax P ([\d. /]+?) over the 3 members"),
            ("docs/performance.md", r"gives argmax P ([\d. /]+?)\s+\("),
            ("pretrained/README.md", r"predicted P ([\d. /]+?), with no separation breach"))),
    Figure("the paper preset's 3-seed run, training wall time (s)", "pretrained/paper/metrics.jsonl",
           lambda: f"{last_record('pretrained/paper/metrics.jsonl')['wall_s']:.0f}",
           (("docs/costs.md", r"3 members: (\d+) s of training"),
            ("docs/learning.md", r"(\d+) s of training for the 3 members"),
            ("pretrained/README.md", r"took (\d+) s\s+of training"))),
    Figure("a generalist seed's training time (min)", GENERALIST, _gen_seed_minutes,
           (("README.md", r"A seed of it trains in\s+(\d+) minutes"),
            ("docs/learning.md", r"(\d+) minutes per seed"),
            ("pretrained/README.md", r"(\d+) minutes per seed"))),
    Figure("a generalist seed's env-steps/s", GENERALIST,
           lambda: f"{load(GENERALIST)['runs']['gen600_s12']['env_steps_per_s']:,.0f}",
           (("README.md", r"4\.6 M env-steps at ([\d,]+) env-steps/s"),)),
    Figure("the generalist's rollout algorithm on its space, mean over 3 seeds", GENERALIST,
           lambda: f3(_gen("space", "rollout")),
           (("README.md", r"rollout algorithm \(`--lookahead end`\) it scores (0\.\d+)"),)),
    Figure("the generalist's argmax on its space, mean over 3 seeds", GENERALIST,
           lambda: f3(_gen("space", "generalist")),
           (("README.md", r"by\s+its argmax \((0\.\d+) over 3 seeds\)"),)),
    Figure("the beam on the generalist's space", GENERALIST, lambda: f3(_gen("space", "beam")),
           (("README.md", r"above the beam's (0\.\d+) and greedy's"),
            ("pretrained/README.md", r"the width-64 beam (0\.\d+)"))),
    Figure("greedy on the generalist's space", GENERALIST, lambda: f3(_gen("space", "greedy")),
           (("README.md", r"and greedy's (0\.\d+),\s+with"),
            ("pretrained/README.md", r"greedy\s+(0\.\d+) and the width-64 beam"))),
    Figure("the rollout algorithm's worst scenario below greedy, over the 3 seeds", GENERALIST,
           _worst_rollout_vs_greedy,
           (("README.md", r"no scenario more than (0\.\d+) below greedy"),)),
    Figure("the shipped generalist's rollout algorithm on its space", GENERALIST,
           lambda: f3(_gen("space", "generalist[0] + rollout to the end")),
           (("pretrained/README.md", r"`--lookahead end`, the\s+rollout algorithm[\s\S]{0,200}?scores (0\.\d+)"),)),
    Figure("the shipped generalist's lookahead K=8 M=3 on its space", GENERALIST,
           lambda: f3(_gen("space", "generalist[0] + lookahead K=8 M=3")),
           (("pretrained/README.md", r"--candidates 3 --out runs/space_lookahead`\s+scores (0\.\d+)"),)),
    Figure("the GA's P, seeds 0-2", README_RESULTS,
           lambda: ", ".join(f3(p) for p in load(README_RESULTS)["ga"]["p"]),
           (("docs/costs.md", r"P = ([\d., ]+?) for seeds 0-2"),)),
    Figure("the best-known plan on the paper's scenario among the generalist table's methods", GENERALIST,
           lambda: f4(load(GENERALIST)["best_of_methods"]["paper"]["mean_p"]),
           (("docs/learning.md", r"best-known plan of that table, (0\.\d+)"),)),
    Figure("the paper run's rollout algorithm, mean over 3 seeds", PLANNING,
           lambda: f4(_planning_end()["p"]),
           (("docs/planners.md", r"\| end \(the rollout algorithm\) \| 27 \| \*\*(0\.\d+)\*\*"),
            ("docs/planners.md", r"The rollout algorithm finds (0\.\d+), every seed"))),
    Figure("the paper run's rollout algorithm, seeds' range", PLANNING,
           lambda: "-".join(f3(x) for x in (min(_planning_end()["p_members"]), max(_planning_end()["p_members"]))),
           (("README.md", r"every seed at (0\.\d+-0\.\d+) \(the table's JSON\)"),)),
    Figure("the generalist's rollout algorithm on its space, mean over 3 seeds (4 digits)", GENERALIST,
           lambda: f4(_gen("space", "rollout")),
           (("docs/learning.md", r"it is the best method on every set\*\*, every seed: (0\.\d+) on the"),)),
    Figure("the shipped generalist's argmax on its space", GENERALIST,
           lambda: f3(_gen("space", "generalist[0]")),
           (("pretrained/README.md", r"where its argmax scores (0\.\d+)"),)),
    Figure("training on 1 forced host device, median env-steps/s", DEVICES,
           lambda: f"{load(DEVICES)['median']['1']:,.0f}",
           (("docs/howto/long-runs.md", r"median block ([\d,]+) env-steps/s on 1\s+device against"),)),
    Figure("training on 2 forced host devices, median env-steps/s", DEVICES,
           lambda: f"{load(DEVICES)['median']['2']:,.0f}",
           (("docs/howto/long-runs.md", r"device against ([\d,]+) on 2 \("),)),
    Figure("env-steps/s at N=768", BENCH, lambda: f"{_bench('env', 'steps_per_s_768') / 1e3:.0f} k",
           (("docs/costs.md", r"\| `env\.steps_per_s_768` \| (\d+ k) env-steps/s"),
            ("docs/performance.md", r"N = 768: (\d+ k) env-steps/s"))),
    Figure("the GA's median wall (s), bench", BENCH, lambda: f"{_ga_rows('jax')['wall_s']:.1f}",
           (("docs/costs.md", r"\| `ga\.table3_s` \| (\d+\.\d) s"),)),
    Figure("PyGAD's median wall (s), bench", BENCH, lambda: f"{_ga_rows('pygad_batch')['wall_s']:.1f}",
           (("docs/costs.md", r"same budget and fitness: (\d+\.\d) s"),)),
)

# superseded figures: (page regex, why it must not come back)
STALE: tuple[tuple[str, str], ...] = (
    (r"0\.935, 0\.933, 0\.922", "an older 3-seed paper run; the committed one is planning.json's"),
    (r"\b559 s\b", "an older 3-seed paper run's wall; the committed one is pretrained/paper/metrics.jsonl's"),
    (r"about 30 alone", "no committed measurement; a generalist seed's time is generalist.json's"),
    (r"about 14 minutes", "the run's training time is pretrained/paper/metrics.jsonl's, in seconds"),
    (r"20\.2 s with batched", "PyGAD's batched time is the bench JSON's"),
)

SCANNED = ("README.md", "pretrained/README.md", "experiments/README.md")


def scanned_pages() -> list[Path]:
    return [ROOT / p for p in SCANNED] + sorted(p for p in (ROOT / "docs").rglob("*.md"))


def plain(text: str) -> str:
    """The page as read: a link is its text (a glossary link inside a quote does not hide it)."""
    return re.sub(r"(?<!!)\[([^\]]*)\]\([^)\s]+\)", r"\1", text)


def mismatches() -> list[str]:
    """Every quote that is missing from its page or differs from its source."""
    bad = []
    for fig in FIGURES:
        want = fig.value()
        for page, pattern in fig.quotes:
            found = re.findall(pattern, plain((ROOT / page).read_text()))
            if not found:
                bad.append(f"{page}: no quote of {fig.name!r} (pattern {pattern!r}); its source says {want}")
            for got in found:
                if got.strip() != want:
                    bad.append(f"{page}: {fig.name} is {got.strip()}, its source {fig.source} says {want}")
    for path in scanned_pages():
        for pattern, why in STALE:
            if re.search(pattern, path.read_text()):
                bad.append(f"{path.relative_to(ROOT)}: {pattern!r} is back ({why})")
    return bad


# ------------------------------------------------------------------ the cost of every figure

def _run_key(path: str) -> str:
    """A training run's identity across figures: its last two path components (the scripts' cache)."""
    return "/".join(Path(path).parts[-2:])


FIG_ROWS = (("Fig. 6", "fig06_oc_vs_sparse"), ("Fig. 7", "fig07_predicted_vs_mc"), ("Fig. 8", "fig08_envs_fixed"),
            ("Fig. 9", "fig09_envs_various"), ("Fig. 10", "fig10_d3qn_vs_mappo"),
            ("Figs. 11-12", "fig11_12_offsets_heatmap"), ("beyond the paper", "fig_beyond_paper"))


def cost_rows() -> list[tuple[str, str, float, float, str]]:
    """(what, command, training s, the script's own s, source), each training run counted once."""
    rows, seen = [], set()
    paper = last_record("pretrained/paper/metrics.jsonl")["wall_s"]
    gen = load(GENERALIST)
    rows.append(("`pretrained/paper` (3 seeds; the README's OC-MAPPO rows)",
                 "`oc-mappo train --preset paper --num-seeds 3 --out runs/paper3`", paper, 0.0,
                 "pretrained/paper/metrics.jsonl"))
    rows.append(("`pretrained/generalist` (one seed, 600 updates)",
                 "`oc-mappo train --preset generalist --num-updates 600 --log-every 20 --out runs/gen600`",
                 last_record("pretrained/generalist/metrics.jsonl")["wall_s"], 0.0,
                 "pretrained/generalist/metrics.jsonl"))
    rows.append(("the generalist's seeds 1-2",
                 "`oc-mappo train --preset generalist --num-updates 600 --log-every 20 --num-seeds 2 --seed 1 "
                 "--out runs/gen600_s12`", gen["runs"]["gen600_s12"]["wall_s"], 0.0, GENERALIST))
    rr = load(README_RESULTS)
    rows.append(("the README's results table", f"`{rr['command']}`", 0.0, rr["wall_s"], README_RESULTS))
    pl = load(PLANNING)
    rows.append(("planners.md's beam and lookahead tables", "`python experiments/planning.py --run runs/paper3`",
                 0.0, pl["wall_s"] + pl["lookahead"]["wall_s"], PLANNING))
    for label, name in FIG_ROWS:
        d = load(f"{RESULTS}/{name}.json")
        train = 0.0
        for key, path in d.get("runs", {}).items():
            run = _run_key(path)
            wall = d.get("runs_wall_s", {}).get(key)
            if run not in seen and isinstance(wall, (int, float)):
                seen.add(run)
                train += wall
        command = re.sub(r"--generalist \S+ --generalist \S+", "--generalist pretrained/generalist "
                         "--generalist runs/gen600_s12", d["command"])
        rows.append((label, f"`{command}`", train, d["wall_s"], f"{RESULTS}/{name}.json"))
    rows.append(("the generalist's table", "`python experiments/generalist.py --run pretrained/generalist "
                 "--run runs/gen600_s12 --propose greedy --to-end`", 0.0,
                 gen["wall_s"] + gen.get("reused_from", {}).get("wall_s", 0.0), GENERALIST))
    for label, name in (("the learning aids' ablation", "ablation_quick"), ("scaling", "scaling")):
        d = load(f"{RESULTS}/{name}.json")
        rows.append((label, f"`{d['command']}`" if d.get("command") else f"`python experiments/{name}.py`", 0.0,
                     d["wall_s"], f"{RESULTS}/{name}.json"))
    return rows


def _clone_paths(command: str) -> str:
    """A recorded command with the machine's own directories (a temp or work folder) named as a
    clone's runs/ folder, so that it runs from a clone."""
    return re.sub(r"/(?:tmp|work|root|home)/\S*?([\w.-]+)(?=[\s`]|$)", r"runs/\1", command)


def cost_table() -> str:
    rows = cost_rows()
    lines = ["Wall times on 2 CPU cores, most of them shared with other jobs, as each JSON recorded them. A",
             "training run that several figures use (the scripts reuse it) is counted once, under the first.", "",
             "| what | command | training runs | the script itself | from |", "|---|---|---|---|---|"]
    for what, cmd, train, own, src in rows:
        t = f"{train / 60:.0f} min" if train else "-"
        o = f"{own / 60:.1f} min" if own >= 3 else "-"
        lines.append(f"| {what} | {_clone_paths(cmd)} | {t} | {o} | `{src}` |")
    total = sum(r[2] + r[3] for r in rows)
    lines.append(f"| **all of it** | | | **{total / 3600:.1f} h** | |")
    return "\n".join(lines)


BLOCKS = {("README.md", "costs:figures"): cost_table}


def block(text: str, tag: str) -> str:
    m = re.search(rf"<!-- {re.escape(tag)} [^\n]*-->\n(.*?)<!-- /{re.escape(tag)} -->", text, re.S)
    if m is None:
        raise ValueError(f"no <!-- {tag} --> block")
    return m.group(1).strip()


def write_blocks() -> None:
    for (page, tag), make in BLOCKS.items():
        path = ROOT / page
        text = path.read_text()
        start = re.search(rf"<!-- {re.escape(tag)} [^\n]*-->\n", text)
        end = text.index(f"<!-- /{tag} -->")
        path.write_text(text[:start.end()] + make() + "\n" + text[end:])


def stale_blocks() -> list[str]:
    return [f"{page}: the {tag} block is stale: python docs/tools/quoted_figures.py"
            for (page, tag), make in BLOCKS.items() if block((ROOT / page).read_text(), tag) != make().strip()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="list what differs from its source; write nothing")
    args = ap.parse_args(argv)
    if not args.check:
        write_blocks()
    bad = stale_blocks() + mismatches()
    print("\n".join(bad) or "every quoted figure agrees with its source")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

"""The experiments library: what every script in experiments/ shares, defined once here.

- `oc`, the one way a script runs `oc-mappo`, and `cached`, the one run cache: a directory under
  the work folder is reused when its key (the `oc-mappo` command, or a key of work done in this
  process) is the same and it is finished (its summary.json written);
- the yardsticks, computed in this process (`yardsticks`): greedy (3-step lookahead, closed loop)
  and the beam search at BEAM_WIDTH per scenario, the best-known plan, on a learner's own
  evaluation scenarios, with the in-process scorers behind them (`score_policy`, `score_planner`,
  `score_beam`, `score_plans`, `learned`): each returns {"p", "breaches", "shielded"} per scenario,
  on the predicted P of the exact belief (the trajectory's true detection probability: no walk
  noise, so methods compare scenario by scenario);
- the scenario generators: `square_starts` (target starts in a square, on scenarios.spread_starts) and
  the generalist's sets (`generalist_sets`: its 256, the paper's scenario, three sets outside it);
- the per-scenario score store (`scored`, in the run cache) and the tables on it (`summarise`,
  `over_members`, `best_of_methods`);
- the results writer (`write_results`, `write` for a figure): paths recorded relative to the repo;
  one outside it is refused when the results go into the repo;
- the figure scripts' parser and scales, seed bands and claims.

Each figure script writes experiments/results/<figure>.png and <figure>.json; the JSON holds the
configs, seeds, commands, wall time and load average, and a "claims" list (the paper's claim, our
figure, agree or not) that experiments/make_readme.py turns into experiments/README.md.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import re
import shutil
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results"
WORK = HERE / "runs" / "experiments"
BEAM_WIDTH = 64  # the beam search's width wherever it is a yardstick (docs/planners.md: width against P)
# a scenario this far below greedy's P is one where the policy lost the target, not one it flew a
# little worse: an argmax's mean gap to greedy is a few of these beside a small median gap
COLLAPSE = 0.1


SCALE_HELP = {"default": "the quick preset on a budget for 2 CPU cores",
              "paper-cpu": "the paper's scenario (32x32, 3 UAVs, 60 steps) at 3 seeds, on budgets that fit 2 CPU cores",
              "paper": "the paper's sizes and seed counts (an accelerator)",
              "smoke": "a tiny budget that only checks the script runs (CI)"}


def parser(doc: str, default_wall: str, scales=("default", "paper-cpu", "paper", "smoke")) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=doc, epilog=f"default budget: {default_wall}",
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scale", choices=tuple(scales), default="default",
                    help="; ".join(f"{k}: {SCALE_HELP[k]}" for k in scales))
    ap.add_argument("--seeds", type=int, default=None, help="seeds per learner, vmapped (default: the scale's)")
    ap.add_argument("--updates", type=int, default=None, help="training updates per run (default: the scale's)")
    add_work(ap, WORK)
    ap.add_argument("--out-dir", default=str(RESULTS), help="figure and JSON (default: experiments/results)")
    return ap


def parse(ap: argparse.ArgumentParser, argv, scales: dict) -> tuple[argparse.Namespace, dict, float]:
    """A figure script's flags -> (args, a copy of its scale's settings, the start time for its wall
    time), having said what the scale is about to cost where the scale knows it."""
    args = ap.parse_args(argv)
    check_paths(args, args.out_dir)
    sc = dict(scales[args.scale])
    if "expect" in sc:
        expect(sc["expect"])
    return args, sc, time.time()


def budget(args, sc: dict) -> tuple[int, int]:
    """(seeds, updates) of a learner: the flags', else the scale's (seeds checked)."""
    seeds, updates = args.seeds or sc["seeds"], args.updates or sc["updates"]
    check_seeds(seeds)
    return seeds, updates


def train_flags(sc: dict, updates: int) -> list[str]:
    """A scale's training flags for a run of `updates`: its evaluation every log_every updates, at most."""
    return ["--log-every", str(min(sc["log_every"], updates)), *sc["extra"]]


def add_work(ap: argparse.ArgumentParser, default: Path) -> None:
    ap.add_argument("--work", default=str(default), help="training and evaluation runs, reused when the command is "
                    f"the same (default: {Path(default).relative_to(ROOT)}, git-ignored)")


# --scale smoke: every training run small and of one shape, so the CI smoke test compiles little
SMOKE_ENV = ["--max-steps", "12"]
SMOKE_TRAIN = [*SMOKE_ENV, "--num-envs", "8", "--rollout-steps", "12", "--num-minibatches", "2", "--eval-envs", "4",
               "--eval-walks", "20", "--hidden", "16"]


def scenario_flags(sc: dict) -> list[str]:
    """The scenario flags among a scale's training flags (what an eval of the same scenario needs)."""
    return SMOKE_ENV if sc.get("extra") == SMOKE_TRAIN else []


def config(run: Path) -> dict:
    return json.loads((Path(run) / "config.json").read_text())


def summary(run: Path) -> dict:
    return json.loads((Path(run) / "summary.json").read_text())


def check_seeds(n: int) -> None:
    if n < 1:
        raise SystemExit(f"--seeds: must be >= 1, got {n}")
    if n < 3:
        print("note: fewer than 3 seeds is an anecdote, not a learning figure", file=sys.stderr)


def expect(what: str) -> None:
    """Say what a script is about to cost before it starts (the figures come from its runs' JSON)."""
    print(f"expected: {what}", flush=True)


# --------------------------------------------------------------------------- oc-mappo and the run cache
def oc(argv: list[str]) -> None:
    """Run `oc-mappo ARGV` in this process; a failure stops the script in one line."""
    from oc_mappo_jax.cli.main import main

    print("+ oc-mappo " + " ".join(argv), flush=True)
    rc = main(argv)
    if rc != 0:
        raise SystemExit(f"oc-mappo {argv[0]} failed with exit code {rc}")


def canonical(argv: list[str]) -> tuple:
    """A command as (subcommand, {flag: last value}), so the same settings in another order (or a
    flag given twice, where the last one counts) are the same command."""
    flags, i = {}, 1
    while i < len(argv):
        if i + 1 < len(argv) and not argv[i + 1].startswith("--"):
            flags[argv[i]] = argv[i + 1]
            i += 2
        else:
            flags[argv[i]] = True
            i += 1
    flags.pop("--no-progress", None)  # where the progress line goes changes nothing in the run
    return argv[0], sorted(flags.items())


def cached(work: str | Path, name: str, argv: list[str], make=None) -> Path:
    """The directory made by `oc-mappo ARGV --out WORK/NAME` (or, with `make`, by make(WORK/NAME) in
    this process, ARGV then only its key), unless a directory under WORK already holds a finished
    one (summary.json written) of the same key (its command.json, compared by `canonical`)."""
    for stamp in sorted(Path(work).glob("**/command.json")):
        if (stamp.parent / "summary.json").is_file() and canonical(json.loads(stamp.read_text())) == canonical(argv):
            print(f"= reusing {stamp.parent}", flush=True)
            return stamp.parent
    out = Path(work) / name
    if out.exists():
        shutil.rmtree(out)
    if make is None:
        oc([*argv, "--out", str(out)])
    else:
        out.mkdir(parents=True)
        make(out)
    (out / "command.json").write_text(json.dumps(argv))
    return out


def train(work, name: str, preset: str, seeds: int, updates: int, extra: list[str] = ()) -> Path:
    return cached(work, name, ["train", "--preset", preset, "--num-seeds", str(seeds), "--num-updates", str(updates),
                               *extra])


# --------------------------------------------------------------------------- in-process scoring
def score_policy(make, args, scenarios: list) -> dict:
    """`make(args, argmax)`'s argmax policy, one episode per scenario."""
    import jax

    from oc_mappo_jax.evaluate import evaluate_policy

    ev = evaluate_policy(scenarios, make, args, num_episodes=1, num_walks=1, key=jax.random.PRNGKey(0),
                         with_mc=False)
    return {"p": ev.predicted.tolist(), "breaches": ev.violations.tolist(), "shielded": ev.shielded.tolist()}


_PLANNERS: dict = {}  # (name, the scenarios' static fields) -> make: one compile for every set of those shapes


def score_planner(name: str, scenarios: list) -> dict:
    """A classic planner by name ('greedy', 'lawnmower'), closed loop."""
    from oc_mappo_jax.planners import get_policy
    from oc_mappo_jax.scenarios import STATIC_FIELDS

    d = scenarios[0].to_dict()
    key = (name, json.dumps({k: d[k] for k in STATIC_FIELDS if k in d}, sort_keys=True, default=str))
    if key not in _PLANNERS:
        policy = get_policy(name, scenarios[0])
        _PLANNERS[key] = lambda a, argmax: policy
    return score_policy(_PLANNERS[key], None, scenarios)


def score_beam(scenarios: list, width: int = BEAM_WIDTH, merge: bool = True) -> dict:
    """The beam search's plan per scenario, flown and scored."""
    from oc_mappo_jax.scenarios import stack
    from oc_mappo_jax.planners.beam import beam_search_batch

    batch = stack(scenarios)
    plans, _ = beam_search_batch(batch, width, merge)
    return _flown(batch, plans)


def score_plans(scenarios: list, plans) -> dict:
    """Fixed plans [S, T, U], one per scenario (e.g. the GA's), flown open loop."""
    import jax.numpy as jnp

    from oc_mappo_jax.scenarios import stack

    return _flown(stack(scenarios), jnp.asarray(plans, jnp.int32))


def _flown(batch, plans) -> dict:
    p, breaches, shielded = _fly()(batch, plans)
    return {"p": np.asarray(p).tolist(), "breaches": np.asarray(breaches).tolist(),
            "shielded": np.asarray(shielded).tolist()}


@functools.cache
def _fly():
    """-> jitted (scenarios [S], plans [S, T, U]) -> (P, breaches, shielded steps) [S]: one compile
    per shape, where the same calls op by op compile each of their ~100 operations on their own."""
    import jax
    import jax.numpy as jnp

    from oc_mappo_jax.env import detection_probability, rollout

    def fly(batch, plans):
        traj = jax.vmap(rollout)(batch, plans)
        return jax.vmap(detection_probability)(traj), jnp.sum(traj.violations, -1), jnp.sum(traj.shielded, -1)

    return jax.jit(fly)


def learned(run: Path, lookahead: tuple[int, int] = (0, 0), propose: str | None = None, to_end: bool = False,
            by_agent: bool = False, step: int | None = None):
    """-> (config, [(label, make, params)] of every member of a run directory: its argmax policy and,
    with lookahead = (K, M), K >= 1, also that policy flown with a lookahead of K steps over M
    candidates and its own critic (planners/lookahead.py), last checkpoint (with `step`, that
    one); with `propose`, a classic planner by name, also that lookahead with the planner's joint
    action as one more candidate; with `to_end`, also the rollout algorithm: the lookahead to the
    episode's end over every joint action; with `by_agent`, also the rollout agent by agent)."""
    from oc_mappo_jax.agents.mappo import make_policy_fns
    from oc_mappo_jax.planners import get_policy
    from oc_mappo_jax.training.loop import load_run
    from oc_mappo_jax.training.report import lookahead_args, take_member

    run = Path(run)
    config, algo, (state, _), meta = load_run(run, step)
    params, n = algo.policy_params(state), len(meta["labels"])
    out = [(f"{run.name}[{i}]", algo.make_policy, take_member(params, i)) for i in range(n)]
    k, m = lookahead
    specs = []  # (label's tail, K, M, proposing planner's name or None)
    if k:
        specs.append((f" + lookahead K={k} M={m}", k, m, None))
        if propose:
            specs.append((f" + lookahead K={k} M={m} + {propose}", k, m, propose))
    if to_end:
        specs.append((" + rollout to the end", "end", 0, None))
    if by_agent:
        specs.append((" + rollout agent by agent", "end-by-agent", 0, None))
    if specs:
        _, _, logits_fn, value_fn = make_policy_fns(config)
    for tag, k_, m_, name in specs:
        proposer = get_policy(name, config.env) if name else None
        make = functools.partial(_lookahead_make, logits_fn, value_fn, k_, m_, proposer)
        out += [(f"{run.name}[{i}]{tag}", make, lookahead_args(state, i)) for i in range(n)]
    return config, out


def _lookahead_make(logits_fn, value_fn, k, m, proposer, args, argmax):
    """make(args, argmax) of a lookahead member (argmax is moot: the lookahead is deterministic)."""
    from oc_mappo_jax.planners.lookahead import lookahead_policy

    return lookahead_policy(logits_fn, value_fn, args, k=k, candidates=m, propose=proposer)


# --------------------------------------------------------------------------- the yardsticks
def evaluation_scenarios(run: Path) -> list:
    """A training run's own evaluation scenarios (those its summary's P is measured on)."""
    from oc_mappo_jax.env import EnvParams
    from oc_mappo_jax.scenarios import default_scenarios

    c = config(run)["train"]
    return default_scenarios(EnvParams.from_dict(c["env"]), c["target_spread"], c["scenario_space"])


def yardsticks(work, run: Path) -> dict:
    """The planners' mean predicted P on a learner's evaluation scenarios, in this process: greedy
    and the beam search at BEAM_WIDTH per scenario, the best-known plan -> {"greedy", "beam",
    "best_known"} (best-known: the better of the two). Kept in the run cache under WORK/yardsticks/,
    keyed by the scenarios' base, spread and space. A training run's summary already holds them (its
    report scored the same planners on the same scenarios): read there where it does."""
    made = summary(run).get("yardsticks", {}) if (Path(run) / "summary.json").is_file() else {}
    if "greedy" in made and made.get("beam", {}).get("width") == BEAM_WIDTH:
        g, b = made["greedy"]["detection_prob_predicted"], made["beam"]["detection_prob_predicted"]
        return {"greedy": g, "beam": b, "best_known": max(g, b)}
    c = config(run)["train"]
    key = ["yardsticks", "--env", json.dumps(c["env"], sort_keys=True), "--target-spread", str(c["target_spread"]),
           "--space", c["scenario_space"], "--beam-width", str(BEAM_WIDTH)]

    def measure(out: Path) -> None:
        scen = evaluation_scenarios(run)
        y = {"greedy": float(np.mean(score_planner("greedy", scen)["p"])),
             "beam": float(np.mean(score_beam(scen)["p"])), "scenarios": len(scen)}
        (out / "summary.json").write_text(json.dumps(y))

    name = "yardsticks/" + hashlib.sha1(json.dumps(key).encode()).hexdigest()[:12]
    y = summary(cached(work, name, key, make=measure))
    return {"greedy": y["greedy"], "beam": y["beam"], "best_known": max(y["greedy"], y["beam"])}


def draw_yardsticks(ax, y: dict) -> None:
    ax.axhline(y["greedy"], ls="--", color="k", lw=1, label=f"greedy {y['greedy']:.3f}")
    ax.axhline(y["beam"], ls=":", color="k", lw=1, label=f"beam search (best-known plan) {y['beam']:.3f}")


def against(p: float, y: dict) -> str:
    """A learner's P beside the yardsticks, for a claim's text."""
    return f"greedy {y['greedy']:.3f}, beam {y['beam']:.3f}: {p - y['greedy']:+.3f} and {p - y['beam']:+.3f}"


# --------------------------------------------------------------------------- scenarios
def square_starts(base, radius: int, step: int = 1) -> list[tuple[int, int]]:
    """The target starts on the grid within +-radius cells of base's (scenarios.spread_starts), on
    every step-th row and column counted from it, row-major."""
    from oc_mappo_jax.scenarios import spread_starts

    r0, c0 = (int(x) for x in np.asarray(base.target_start).reshape(2))
    return sorted((r, c) for r, c in spread_starts(base, radius) if (r - r0) % step == 0 and (c - c0) % step == 0)


# the generalist's sets: its space's 256 evaluation scenarios, the paper's scenario and three sets
# of 32 outside the space (the time since lost 10-12, the target 1-3 cells from a border, the
# formation mid-edge), drawn with OUTSIDE_SEED from its draws
OUTSIDE_SEED = 2026
SCENARIOS = HERE / "scenarios"


def mid_edge(edge: int, params) -> tuple[list, list]:
    """The paper's three-UAV formation translated to the middle of edge 0..3 (bottom, top, left,
    right: row 0 is the bottom), every UAV headed straight inward."""
    h, w = params.height, params.width
    m = w // 2 - 1
    if edge == 0:
        return [[0, m], [0, m + 2], [2, m]], [2, 2, 2]
    if edge == 1:
        return [[h - 1, m], [h - 1, m + 2], [h - 3, m]], [6, 6, 6]
    m = h // 2 - 1
    if edge == 2:
        return [[m, 0], [m + 2, 0], [m, 2]], [0, 0, 0]
    return [[m, w - 1], [m + 2, w - 1], [m, w - 3]], [4, 4, 4]


def outside_sets(n: int) -> dict[str, list[dict]]:
    """n scenarios of each kind outside the generalist space (above), from its draws."""
    from oc_mappo_jax.env import get_preset
    from oc_mappo_jax.scenarios import draw_scenarios

    base = get_preset("generalist").env
    rng = np.random.default_rng(OUTSIDE_SEED)
    draws = draw_scenarios(base, "generalist", 3 * n, OUTSIDE_SEED)
    h, w = base.height, base.width
    late = [{**d, "time_since_lost": int(rng.integers(10, 13))} for d in draws[:n]]
    border = []
    for d in draws[n:2 * n]:
        depth, side, along = int(rng.integers(1, 4)), int(rng.integers(4)), int(rng.integers(4, w - 4))
        row = [depth, h - 1 - depth, along, along][side]
        col = [along, along, depth, w - 1 - depth][side]
        border.append({**d, "target_start": [row, col]})
    edge = []
    for i, d in enumerate(draws[2 * n:]):
        starts, heads = mid_edge(i % 4, base)
        edge.append({**d, "uav_starts": starts, "uav_headings": heads})
    return {"late": late, "border": border, "mid_edge": edge}


def generalist_sets(first: int | None = None) -> dict[str, list]:
    """{"space", "paper", "late", "border", "mid_edge"} -> scenarios (EnvParams), each set's first
    `first` only if given; the outside ones are written once to experiments/scenarios/ (for
    `oc-mappo eval --scenarios`) and read from there."""
    from oc_mappo_jax import files
    from oc_mappo_jax.env import get_preset
    from oc_mappo_jax.scenarios import load_scenarios, space_eval_file

    base = get_preset("generalist").env  # the paper's grid, UAVs and sensor; shielded
    sets = {"space": load_scenarios(space_eval_file("generalist"), base)[:first],
            "paper": [get_preset("paper").env.replace(separation="shield")]}
    for name, entries in outside_sets(32).items():
        path = SCENARIOS / f"generalist_outside_{name}.json"
        if not path.is_file():
            path.write_text("[\n" + ",\n".join(files.json_line(e).strip() for e in entries) + "\n]\n")
        sets[name] = load_scenarios(path, base)[:first]
    return sets


# --------------------------------------------------------------------------- per-scenario scores
def scored(work, what: list[str], scenarios: list, measure) -> dict:
    """measure(scenarios) -> {"p", "breaches", "shielded"} per scenario, kept in the run cache under
    WORK/scores/ keyed by `what` (the method, in words that name all it depends on) and the
    scenarios themselves: greedy's and the beam's minutes on 256 scenarios are spent once."""
    text = json.dumps([s.to_dict() for s in scenarios], sort_keys=True, default=str)
    key = ["scores", *what, "--scenarios", hashlib.sha1(text.encode()).hexdigest()]

    def make(out: Path) -> None:
        (out / "summary.json").write_text(json.dumps(measure(scenarios)))

    name = "scores/" + hashlib.sha1(json.dumps(key).encode()).hexdigest()[:12]
    return summary(cached(work, name, key, make=make))


def summarise(per: dict, greedy: dict, beam: dict) -> dict:
    """One method's per-scenario scores on a set -> its mean P, breaches and shielded steps per
    episode, and its distance to greedy (mean, median, the worst scenario, and the scenarios more
    than COLLAPSE below) and to the beam (mean, and the worst)."""
    p, g, b = (np.asarray(x["p"]) for x in (per, greedy, beam))
    return {"mean_p": float(p.mean()), "breaches_per_episode": float(np.mean(per["breaches"])),
            "shielded_per_episode": float(np.mean(per["shielded"])), "vs_greedy": float((p - g).mean()),
            "median_vs_greedy": float(np.median(p - g)), "worst_vs_greedy": float((p - g).min()),
            "collapses": int(np.sum(p - g < -COLLAPSE)), "vs_beam": float((p - b).mean()),
            "worst_vs_beam": float((p - b).min())}


def over_members(summaries: dict, labels: list[str]) -> dict:
    """A method over its members (seeds): summarise()'s figures of `labels` -> their count, mean P
    and its min-max, breaches per episode, collapses and the median scenario against greedy (means)
    and the worst scenario against greedy (of any)."""
    means = [summaries[x]["mean_p"] for x in labels]
    return {"members": len(labels), "mean_p": float(np.mean(means)), "min_p": min(means), "max_p": max(means),
            "breaches_per_episode": float(np.mean([summaries[x]["breaches_per_episode"] for x in labels])),
            "collapses": float(np.mean([summaries[x]["collapses"] for x in labels])),
            "median_vs_greedy": float(np.mean([summaries[x]["median_vs_greedy"] for x in labels])),
            "worst_vs_greedy": min(summaries[x]["worst_vs_greedy"] for x in labels)}


def best_of_methods(res: dict) -> dict:
    """Per set, the mean over scenarios of the best P any method or member found for the scenario
    (a bound on what a plan is known to reach there), beside greedy's mean."""
    out = {}
    for name, per in res["per_scenario"].items():
        p = np.array([v["p"] for v in per.values()])
        out[name] = {"mean_p": float(p.max(0).mean()), "methods": len(per),
                     "greedy_mean_p": float(np.mean(per["greedy"]["p"]))}
    return out


# --------------------------------------------------------------------------- curves and claims
def curve(run: Path, metric: str = "eval_detection_prob_predicted") -> dict:
    """-> {"update", "env_steps", "wall_s", "values" [N, seeds]} as lists (JSON-ready)."""
    from oc_mappo_jax.training.runs import MetricsLog

    rows = [r for r in MetricsLog(Path(run) / "metrics.jsonl").read() if metric in r]
    return {"metric": metric, "update": [r["update"] for r in rows], "env_steps": [r["env_steps"] for r in rows],
            "wall_s": [r["wall_s"] for r in rows],
            "values": [list(np.atleast_1d(r[metric]).astype(float)) for r in rows]}


def band(ax, x, values, label, **kw):
    """Seed mean with a min-max band."""
    v = np.asarray(values, float)
    if v.ndim == 1:
        v = v[:, None]
    line, = ax.plot(x, v.mean(1), label=f"{label} ({v.shape[1]} seeds)" if v.shape[1] > 1 else label, **kw)
    if v.shape[1] > 1:
        ax.fill_between(x, v.min(1), v.max(1), color=line.get_color(), alpha=0.2)
    return line


def last_and_best(run: Path) -> dict:
    s = summary(run)
    return {"last": [m["detection_prob_predicted"] for m in s["per_seed"]],
            "best": [m["best"]["detection_prob_predicted"] for m in s["per_seed"]],
            "wall_s": s["wall_s"], "env_steps": s["env_steps"]}


def spread(v) -> str:
    """A figure over seeds: its mean and min-max, as the claims write it."""
    v = np.atleast_1d(np.asarray(v, float))
    return f"{v.mean():.3f} ({v.min():.3f}-{v.max():.3f})" if v.size > 1 else f"{v.mean():.3f}"


def claim(what: str, paper: str, ours: str, agree: bool | None, by: str = "") -> dict:
    """One row of the results page: agree None = not comparable (say why in `by`)."""
    return {"claim": what, "paper": paper, "ours": ours, "agree": agree, "by": by}


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# --------------------------------------------------------------------------- the results writer
# an absolute path inside a string, two parts at least (`/x/y`, not a unit's `/s`): at the string's
# start, or after white space or `=` (`--reuse a=/x/y`)
_ABSOLUTE = re.compile(r"(?:^|(?<=[\s=]))/[^\s\"',;)/]+/[^\s\"',;)]*")


def inside_repo(path) -> bool:
    return Path(os.path.abspath(path)).is_relative_to(ROOT)


def repo_relative(obj, refuse: bool = True):
    """`obj` with every absolute path in its strings made relative to the repo; one outside the repo
    is refused (SystemExit), or with refuse=False kept as it is."""
    def fix(m: re.Match) -> str:
        p = Path(os.path.abspath(m.group(0)))
        if p.is_relative_to(ROOT):
            return p.relative_to(ROOT).as_posix() or "."
        if refuse:
            raise SystemExit(f"{m.group(0)}: outside the repository, so a clone could not run what the results "
                             "record; keep runs inside it (runs/ and experiments/runs/ are git-ignored)")
        return m.group(0)

    if isinstance(obj, str):
        return _ABSOLUTE.sub(fix, obj)
    if isinstance(obj, dict):
        return {repo_relative(k, refuse): repo_relative(v, refuse) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [repo_relative(v, refuse) for v in obj]
    if isinstance(obj, Path):
        return repo_relative(str(obj.absolute()), refuse)
    return obj


def check_paths(args: argparse.Namespace, out) -> None:
    """Refuse at the start what the writer would refuse at the end: a path among a script's flags
    that lies outside the repo, when its results `out` go into the repo."""
    repo_relative(vars(args), refuse=inside_repo(out))


def command(script: str, argv) -> str:
    """How a script was called, as a clone runs it from the repo's root."""
    return " ".join(["python", f"experiments/{script}", *(sys.argv[1:] if argv is None else argv)])


def write_results(path, data: dict) -> Path:
    """Write a script's results JSON, its paths relative to the repo (refused when they lie outside
    it and the JSON goes into it: committed results must run from a clone)."""
    from oc_mappo_jax import files

    path = Path(path)
    files.write_results(path, repo_relative(data, refuse=inside_repo(path)))
    return path


def write(out_dir, figure: str, fig, data: dict, t0: float, argv) -> Path:
    """Save the figure as <figure>.png and the data (plus command, wall time, load) as <figure>.json."""
    out_dir = Path(out_dir)
    runs = dict(data.get("runs", {}))
    data = {"figure": figure, "command": command(f"{figure}.py", argv),
            "wall_s": time.time() - t0, "load_average": os.getloadavg(), "cpu_count": os.cpu_count(),
            # what the runs took when they were made (this invocation may have reused them)
            "runs_wall_s": {k: summary(v).get("wall_s") for k, v in runs.items()},
            "runs_env_steps": {k: summary(v).get("env_steps") for k, v in runs.items()}, **data}
    data = repo_relative(data, refuse=inside_repo(out_dir))  # before the PNG: a refusal leaves no half result
    out_dir.mkdir(parents=True, exist_ok=True)
    png = out_dir / f"{figure}.png"
    fig.savefig(png, dpi=110, bbox_inches="tight")
    write_results(out_dir / f"{figure}.json", data)
    print(f"wrote {png} ({data['wall_s']:.0f} s)")
    return png

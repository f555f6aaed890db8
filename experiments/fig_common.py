"""What the figure scripts (experiments/fig*.py) share: the `oc-mappo` calls, a cache of training
runs (a run is reused when its command is the same, so fig07 and fig11_12 reuse fig09's `various`
agent), seed bands, and the results files.

Each script writes experiments/results/<figure>.png and <figure>.json; the JSON holds the configs,
seeds, commands, wall time and load average, and a "claims" list (the paper's claim, our figure,
agree or not) that experiments/make_readme.py turns into experiments/README.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
WORK = HERE / "runs" / "experiments"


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
    ap.add_argument("--work", default=str(WORK), help="training and evaluation runs, reused when the command is "
                    "the same (default: experiments/runs/experiments, git-ignored)")
    ap.add_argument("--out-dir", default=str(RESULTS), help="figure and JSON (default: experiments/results)")
    return ap


# --scale smoke: every training run small and of one shape, so the CI smoke test compiles little
SMOKE_ENV = ["--max-steps", "12"]
SMOKE_TRAIN = [*SMOKE_ENV, "--num-envs", "8", "--rollout-steps", "12", "--num-minibatches", "2", "--eval-envs", "4",
               "--eval-walks", "20", "--hidden", "16"]


def scenario_flags(sc: dict) -> list[str]:
    """The scenario flags among a scale's training flags (what an eval of the same scenario needs)."""
    return SMOKE_ENV if sc.get("extra") == SMOKE_TRAIN else []


def config(run: Path) -> dict:
    return json.loads((Path(run) / "config.json").read_text())


def check_seeds(n: int) -> None:
    if n < 1:
        raise SystemExit(f"--seeds: must be >= 1, got {n}")
    if n < 3:
        print("note: fewer than 3 seeds is an anecdote, not a learning figure", file=sys.stderr)


def oc(argv: list[str]) -> None:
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


def expect(what: str) -> None:
    """Say what a script is about to cost before it starts (the figures come from its runs' JSON)."""
    print(f"expected: {what}", flush=True)


def cached(work: str | Path, name: str, argv: list[str]) -> Path:
    """Run `oc-mappo ARGV --out WORK/NAME` unless a directory under WORK already holds a finished
    run of the same command (its command.json, compared by `canonical`); -> the directory."""
    out = Path(work) / name
    for stamp in sorted(Path(work).glob("**/command.json")):
        if (stamp.parent / "summary.json").is_file() and canonical(json.loads(stamp.read_text())) == canonical(argv):
            print(f"= reusing {stamp.parent}", flush=True)
            return stamp.parent
    stamp = out / "command.json"
    if out.exists():
        shutil.rmtree(out)
    oc([*argv, "--out", str(out)])
    stamp.write_text(json.dumps(argv))
    return out


def train(work, name: str, preset: str, seeds: int, updates: int, extra: list[str] = ()) -> Path:
    return cached(work, name, ["train", "--preset", preset, "--num-seeds", str(seeds), "--num-updates", str(updates),
                               *extra])


def summary(run: Path) -> dict:
    return json.loads((Path(run) / "summary.json").read_text())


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


BEAM_WIDTH = 64


def yardsticks(work, sub: str, preset: str, extra: list[str]) -> dict:
    """The planners' predicted P on a learner's evaluation scenarios (`eval --preset PRESET EXTRA`):
    greedy (3-step lookahead, closed loop) and the beam search at width 64 per scenario, the
    best-known plan -> {"greedy", "beam", "best_known"} (best-known: the better of the two)."""
    out = {name: summary(cached(work, f"{sub}/{preset}_{name}", ["eval", "--policy", name, *flags, "--preset", preset,
                                                                 *extra]))["detection_prob_predicted"]
           for name, flags in (("greedy", []), ("beam", ["--beam-width", str(BEAM_WIDTH)]))}
    return {**out, "best_known": max(out.values())}


def draw_yardsticks(ax, y: dict) -> None:
    ax.axhline(y["greedy"], ls="--", color="k", lw=1, label=f"greedy {y['greedy']:.3f}")
    ax.axhline(y["beam"], ls=":", color="k", lw=1, label=f"beam search (best-known plan) {y['beam']:.3f}")


def against(p: float, y: dict) -> str:
    """A learner's P beside the yardsticks, for a claim's text."""
    return f"greedy {y['greedy']:.3f}, beam {y['beam']:.3f}: {p - y['greedy']:+.3f} and {p - y['beam']:+.3f}"


def greedy_p(preset: str, out: Path) -> float:
    """The greedy planner's predicted P on a preset's evaluation scenarios, evaluated once into `out`."""
    from oc_mappo_jax.files import read_json
    from oc_mappo_jax.cli.main import main

    if not (out / "summary.json").is_file():
        assert main(["eval", "--policy", "greedy", "--preset", preset, "--out", str(out)]) == 0
    return float(read_json(out / "summary.json")["detection_prob_predicted"])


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


def write(out_dir, figure: str, fig, data: dict, t0: float, argv) -> Path:
    """Save the figure as <figure>.png and the data (plus command, wall time, load) as <figure>.json."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    png = out_dir / f"{figure}.png"
    fig.savefig(png, dpi=110, bbox_inches="tight")
    runs = {k: v for k, v in data.get("runs", {}).items()}
    data = {"figure": figure, "command": " ".join(["python", f"experiments/{figure}.py", *(argv or sys.argv[1:])]),
            "wall_s": time.time() - t0, "load_average": os.getloadavg(), "cpu_count": os.cpu_count(),
            # what the runs took when they were made (this invocation may have reused them)
            "runs_wall_s": {k: summary(v).get("wall_s") for k, v in runs.items()},
            "runs_env_steps": {k: summary(v).get("env_steps") for k, v in runs.items()}, **data}
    (out_dir / f"{figure}.json").write_text(json.dumps(data, indent=1) + "\n")
    print(f"wrote {png} and {figure}.json ({data['wall_s']:.0f} s)")
    return png

"""A sweep's outputs, rewritten from the study after every batch: trials.jsonl, best.json,
results.md / results.csv and the two plots."""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path

import numpy as np

from .. import files
from .space import optuna_module

def json_safe(x):
    """JSON-safe: NaN/inf -> None, numpy -> Python."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, (np.generic,)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x

def superseded(trials) -> set[int]:
    """Numbers of the trials that died with their worker and were queued again as a copy (Optuna's
    retry history, kept in each copy): the copy stands for them."""
    history = optuna_module().storages.RetryHeartbeatStaleTrialCallback.retry_history
    return {n for t in trials for n in history(t)}


def finished_trials(study) -> list[dict]:
    """The study's finished trials as trials.jsonl entries, by number (none over budget, none whose
    worker died: their copies are the trials)."""
    optuna = optuna_module()
    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL)
    trials = study.get_trials(deepcopy=False)
    gone = superseded(trials)
    out = []
    for t in trials:
        a = t.user_attrs
        if t.state not in states or a.get("over_budget") or t.number in gone:
            continue
        out.append({"number": t.number, "params": dict(t.params),
                    "value": t.value if t.state == optuna.trial.TrialState.COMPLETE else None,
                    "seeds": a.get("seeds", []), "metrics": a.get("metrics", {}), "wall_s": a.get("wall_s"),
                    "state": t.state.name, "_curve": a.get("curve"), "_config": a.get("config"),
                    "_log": [k for k, d in t.distributions.items() if getattr(d, "log", False)]})
    return sorted(out, key=lambda e: e["number"])


def best_trial(done: list[dict]) -> dict | None:
    ok = [e for e in done if e["state"] == "COMPLETE" and e["value"] is not None]
    return max(ok, key=lambda e: (e["value"], -e["number"])) if ok else None


def _public(entry: dict) -> dict:
    return json_safe({k: v for k, v in entry.items() if not k.startswith("_")})


def write_outputs(study, out: str | os.PathLike, plots: bool = True) -> None:
    """trials.jsonl, best.json, results.md, results.csv (and with plots=True the two PNGs) in
    `out`, from what the study holds now."""
    out = Path(out)
    done = finished_trials(study)
    lines = "".join(json.dumps(_public(e), allow_nan=False) + "\n" for e in done)
    _write_text(out / "trials.jsonl", lines)
    best = best_trial(done)
    if best is not None and best["_config"]:
        # rerun alone, the trial is its batch's computation bit for bit (members mapped, the
        # default); its batch's config.json (batch_run) reruns the whole batch
        files.write_json(out / "best.json", {**best["_config"], "sweep": {
            "trial": best["number"], "value": best["value"], "params": best["params"],
            "study": study.study_name,
            "objective": "mean over seeds of the last argmax policy's detection_prob_predicted",
            "batch_run": best["metrics"].get("run_dir"), "member_first": best["metrics"].get("member_first")}})
    names = sorted({k for e in done for k in e["params"]})
    ranked = sorted(done, key=lambda e: (e["value"] is None, -(e["value"] or 0.0), e["number"]))
    cols = ["rank", "trial", "state", "objective", "best_checkpoint", "monte_carlo", *names, "wall_s"]
    rows = []
    for i, e in enumerate(ranked):
        m = e["metrics"]
        rows.append([i + 1, e["number"], e["state"], e["value"], m.get("best_detection_prob_predicted"),
                     m.get("detection_prob_monte_carlo"), *[e["params"].get(n) for n in names], e["wall_s"]])
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(cols)
    w.writerows([["" if v is None else v for v in r] for r in rows])
    _write_text(out / "results.csv", buf.getvalue())
    md = [f"# Sweep {study.study_name}: {len(done)} finished trials", "",
          "objective: mean over seeds of the final argmax policy's predicted detection probability on the "
          "evaluation scenarios (best_checkpoint: the same for the best evaluated policy; monte_carlo: "
          "simulated target walks against the last policy)", "",
          "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    md += ["| " + " | ".join(_cell(v) for v in r) + " |" for r in rows]
    _write_text(out / "results.md", "\n".join(md) + "\n")
    if plots and done:
        plot_objective(done, out / "objective_vs_params.png")
        plot_trial_curves(ranked, out / "learning_curves.png")


def _cell(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _write_text(path: Path, text: str) -> None:
    files.write_atomic(path, lambda f: f.write(text))


def plot_objective(done: list[dict], path: Path) -> None:
    """One panel per parameter: the objective of each finished trial against its value (failed
    trials as red crosses at the bottom)."""
    from ..viz.tracks import pyplot

    plt = pyplot()
    names = sorted({k for e in done for k in e["params"]})
    log_names = {k for e in done for k in e.get("_log", ())}
    ok = [e for e in done if e["value"] is not None]
    low = min((e["value"] for e in ok), default=0.0)
    cols = min(4, max(1, len(names)))
    rows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.0 * rows), squeeze=False, constrained_layout=True)
    for ax, name in zip(axes.flat, names):
        vals = [e["params"].get(name) for e in done]
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals if v is not None)
        if numeric:
            pos = {id(e): e["params"].get(name) for e in done}
        else:
            cats = sorted({str(v) for v in vals}, key=str)
            pos = {id(e): cats.index(str(e["params"].get(name))) for e in done}
            ax.set_xticks(range(len(cats)), cats, rotation=30, fontsize=7)
        xs = [pos[id(e)] for e in ok]
        ax.scatter(xs, [e["value"] for e in ok], s=18, c="tab:blue")
        bad = [pos[id(e)] for e in done if e["value"] is None]
        if bad:
            ax.scatter(bad, [low] * len(bad), marker="x", c="tab:red", s=24, label="failed")
            ax.legend(fontsize=7)
        every = [v for v in pos.values() if v is not None]
        if numeric and every and min(every) > 0 and (name in log_names or max(every) / min(every) > 20):
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(plt.NullFormatter())  # minor labels overlap on short log ranges
        ax.set_xlabel(name)
        ax.set_ylabel("objective")
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    fig.suptitle(f"objective (argmax predicted P, mean over seeds) of {len(ok)} trials"
                 + (f", {len(done) - len(ok)} failed" if len(done) > len(ok) else ""))
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_trial_curves(ranked: list[dict], path: Path, top: int = 5) -> None:
    """Learning curves of the best `top` trials: the evaluated argmax P (solid) and the training
    rollouts' P (dotted), mean over each trial's seeds, against updates."""
    from ..viz.tracks import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2), constrained_layout=True)
    for e in [e for e in ranked if e["value"] is not None and e["_curve"]][:top]:
        c = e["_curve"]
        line, = ax.plot(c["eval_update"], c["eval"], "-o", ms=3, label=f"trial {e['number']}: {e['value']:.3f}")
        ax.plot(c["update"], c["train"], ":", color=line.get_color())
    ax.set_xlabel("update")
    ax.set_ylabel("detection probability")
    ax.set_title(f"best {top} trials: evaluated argmax P (solid), training P (dotted)")
    if ax.lines:
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=100)
    plt.close(fig)

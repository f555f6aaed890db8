"""Learning curves from metrics.jsonl: `oc-mappo plot RUN...`.

A training run logs one JSON object per update; every per-seed figure is a list with one value per
seed. The curve of a run is the mean over its seeds, with a band from the lowest to the highest
seed (one seed: the line alone), against env-steps (per seed) on the left and wall time on the
right; several runs are overlaid, and reference lines (e.g. the greedy planner's P, the best-known
plan's) are dashed. A probability axis is zoomed to the curves and the references.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .tracks import pyplot
from ..files import MetricsLog

DEFAULT_METRICS = ("eval_detection_prob_predicted", "detection_prob_predicted")
LABELS = {
    "eval_detection_prob_predicted": "predicted P, argmax policy (evaluation)",
    "detection_prob_predicted": "predicted P, sampled policy (training episodes)",
}


def read_curve(run: str | os.PathLike, metric: str | None = None) -> dict:
    """-> {"metric", "env_steps" [N], "wall_s" [N], "values" [N, seeds]} for the records of `run`
    that hold the metric (the first of DEFAULT_METRICS present when metric is None)."""
    run = Path(run)
    path = run / "metrics.jsonl" if run.is_dir() else run
    if not path.is_file():
        raise ValueError(f"{run}: no metrics.jsonl (not a training run directory)")
    records = MetricsLog(path).read()
    if not records:
        raise ValueError(f"{path}: empty")
    names = [metric] if metric else list(DEFAULT_METRICS)
    for name in names:
        rows = [r for r in records if name in r]
        if rows:
            break
    else:
        have = sorted({k for r in records for k, v in r.items() if isinstance(v, (list, int, float))})
        raise ValueError(f"{path}: no {' or '.join(names)}; it has {have}")
    for key in ("env_steps", "wall_s"):
        if any(key not in r for r in rows):
            raise ValueError(f"{path}: records without {key!r}; not a training run's metrics")
    values = [np.atleast_1d(np.asarray(r[name], np.float64)) for r in rows]
    if len({v.shape for v in values}) != 1:
        raise ValueError(f"{path}: {name} has a different number of seeds from one record to the next")
    return {"metric": name, "env_steps": np.array([r["env_steps"] for r in rows], np.float64),
            "wall_s": np.array([r["wall_s"] for r in rows], np.float64), "values": np.stack(values)}


def plot_curves(runs: list, out: str | os.PathLike, *, labels: list[str] | None = None, metric: str | None = None,
                references: list[float] = (), reference_labels: list[str] = (), title: str = "") -> list[dict]:
    """Draw the runs' curves into `out` (PNG, or any format matplotlib knows by the suffix).
    -> the curves read (see read_curve), one per run."""
    if labels and len(labels) != len(runs):
        raise ValueError(f"--label: give one per run ({len(runs)}), got {len(labels)}")
    if len(reference_labels) > len(references):
        raise ValueError("--reference-label: more labels than --reference values")
    curves = [read_curve(r, metric) for r in runs]
    names = {c["metric"] for c in curves}
    if len(names) > 1:
        raise ValueError(f"the runs log different metrics {sorted(names)}; choose one with --metric")
    (name,) = names
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True, constrained_layout=True)
    for k, (run, c) in enumerate(zip(runs, curves)):
        label = labels[k] if labels else Path(run).name or str(run)
        seeds = c["values"].shape[1]
        mean = c["values"].mean(1)
        for ax, x in zip(axes, (c["env_steps"], c["wall_s"])):
            line = ax.plot(x, mean, "-", lw=1.8, label=f"{label} ({seeds} seed{'s' if seeds > 1 else ''})")[0]
            if seeds > 1:
                ax.fill_between(x, c["values"].min(1), c["values"].max(1), color=line.get_color(), alpha=0.2, lw=0)
    for i, ref in enumerate(references):
        lab = reference_labels[i] if i < len(reference_labels) else f"reference {ref:g}"
        for ax in axes:
            ax.axhline(ref, color=f"C{len(runs) + i}", ls="--", lw=1.3, label=f"{lab} ({ref:g})")
    axes[0].xaxis.set_major_formatter(plt.FuncFormatter(lambda v, _: f"{v / 1e3:g}k" if v else "0"))
    axes[0].set_xlabel("env-steps (per seed)")
    axes[1].set_xlabel("wall time [s] (compile included)")
    axes[0].set_ylabel(LABELS.get(name, name))
    if "detection_prob" in name:  # zoomed to the curves and the references: their story is near the top
        shown = np.concatenate([np.ravel(c["values"]) for c in curves] + [np.asarray(references, np.float64)])
        low, high = float(np.nanmin(shown)), float(np.nanmax(shown))
        pad = max(0.05 * (high - low), 0.005)
        axes[0].set_ylim(max(0.0, low - pad), min(1.0, high + pad))
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="lower right")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return curves

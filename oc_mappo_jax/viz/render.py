"""Animations of one episode (matplotlib draws, pillow writes the GIF): `oc-mappo render PATH`.

Each frame shows, at step t, the TPM (the no-detection posterior) as a heatmap (its colour scale
runs from 0 to that step's maximum, so the shape of the belief stays visible), every UAV's track
so far with its footprint, the pairs that break the separation at that step (a red line between
them), and beside it the cumulative predicted detection probability 1 - prod_{s<=t} prod_u (1 - up)
up to t, over the whole episode's curve in grey.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..env import EnvParams
from .tracks import pyplot


def load_plan(path: str | os.PathLike, index: int | None = None) -> tuple[EnvParams, np.ndarray, dict, Path]:
    """A plan.json, or the plan.json of a run or eval directory; with `index`, line `index` of a
    plans.jsonl (one plan per evaluated scenario, in order) or of a directory's plans.jsonl.
    -> (params, actions [T, U], the whole JSON object, the plan file's path). Raises ValueError
    for anything else."""
    path = Path(path)
    name = "plan.json" if index is None else "plans.jsonl"
    file = path / name if path.is_dir() else path
    if not file.is_file():
        what = (f"directory has no {name} (a train, eval or ga run writes one)" if path.is_dir() else "no such file")
        raise ValueError(f"{path}: {what}")
    try:
        if index is None:
            plan = json.loads(file.read_text())
        else:
            lines = [ln for ln in file.read_text().splitlines() if ln.strip()]
            if not 0 <= index < len(lines):
                raise ValueError(f"--index: {file} holds plans 0..{len(lines) - 1}, got {index}")
            plan = json.loads(lines[index])
        params = EnvParams.from_dict(plan["scenario"])
        actions = np.asarray(plan["actions"], np.int32)
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise ValueError(f"{file}: not a plan.json ({type(e).__name__}: {e})") from None
    if actions.ndim != 2 or actions.shape[1] != params.num_uavs:
        raise ValueError(f"{file}: actions must be [T][{params.num_uavs}], got shape {actions.shape}")
    return params, actions, plan, file


def breaches(pos: np.ndarray, min_separation: int) -> list[list[tuple[int, int]]]:
    """Per step t of pos [T+1, U, 2]: the UAV pairs (i, j) closer than min_separation (Chebyshev)."""
    out = []
    for p in pos:
        d = np.abs(p[:, None, :] - p[None, :, :]).max(-1)
        i, j = np.triu_indices(len(p), 1)
        out.append([(int(a), int(b)) for a, b in zip(i, j) if d[a, b] < min_separation])
    return out


def cumulative_detection(up: np.ndarray) -> np.ndarray:
    """[T+1]: predicted detection probability after each step (0 at t = 0)."""
    miss = np.cumprod(np.prod(1.0 - np.clip(np.asarray(up, np.float64), 0.0, 1.0), axis=-1))
    return np.concatenate([[0.0], 1.0 - miss])


class EpisodeFigure:
    """The two-panel figure of one trajectory, redrawn for any step t by `draw(t)`."""

    def __init__(self, params: EnvParams, traj, title: str = "", dpi: int = 80):
        plt = pyplot()
        self.params, self.plt = params, plt
        self.tpm = np.asarray(traj.tpm)
        self.pos = np.asarray(traj.pos)
        self.p_curve = cumulative_detection(np.asarray(traj.up))
        self.breach = breaches(self.pos, params.min_separation)
        self.steps = len(self.tpm) - 1
        u_n, r = self.pos.shape[1], params.sensor_radius
        colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        fig, (ax, axp) = plt.subplots(1, 2, figsize=(9.0, 4.2), dpi=dpi, width_ratios=(1.15, 1.0),
                                      constrained_layout=True)
        self.fig = fig
        ext = (-0.5, params.width - 0.5, -0.5, params.height - 0.5)
        self.im = ax.imshow(self.tpm[0], origin="lower", cmap="viridis", interpolation="nearest", extent=ext)
        fig.colorbar(self.im, ax=ax, shrink=0.85, label="TPM (scale: this step's max)")
        self.tracks, self.marks, self.feet = [], [], []
        for u in range(u_n):
            c = colours[u % len(colours)]
            self.tracks.append(ax.plot([], [], "-", color=c, lw=1.5, label=f"UAV {u}")[0])
            self.marks.append(ax.plot([], [], "o", color=c, ms=6, mec="white")[0])
            foot = plt.Rectangle((0, 0), 2 * r + 1, 2 * r + 1, fill=False, ec=c, lw=1.3, ls="--")
            ax.add_patch(foot)
            self.feet.append(foot)
        self.breach_lines = [ax.plot([], [], "-", color="red", lw=2.5)[0] for _ in range(u_n * (u_n - 1) // 2)]
        ax.set_xlim(ext[:2])
        ax.set_ylim(ext[2:])
        ax.set_xlabel("col")
        ax.set_ylabel("row")
        ax.legend(loc="upper left", fontsize=7, framealpha=0.8)
        self.ax = ax
        t_axis = np.arange(self.steps + 1)
        axp.plot(t_axis, self.p_curve, "-", color="0.8", lw=1.5)
        self.p_line = axp.plot([], [], "-", color="C3", lw=2.0)[0]
        self.p_dot = axp.plot([], [], "o", color="C3", ms=6)[0]
        n_breach = sum(len(b) for b in self.breach)
        axp.set_xlim(0, self.steps)
        axp.set_ylim(0, 1)
        axp.set_xlabel("step t")
        axp.set_ylabel("predicted detection probability")
        axp.grid(alpha=0.3)
        axp.set_title(f"final P = {self.p_curve[-1]:.3f}, separation breaches = {n_breach}", fontsize=9)
        self.axp = axp
        if title:
            fig.suptitle(title, fontsize=10)

    def draw(self, t: int) -> None:
        r = self.params.sensor_radius
        self.im.set_data(self.tpm[t])
        self.im.set_clim(0.0, max(float(self.tpm[t].max()), 1e-12))
        for u in range(self.pos.shape[1]):
            rows, cols = self.pos[: t + 1, u, 0], self.pos[: t + 1, u, 1]
            self.tracks[u].set_data(cols, rows)
            self.marks[u].set_data([cols[-1]], [rows[-1]])
            self.feet[u].set_xy((cols[-1] - r - 0.5, rows[-1] - r - 0.5))
        pairs = self.breach[t] if t > 0 else []
        for k, line in enumerate(self.breach_lines):
            if k < len(pairs):
                i, j = pairs[k]
                line.set_data([self.pos[t, i, 1], self.pos[t, j, 1]], [self.pos[t, i, 0], self.pos[t, j, 0]])
            else:
                line.set_data([], [])
        so_far = sum(len(b) for b in self.breach[1 : t + 1])
        self.ax.set_title(f"t = {t} / {self.steps}   breaches so far: {so_far}", fontsize=9,
                          color="red" if pairs else "black")
        self.p_line.set_data(np.arange(t + 1), self.p_curve[: t + 1])
        self.p_dot.set_data([t], [self.p_curve[t]])

    def frame(self, t: int) -> np.ndarray:
        """uint8 [height, width, 3] of step t."""
        self.draw(t)
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        self.plt.close(self.fig)


def render_episode(params: EnvParams, actions, out: str | os.PathLike, *, title: str = "", fps: float = 4.0,
                   frame: int | None = None, dpi: int = 80) -> dict:
    """Play `actions` [T, U] from reset and write the episode to `out`: a GIF (every step, `fps`
    frames a second, the last frame held) or, for a .png path, the single step `frame` (default:
    the last). -> a few figures of the episode."""
    import jax.numpy as jnp
    from PIL import Image

    from ..env import rollout

    import jax

    traj = jax.jit(rollout)(params, jnp.asarray(actions, jnp.int32))
    fig = EpisodeFigure(params, traj, title, dpi=dpi)
    out = Path(out)
    try:
        if out.suffix.lower() == ".png":
            t = fig.steps if frame is None else frame
            if not 0 <= t <= fig.steps:
                raise ValueError(f"--frame: must be in 0..{fig.steps}, got {t}")
            Image.fromarray(fig.frame(t)).save(out)
            frames = 1
        elif out.suffix.lower() == ".gif":
            images = [Image.fromarray(fig.frame(t)).quantize(colors=128, method=Image.Quantize.MEDIANCUT)
                      for t in range(fig.steps + 1)]
            ms = int(round(1000 / fps))
            durations = [ms] * fig.steps + [ms * 6]
            images[0].save(out, save_all=True, append_images=images[1:], duration=durations, loop=0,
                           optimize=True)
            frames = len(images)
        else:
            raise ValueError(f"--out {out}: write a .gif (the episode) or a .png (one frame)")
    finally:
        fig.close()
    return {"path": str(out), "frames": frames, "steps": fig.steps,
            "detection_prob_predicted": float(fig.p_curve[-1]),
            "separation_breaches": int(sum(len(b) for b in fig.breach))}

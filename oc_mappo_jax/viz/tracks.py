"""Figures shared by the CLI and the experiments (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

import os

import numpy as np


def pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def plot_tracks(path: str | os.PathLike, params, traj, title: str = "") -> None:
    """UAV tracks over the TPM, two panels: the TPM at t=0 and the final TPM (no-detection
    posterior), each with every UAV's track as a line, its start (circle) and end (square) marks,
    and its footprint square at the end. Row 0 is at the bottom (arrays are [row, col]).

    `traj` is a Trajectory (tpm [T+1, H, W], pos [T+1, U, 2]); written as PNG (or whatever
    format `path`'s suffix names).
    """
    plt = pyplot()
    tpm = np.asarray(traj.tpm)
    pos = np.asarray(traj.pos)
    u_n = pos.shape[1]
    r = params.sensor_radius
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    # a fixed layout: constrained_layout costs half of this figure's time, and every run writes one
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.2))
    fig.subplots_adjust(left=0.06, right=0.97, bottom=0.1, top=0.86, wspace=0.22)
    for ax, (label, m) in zip(axes, (("TPM at t = 0", tpm[0]), (f"TPM at t = {len(tpm) - 1}", tpm[-1]))):
        im = ax.imshow(m, origin="lower", cmap="viridis", interpolation="nearest",
                       extent=(-0.5, params.width - 0.5, -0.5, params.height - 0.5))
        fig.colorbar(im, ax=ax, shrink=0.8, label="probability")
        for u in range(u_n):
            c = colors[u % len(colors)]
            rows, cols = pos[:, u, 0], pos[:, u, 1]
            ax.plot(cols, rows, "-", color=c, lw=1.6, label=f"UAV {u}")
            ax.plot(cols[0], rows[0], "o", color=c, ms=7, mec="white")
            ax.plot(cols[-1], rows[-1], "s", color=c, ms=7, mec="white")
            ax.add_patch(plt.Rectangle((cols[-1] - r - 0.5, rows[-1] - r - 0.5), 2 * r + 1, 2 * r + 1,
                                       fill=False, ec=c, lw=1.4, ls="--"))
        ax.set_xlim(-0.5, params.width - 0.5)
        ax.set_ylim(-0.5, params.height - 0.5)
        ax.set_xlabel("col")
        ax.set_ylabel("row")
        ax.set_title(label)
    axes[0].legend(loc="upper left", fontsize=8, framealpha=0.8)
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)

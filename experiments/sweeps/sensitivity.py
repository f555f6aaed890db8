"""Sensitivity of the result to ent_coef and the learning rate: a grid sweep (`oc-mappo sweep
--sampler grid`) over ent_coef x actor_lr, the other settings held at the base's values (Table 1,
or a best.json's with --base), then the objective as a heatmap over the grid.

    python experiments/sweeps/sensitivity.py                   # the default grid and budget below
    python experiments/sweeps/sensitivity.py --preset quick --ent-coefs 0,0.01 --lrs 3e-4 --batch 2 \\
        --num-updates 2 --seeds 1 --out /tmp/sens --results /tmp/sens-results      # a smoke run

Default budget: paper preset, ent_coef {0, 0.001, 0.005, 0.01, 0.03} x actor_lr {1e-4, 3e-4, 1e-3,
3e-3} = 20 settings in batches of 5, 100 updates, 2 seeds each (31 M env-steps: hours on 2 CPU
cores). Writes the sweep into --out, its small files and heatmap.png into --results."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

import _common
from oc_mappo_jax.training import runs
from oc_mappo_jax.agents.config import default_config
from oc_mappo_jax.viz.tracks import pyplot
from oc_mappo_jax.sweep import NOT_IN_SPACE


def _floats(s: str) -> list[float]:
    return [float(x) for x in s.split(",")]


def main(argv=None) -> int:
    ap = _common.parser(__doc__, "sensitivity", batch=5, num_updates=100, seeds=2)
    ap.add_argument("--ent-coefs", type=_floats, default=[0.0, 0.001, 0.005, 0.01, 0.03],
                    help="ent_coef grid (default: 0,0.001,0.005,0.01,0.03)")
    ap.add_argument("--lrs", type=_floats, default=[1e-4, 3e-4, 1e-3, 3e-3],
                    help="actor_lr grid (default: 1e-4,3e-4,1e-3,3e-3)")
    ap.add_argument("--base", default=None,
                    help="a best.json whose other settings (and sizes) are held fixed (default: Table 1 and the "
                         "preset's sizes)")
    args = ap.parse_args(argv)
    args.trials = len(args.ent_coefs) * len(args.lrs)
    space = {"ent_coef": {"type": "categorical", "choices": args.ent_coefs},
             "actor_lr": {"type": "categorical", "choices": args.lrs}}
    if args.base:
        given = runs.read_json(args.base)["train"]
        preset = default_config(args.preset).to_dict()
        space.update({k: v for k, v in given.items() if k not in NOT_IN_SPACE and k not in space and v != preset[k]})
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    space_file = out.parent / f"{out.name}.space.json"
    space_file.write_text(json.dumps(space, indent=1) + "\n")
    _common.run(_common.sweep_argv(args, "--sampler", "grid", "--space", str(space_file)))
    trials = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    grid = np.full((len(args.ent_coefs), len(args.lrs)), np.nan)
    for t in trials:
        if t["value"] is not None:
            grid[args.ent_coefs.index(t["params"]["ent_coef"]), args.lrs.index(t["params"]["actor_lr"])] = t["value"]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(3.2 + 1.1 * len(args.lrs), 1.4 + 0.7 * len(args.ent_coefs)),
                           constrained_layout=True)
    im = ax.imshow(grid, cmap="viridis", aspect="auto", origin="lower")
    for i in range(grid.shape[0]):
        for j in range(grid.shape[1]):
            ax.text(j, i, "failed" if math.isnan(grid[i, j]) else f"{grid[i, j]:.3f}", ha="center", va="center",
                    color="white", fontsize=8)
    ax.set_xticks(range(len(args.lrs)), [f"{v:g}" for v in args.lrs])
    ax.set_yticks(range(len(args.ent_coefs)), [f"{v:g}" for v in args.ent_coefs])
    ax.set_xlabel("actor_lr")
    ax.set_ylabel("ent_coef")
    ax.set_title(f"objective, {args.preset}, {args.num_updates} updates, {args.seeds} seeds")
    fig.colorbar(im, ax=ax, label="argmax predicted P")
    results = _common.keep(out, args.results)
    fig.savefig(results / "heatmap.png", dpi=100)
    plt.close(fig)
    (results / "space.json").write_text(space_file.read_text())
    print(f"grid (rows ent_coef {args.ent_coefs}, columns actor_lr {args.lrs}):\n{np.array2string(grid, precision=3)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

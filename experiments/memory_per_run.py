"""Resident memory per training run in one process: repeated runs of one config, then runs of
configs that differ only in ent_coef (new programs each), the tiny test config, compile cache off.
The README's "Long runs" memory figures come from this.

    python experiments/memory_per_run.py            # about 4 minutes on 2 CPU cores

Prints the resident set size (MB) after each `experiment.train_run` and the growth per run:
for the same config after the first two runs, and for new configs once the experiment's four kept
program sets are full (runs 5 on), i.e. what a run leaves behind once old programs are freed.
"""

from __future__ import annotations

import dataclasses
import gc
import os
import sys
import tempfile
from pathlib import Path

os.environ["OC_MAPPO_COMPILE_CACHE"] = "off"
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import psutil  # noqa: E402

from oc_mappo_jax.training import loop as experiment, programs  # noqa: E402
from helpers import tiny_config  # noqa: E402


def rss_after_runs(configs) -> list[int]:
    proc, out = psutil.Process(), []
    for i, config in enumerate(configs):
        experiment.train_run(config, Path(tempfile.mkdtemp()) / "run", seed=i, progress=False)
        gc.collect()
        out.append(round(proc.memory_info().rss / 2**20))
    return out


def main() -> int:
    base = tiny_config(num_updates=2, log_every=1, eval_envs=2, eval_walks=10)
    same = rss_after_runs([base] * 6)
    print("same config, MB after each run:", same, f"-> {(same[-1] - same[1]) / (len(same) - 2):+.1f} MB per run")
    new = rss_after_runs([dataclasses.replace(base, ent_coef=0.001 * (i + 1)) for i in range(16)])
    keep = programs.PROGRAMS.keep
    print("new configs, MB after each run:", new,
          f"-> {(new[-1] - new[keep]) / (len(new) - 1 - keep):+.1f} MB per run once old programs are freed "
          f"(runs {keep + 1}-{len(new)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

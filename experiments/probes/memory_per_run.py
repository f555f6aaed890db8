"""Resident memory per training run in one process: repeated runs of one config, then runs of
configs that differ only in ent_coef (new programs each), on a tiny 8x8 config, compile cache off.
docs/howto/long-runs.md's memory figures come from this.

    python experiments/probes/memory_per_run.py     # about 4 minutes on 2 CPU cores

Prints the resident set size (MB) after each `train_run` and the growth per run: for the same
config after the first two runs, and for new configs over the second half of the runs, once the
trainer's cache of programs is full and old programs are freed: what a run leaves behind.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import os
import tempfile
from pathlib import Path

os.environ["OC_MAPPO_COMPILE_CACHE"] = "off"

import psutil  # noqa: E402

from oc_mappo_jax.agents.config import default_config  # noqa: E402
from oc_mappo_jax.training.loop import train_run  # noqa: E402

# an 8x8 grid, 2 UAVs, 8 steps, small networks: the runs cost seconds, the memory is the programs'
TINY = dict(num_envs=6, rollout_steps=8, num_updates=2, num_minibatches=2, conv_features=(8, 8), conv_patches=(2, 2),
            hidden=32, log_every=1, eval_envs=2, eval_walks=10)
TINY_ENV = dict(height=8, width=8, num_uavs=2, uav_starts=((0, 0), (0, 2)), uav_headings=(1, 1), target_start=(5, 5),
                max_steps=8, time_since_lost=1)


def tiny_config():
    config = default_config("quick", **TINY)
    return dataclasses.replace(config, env=config.env.replace(**TINY_ENV))


def rss_after_runs(configs) -> list[int]:
    proc, out = psutil.Process(), []
    for i, config in enumerate(configs):
        train_run(config, Path(tempfile.mkdtemp()) / "run", seed=i, progress=False)
        gc.collect()
        out.append(round(proc.memory_info().rss / 2**20))
    return out


def main(argv=None) -> int:
    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args(argv)
    base = tiny_config()
    same = rss_after_runs([base] * 6)
    print("same config, MB after each run:", same, f"-> {(same[-1] - same[1]) / (len(same) - 2):+.1f} MB per run")
    new = rss_after_runs([dataclasses.replace(base, ent_coef=0.001 * (i + 1)) for i in range(16)])
    half = len(new) // 2
    print("new configs, MB after each run:", new,
          f"-> {(new[-1] - new[half - 1]) / (len(new) - half):+.1f} MB per run once old programs are freed "
          f"(runs {half + 1}-{len(new)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

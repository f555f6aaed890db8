"""What the sweep studies share: budget flags, running `oc-mappo` (experiments/fig_common.py's `oc`),
keeping the small result files."""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from oc_mappo_jax.agents.config import HPARAM_FIELDS, TrainConfig

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # experiments/, for its library
from fig_common import oc as run, repo_relative, write_results  # noqa: E402, F401  (the studies use them)

# the files of a sweep directory worth committing (rounds/ holds run directories and checkpoints)
KEEP = ("trials.jsonl", "best.json", "results.md", "results.csv", "objective_vs_params.png", "learning_curves.png")
# The paper's Table 1 for every batched setting (no gradient clipping and no KL stop: the paper has
# none); a setting the paper does not know keeps TrainConfig's default.
_PAPER = dict(actor_lr=3e-4, critic_lr=1e-3, ent_coef=0.005, clip_eps=0.2, gae_lambda=0.95, gamma=0.99, vf_coef=0.05,
              max_grad_norm=0.0, target_kl=0.0)
TABLE1 = {f: _PAPER.get(f, getattr(TrainConfig(), f)) for f in HPARAM_FIELDS}


def parser(doc: str, name: str, **defaults) -> argparse.ArgumentParser:
    """--preset --trials --batch --num-updates --seeds --seed --out --results --storage --resume,
    with this study's default budget."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default=defaults.get("preset", "paper"), help="scenario preset (default: %(default)s)")
    for flag, typ, hlp in (("--trials", int, "trials in the study"), ("--batch", int, "trials per vmapped batch"),
                           ("--num-updates", int, "PPO updates per trial"), ("--seeds", int, "seeds per trial")):
        key = flag[2:].replace("-", "_")
        if key in defaults:
            ap.add_argument(flag, type=typ, default=defaults[key], help=f"{hlp} (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="PRNG seed (default: %(default)s)")
    ap.add_argument("--out", default=f"runs/sweeps/{name}",
                    help="working directory: run directories, checkpoints, study (default: %(default)s)")
    ap.add_argument("--results", default=str(HERE / name),
                    help="where the small result files are copied, to commit (default: %(default)s)")
    ap.add_argument("--storage", default=None, help="Optuna storage URL shared by several machines (oc-mappo sweep)")
    ap.add_argument("--resume", action="store_true", help="continue a killed run of this study in --out")
    return ap


def sweep_argv(args, *extra: str) -> list[str]:
    argv = ["sweep", "--preset", args.preset, "--trials", str(args.trials), "--batch", str(args.batch),
            "--num-updates", str(args.num_updates), "--seeds", str(args.seeds), "--seed", str(args.seed),
            "--out", args.out, *extra]
    if args.storage:
        argv += ["--storage", args.storage]
    if args.resume:
        argv.append("--resume")
    return argv


def keep(sweep_dir: str | Path, results: str | Path, extra: tuple[str, ...] = ()) -> Path:
    """Copy a sweep's small files (and `extra` names) to `results`; -> results."""
    results = Path(results)
    results.mkdir(parents=True, exist_ok=True)
    for name in KEEP + extra:
        src = Path(sweep_dir) / name
        if src.is_file():
            shutil.copy2(src, results / name)
    print(f"results -> {results}", file=sys.stderr)
    return results

"""`oc-mappo sweep`: search hyperparameters with Optuna, training each round's K trials as one
compiled run (one compile per static combination; its members mapped, so each trial is bit for
bit what it would be alone).

  oc-mappo sweep --preset quick --trials 8 --batch 4 --num-updates 20 --out DIR
  oc-mappo sweep ... --out DIR --resume                        # continue a killed sweep
  oc-mappo sweep ... --storage postgresql://USER@HOST/DB --out DIR_B   # join a study from another machine

Workers sharing a study wait for each other's trials at the end; a worker silent for --grace-period
seconds (killed, its machine gone) is taken for dead and its trials are run again by the others.

Objective (maximised): the mean over the trial's seeds of the final argmax policy's predicted
detection probability on the evaluation scenarios; the best evaluated checkpoint's figure and the
Monte Carlo figure are recorded beside it. A diverged trial (NaN) is FAIL; the sweep goes on.

DIR gets trials.jsonl, best.json (rerun it: oc-mappo train --config DIR/best.json --out RUN),
results.md, results.csv, objective_vs_params.png, learning_curves.png, the run directory of every
batch under rounds/, sweep.json and (default storage) study.db.

--space FILE (JSON, or YAML by suffix) replaces the default space. Each entry is a TrainConfig field:
  {"actor_lr": {"type": "float", "low": 1e-5, "high": 1e-3, "log": true},   # batched (traced) settings
   "num_envs": {"type": "categorical", "choices": [32, 64]},                # static: one compile each
   "update_epochs": {"type": "int", "low": 2, "high": 8},
   "hidden": 64}                                                            # a fixed value
"""

from __future__ import annotations

from .common import HelpFormatter, add_common_args, env_from_args


def register(sub) -> None:
    from ..sweep import DEFAULT_GRACE_S, DEFAULT_SPACE, DEFAULT_STUDY, SAMPLERS

    space_help = "; ".join(f"{k} {v['low']:g}..{v['high']:g}{' log' if v.get('log') else ''}"
                           for k, v in DEFAULT_SPACE.items())
    p = sub.add_parser("sweep", help="hyperparameter search with Optuna, K trials per compiled batch",
                       description=__doc__, formatter_class=HelpFormatter)
    add_common_args(p)
    g = p.add_argument_group("sweep")
    g.add_argument("--trials", type=int, default=16, help="trials in the study in all (over every process)")
    g.add_argument("--batch", type=int, default=4, help="trials asked per round and trained as one run (K)")
    g.add_argument("--num-updates", type=int, default=None, help="PPO updates per trial (default: the preset's)")
    g.add_argument("--seeds", type=int, default=1, help="seeds per trial; the objective is their mean")
    g.add_argument("--space", metavar="FILE", default=None,
                   help=f"search space, JSON or YAML (default: {space_help})")
    g.add_argument("--storage", metavar="URL", default=None,
                   help="Optuna storage: sqlite:///FILE, postgresql://..., mysql://... or journal:FILE "
                        "(default: sqlite file DIR/study.db)")
    g.add_argument("--study-name", default=DEFAULT_STUDY, help="study name inside the storage")
    g.add_argument("--sampler", choices=SAMPLERS, default="tpe",
                   help="tpe (constant liar), random, or grid (every searched parameter categorical)")
    g.add_argument("--enqueue-base", action="store_true",
                   help="make the first trial the preset's own settings (the defaults), to judge the best against")
    g.add_argument("--grace-period", type=int, default=DEFAULT_GRACE_S, metavar="S",
                   help="seconds without a heartbeat after which a worker is taken for dead: its trials are "
                        "failed and queued again for any worker (live workers beat every S/4 s)")
    g.add_argument("--resume", action="store_true",
                   help="continue the sweep in --out (same options; --trials and --batch may change)")
    g.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)


def base_config(args):
    from ..agents.config import default_config

    env, spread = env_from_args(args)
    over = {}
    if args.num_updates is not None:
        over["num_updates"] = args.num_updates
    return default_config(args.preset, env=env, target_spread=spread, num_seeds=args.seeds, **over)


def run(args) -> int:
    from ..sweep import read_space, run_sweep

    for flag, v in (("--seeds", args.seeds), ("--num-updates", args.num_updates)):
        if v is not None and v < 1:
            raise ValueError(f"{flag}: must be a positive int, got {v}")
    space = read_space(args.space) if args.space else None
    try:
        result = run_sweep(base_config(args), args.out, trials=args.trials, batch=args.batch, seed=args.seed,
                           space=space, storage=args.storage, study_name=args.study_name, sampler=args.sampler,
                           resume=args.resume, progress=not args.no_progress, enqueue_base=args.enqueue_base,
                           grace_period=args.grace_period)
    except OSError as e:  # the sweep's own files (its batches' failures are train_run's one line)
        where = f" {e.filename}" if getattr(e, "filename", None) else ""
        raise ValueError(f"cannot write{where} ({e.strerror or e}): free space or make it writable, then run "
                         "the same command with --resume") from None
    best = result["best"]
    if best is None:
        print(f"{result['done']} trials finished, none completed -> {args.out}")
        return 1
    print(f"{result['done']} trials finished; best trial {best['number']}: objective {best['value']:.4f} "
          f"(best checkpoint {best['metrics'].get('best_detection_prob_predicted', float('nan')):.4f}) "
          f"with {best['params']} -> {args.out}/best.json; rerun: oc-mappo train --config {args.out}/best.json "
          "--out RUN")
    return 0

"""`oc-mappo plot RUN...`: learning curves from the runs' metrics.jsonl.

The mean over each run's seeds with a min-max band, against env-steps and against wall time;
several runs overlaid; optional dashed reference lines, e.g. a planner's detection probability:
    oc-mappo plot runs/a runs/b --reference 0.92 --reference-label greedy --out curves.png"""

from __future__ import annotations

from pathlib import Path

from .common import HelpFormatter


def register(sub) -> None:
    p = sub.add_parser("plot", help="learning curves of training runs (PNG)", description=__doc__,
                       formatter_class=HelpFormatter)
    p.add_argument("runs", nargs="+", metavar="RUN", help="training run directories (or metrics.jsonl files)")
    p.add_argument("--out", default=None, help="image to write (default: RUN/curves.png for one run)")
    p.add_argument("--metric", default=None,
                   help="per-seed metric to draw (default: eval_detection_prob_predicted, else "
                        "detection_prob_predicted)")
    p.add_argument("--label", action="append", default=None, help="legend label of each run, in order (repeat)")
    p.add_argument("--reference", type=float, action="append", default=[], help="a dashed horizontal line (repeat)")
    p.add_argument("--reference-label", action="append", default=[], help="label of each --reference, in order")
    p.add_argument("--title", default="", help="figure title")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..viz.curves import plot_curves

    if args.out is None:
        if len(args.runs) > 1:
            raise ValueError("--out: required when plotting several runs")
        base = Path(args.runs[0])
        out = (base if base.is_dir() else base.parent) / "curves.png"
    else:
        out = Path(args.out)
    if out.exists() and not args.force:
        raise ValueError(f"--out {out}: exists; give another path or --force")
    if not out.parent.is_dir():
        raise ValueError(f"--out {out}: no directory {out.parent}")
    curves = plot_curves(args.runs, out, labels=args.label, metric=args.metric, references=args.reference,
                         reference_labels=args.reference_label, title=args.title)
    for run, c in zip(args.runs, curves):
        last = c["values"][-1]
        print(f"{run}: {c['metric']} at {int(c['env_steps'][-1]):,} env-steps = {last.mean():.3f} "
              f"(seeds {last.min():.3f}..{last.max():.3f})")
    print(f"-> {out}")
    return 0

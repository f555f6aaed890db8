"""`oc-mappo render PATH`: the episode of a plan as a GIF (or one step of it as a PNG).

PATH is a plan.json or a run / eval / ga directory holding one (its first evaluated scenario);
with --index N, plan N of PATH's plans.jsonl (or of a plans.jsonl file).
Each frame: the TPM as a heatmap, the UAVs' tracks and footprints, the pairs breaking the
separation, and the cumulative predicted detection probability beside it."""

from __future__ import annotations

from pathlib import Path

from .common import HelpFormatter


def register(sub) -> None:
    p = sub.add_parser("render", help="animate the episode of a plan (GIF) or draw one step (PNG)",
                       description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("path", metavar="PATH", help="a plan.json, or a run/eval/ga directory with one")
    p.add_argument("--out", default=None,
                   help="file to write, .gif (the episode) or .png (one step) (default: PATH's folder/episode.gif; "
                        "required for an exported policy such as pretrained/paper, which is never written into)")
    p.add_argument("--index", type=int, default=None,
                   help="draw plan N of PATH's plans.jsonl (one per evaluated scenario) instead of plan.json")
    p.add_argument("--frame", type=int, default=None, help="for a .png: the step to draw (default: the last)")
    p.add_argument("--fps", type=float, default=4.0, help="GIF frames per second")
    p.add_argument("--dpi", type=int, default=80, help="pixels per inch of the 9 x 4.2 inch frame")
    p.add_argument("--title", default=None, help="figure title (default: the plan's path)")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    p.set_defaults(func=run)


def _exported(folder: Path) -> bool:
    """A directory made by `oc-mappo export` (pretrained/ holds such): its config.json says where from."""
    import json

    try:
        return "exported_from" in json.loads((folder / "config.json").read_text())
    except (OSError, ValueError):
        return False


def run(args) -> int:
    from ..viz.render import load_plan, render_episode

    if args.fps <= 0:
        raise ValueError(f"--fps: must be > 0, got {args.fps}")
    if args.dpi < 20:
        raise ValueError(f"--dpi: must be >= 20, got {args.dpi}")
    params, actions, plan, file = load_plan(args.path, args.index)
    default = "episode.gif" if args.index is None else f"episode_{args.index}.gif"
    if not args.out and _exported(file.parent):
        raise ValueError(f"--out: {file.parent} is an exported policy (oc-mappo export), which render does not "
                         f"write into; give --out FILE, e.g. --out {default}")
    out = Path(args.out) if args.out else file.parent / default
    if out.exists() and not args.force:
        raise ValueError(f"--out {out}: exists; give another path or --force")
    if args.frame is not None and out.suffix.lower() != ".png":
        raise ValueError("--frame: only for a .png --out")
    if not out.parent.is_dir():
        raise ValueError(f"--out {out}: no directory {out.parent}")
    title = args.title if args.title is not None else str(file)
    r = render_episode(params, actions, out, title=title, fps=args.fps, frame=args.frame, dpi=args.dpi)
    print(f"{r['frames']} frame(s) of a {r['steps']}-step episode: predicted P = {r['detection_prob_predicted']:.3f}, "
          f"{r['separation_breaches']} separation breaches -> {out}")
    return 0

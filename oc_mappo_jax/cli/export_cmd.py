"""`oc-mappo export --run DIR --member M --out NEW`: one member of a training run as a run of its own.

NEW is a complete one-member run directory (config, the member's metrics, its last and best
checkpoint, and the train report made anew on the run's evaluation set), so `eval --run`, `render`,
`train --resume` and `oc_mappo_jax.load_policy` read it like any run; pretrained/ holds such
directories."""

from __future__ import annotations

from .common import HelpFormatter


def register(sub) -> None:
    p = sub.add_parser("export", help="one member of a training run as a run directory of its own",
                       description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--run", required=True, help="a finished training run directory")
    p.add_argument("--member", type=int, default=0, help="which member (seed, or sweep setting and seed)")
    p.add_argument("--out", required=True, help="the directory to create (must be new or empty)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..training.export import export_member

    s = export_member(args.run, args.member, args.out)
    print(f"member {args.member} of {args.run} (update {s['exported_from']['update']}): predicted P "
          f"{s['detection_prob_predicted']:.4f}, Monte Carlo {s['detection_prob_monte_carlo']:.4f}, separation "
          f"breaches {s['separation_violations']:.2f} per episode over {s['num_scenarios']} scenario(s) -> {args.out}")
    return 0

"""`oc-mappo eval`: evaluate the last checkpoint of a training run (--run DIR) or a classic
planner (--policy random|lawnmower|greedy) over a batch of scenarios."""

from __future__ import annotations

import time

import jax

from .. import runs
from .common import HelpFormatter, add_common_args, env_from_args


def register(sub) -> None:
    p = sub.add_parser("eval", help="evaluate a trained run or a classic planner", description=__doc__,
                       formatter_class=HelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--run", metavar="TRAIN_DIR", help="training run directory (its last checkpoint)")
    src.add_argument("--policy", choices=("random", "lawnmower", "greedy"), help="classic planner")
    add_common_args(p)
    p.add_argument("--num-scenarios", type=int, default=64, help="scenarios evaluated")
    p.add_argument("--num-walks", type=int, default=1000, help="Monte Carlo target walks per scenario")
    p.add_argument("--lookahead", type=int, default=3, help="greedy planner: steps looked ahead")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..evaluate import actor_policy, evaluate_to_dir

    if args.num_scenarios < 1 or args.num_walks < 1:
        raise ValueError("--num-scenarios / --num-walks: must be >= 1")
    t0 = time.perf_counter()
    if args.run:
        from ..experiment import load_run

        config, algo, (state, _best), meta = load_run(args.run)
        params, spread = config.env, config.target_spread
        args_ = jax.tree.map(lambda x: x[0], algo.policy_params(state))  # seed 0, last policy
        make, sto = (lambda a, det: actor_policy(algo.logits_fn, a, det)), algo.sampled_eval
        title = f"{config.algo.upper()} from {args.run} (argmax)"
        what = {"run": str(args.run), "update": meta["update"], "algo": config.algo}
    else:
        from ..planners.classic import get_policy

        params, spread = env_from_args(args)
        kw = {"k": args.lookahead} if args.policy == "greedy" else {}
        policy = get_policy(args.policy, params, **kw)
        make, args_, sto = (lambda a, det: policy), None, False
        title, what = f"{args.policy} planner", {"policy": args.policy}
    out = runs.prepare_out_dir(args.out)
    runs.write_json(out / "config.json", {"eval": what, "env": params.to_dict(), "target_spread": spread,
                                          "num_scenarios": args.num_scenarios, "num_walks": args.num_walks,
                                          "seed": args.seed})
    summary = evaluate_to_dir(out, params, spread, make, args_, stochastic=sto, num_scenarios=args.num_scenarios,
                              num_walks=args.num_walks, key=jax.random.PRNGKey(args.seed), title=title)
    wall = time.perf_counter() - t0
    env_steps = args.num_scenarios * params.max_steps * (2 if sto else 1)
    summary.update(what, wall_s=wall, env_steps=env_steps, env_steps_per_s=env_steps / wall)
    runs.write_json(out / "summary.json", summary)
    print(f"{title}: predicted {summary['detection_prob_predicted']:.3f}, Monte Carlo "
          f"{summary['detection_prob_monte_carlo']:.3f} +- {summary['stderr']:.3f}, "
          f"separation violations {summary['separation_violations']:.2f} -> {out}")
    return 0

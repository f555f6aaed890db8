"""`oc-mappo bench mc`: Monte Carlo detection at Fig. 7's budget, against the NumPy reference.

`--plans` random plans (default 200) x `--walks` simulated target walks (1000) x the preset's
max_steps (paper: 60), as one jitted `jax.vmap(monte_carlo_detection)` over plans: best of
`--repeats` calls, compile apart. Beside it, in the same run, the reference `np_monte_carlo` on a
few of the same plans, scaled to the full budget (its cost is linear in the plans).
"""

from __future__ import annotations

import argparse
import time

from .common import best_time, compiled, line


def add_args(p: argparse.ArgumentParser) -> None:
    from ..cli.common import add_common_args

    add_common_args(p, out_required=False)
    p.set_defaults(preset="paper")
    p.add_argument("--plans", type=int, default=200, help="plans (200, Fig. 7)")
    p.add_argument("--walks", type=int, default=1000, help="walks per plan (1000)")
    p.add_argument("--repeats", type=int, default=3, help="timed calls, the best kept (3)")
    p.add_argument("--numpy-plans", type=int, default=2, help="plans the NumPy reference runs (2)")


def measure(args) -> dict:
    import jax
    import numpy as np

    from ..cli.common import env_from_args
    from ..env import monte_carlo_detection
    from ..reference import np_monte_carlo

    params, _ = env_from_args(args)
    plans = jax.random.randint(jax.random.PRNGKey(args.seed), (args.plans, params.max_steps, params.num_uavs), 0, 3)
    keys = jax.random.split(jax.random.PRNGKey(args.seed + 1), args.plans)
    mc = jax.vmap(lambda a, k: monte_carlo_detection(params, a, k, args.walks)[0])
    fn, compile_s = compiled(mc, plans, keys)
    sec, p_hat = best_time(fn, plans, keys, repeats=args.repeats)
    rng = np.random.default_rng(args.seed)
    host = np.asarray(plans)
    k = min(args.numpy_plans, args.plans)
    t0 = time.perf_counter()
    p_np = [np_monte_carlo(params, host[i], rng, args.walks)[0] for i in range(k)]
    np_s = (time.perf_counter() - t0) * args.plans / max(k, 1)
    res = {"plans": args.plans, "walks": args.walks, "steps": params.max_steps, "compile_s": compile_s,
           "fig7_budget_s": sec, "goal_s": 2.0, "numpy_budget_s_scaled": np_s, "over_numpy": np_s / sec,
           "walk_steps_per_s": args.plans * args.walks * params.max_steps / sec,
           "max_abs_diff_vs_numpy_first_plans": float(np.max(np.abs(np.asarray(p_hat[:k]) - np.asarray(p_np))))
           if k else None}
    print(f"bench mc: {args.plans} plans x {args.walks} walks x {params.max_steps} steps (compile {compile_s:.1f} s)")
    print(line("Fig. 7 budget", sec, "s", "goal", 2.0, "s"))
    print(line("Fig. 7 budget, NumPy reference", np_s, "s", "JAX", sec, "s"))
    return res

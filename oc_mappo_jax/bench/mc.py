"""`oc-mappo bench mc`: Monte Carlo detection at Fig. 7's budget, against the NumPy reference.

`plans` random plans (default 200) x `walks` simulated target walks (1000) x the scenario's
max_steps (paper: 60), as one jitted `jax.vmap(monte_carlo_detection)` over plans: best of
`repeats` calls, compile apart. Beside it, in the same run, the reference `np_monte_carlo` on a
few of the same plans, scaled to the full budget (its cost is linear in the plans).
"""

from __future__ import annotations

import time

from .common import best_time, compiled, line


def measure(params, *, plans: int = 200, walks: int = 1000, repeats: int = 3, numpy_plans: int = 2,
            seed: int = 0) -> dict:
    """Fig. 7's budget on `params`: the JAX figure and the NumPy reference's on the first
    numpy_plans plans, scaled to all of them."""
    import jax
    import numpy as np

    from ..env import monte_carlo_detection
    from ..reference import np_monte_carlo

    plan_batch = jax.random.randint(jax.random.PRNGKey(seed), (plans, params.max_steps, params.num_uavs), 0, 3)
    keys = jax.random.split(jax.random.PRNGKey(seed + 1), plans)
    mc = jax.vmap(lambda a, k: monte_carlo_detection(params, a, k, walks)[0])
    fn, compile_s = compiled(mc, plan_batch, keys)
    sec, p_hat = best_time(fn, plan_batch, keys, repeats=repeats)
    rng = np.random.default_rng(seed)
    host = np.asarray(plan_batch)
    k = min(numpy_plans, plans)
    t0 = time.perf_counter()
    p_np = [np_monte_carlo(params, host[i], rng, walks)[0] for i in range(k)]
    np_s = (time.perf_counter() - t0) * plans / max(k, 1)
    res = {"plans": plans, "walks": walks, "steps": params.max_steps, "compile_s": compile_s,
           "fig7_budget_s": sec, "goal_s": 2.0, "numpy_budget_s_scaled": np_s, "over_numpy": np_s / sec,
           "walk_steps_per_s": plans * walks * params.max_steps / sec,
           "max_abs_diff_vs_numpy_first_plans": float(np.max(np.abs(np.asarray(p_hat[:k]) - np.asarray(p_np))))
           if k else None}
    print(f"bench mc: {plans} plans x {walks} walks x {params.max_steps} steps (compile {compile_s:.1f} s)")
    print(line("Fig. 7 budget", sec, "s", "goal", 2.0, "s"))
    print(line("Fig. 7 budget, NumPy reference", np_s, "s", "JAX", sec, "s"))
    return res

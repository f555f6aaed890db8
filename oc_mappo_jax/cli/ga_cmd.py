"""`oc-mappo ga`: plan one scenario offline with the genetic algorithm (paper Sec. 6.4, Table 3)
and write a run directory: config.json, metrics.jsonl (best/mean fitness per generation),
plan.json, tracks.png and, last, summary.json."""

from __future__ import annotations

import time

import jax
import numpy as np

from ..env import monte_carlo_detection, predicted_detection_of_plan, rollout
from ..planners.ga import GAConfig, ga_env_steps, make_ga
from ..runs import MetricsLog, prepare_out_dir, write_json, write_plan
from .common import add_common_args, env_from_args

_DEFAULT = GAConfig()


def register(sub) -> None:
    p = sub.add_parser("ga", help="offline genetic-algorithm plan for one scenario", description=__doc__)
    add_common_args(p)
    g = p.add_argument_group("genetic algorithm (defaults: the paper's Table 3)")
    g.add_argument("--iterations", type=int, default=_DEFAULT.iterations, help="generations (300)")
    g.add_argument("--population", type=int, default=_DEFAULT.population, help="population size (100)")
    g.add_argument("--parents", type=int, default=_DEFAULT.parents, help="mating pool: the fittest N (20)")
    g.add_argument("--elites", type=int, default=_DEFAULT.elites, help="carried over unchanged (10)")
    g.add_argument("--mutation-rate", type=float, default=_DEFAULT.mutation_rate,
                   help="per-gene probability of switching to another action (0.1)")
    g.add_argument("--crossover", choices=("one_point", "uniform"), default=_DEFAULT.crossover,
                   help="crossover of two parents' flattened plans (one_point)")
    g.add_argument("--num-walks", type=int, default=10000,
                   help="Monte Carlo target walks against the best plan (10000)")
    p.set_defaults(func=run)


def run(args) -> int:
    params, _spread = env_from_args(args)
    if params.reward_mode != "oc":
        raise ValueError("--reward-mode: the GA optimises the OC objective; use --reward-mode oc")
    if args.num_walks < 1:
        raise ValueError(f"--num-walks: must be >= 1, got {args.num_walks}")
    try:
        config = GAConfig(
            iterations=args.iterations,
            population=args.population,
            parents=args.parents,
            elites=args.elites,
            mutation_rate=args.mutation_rate,
            crossover=args.crossover,
        )
    except ValueError as e:  # "GAConfig.mutation_rate: ..." -> "--mutation-rate (GAConfig.mutation_rate): ..."
        field, _, msg = str(e).partition(": ")
        name = field.removeprefix("GAConfig.")
        raise ValueError(f"--{name.replace('_', '-')} ({field}): {msg}") from None
    out = prepare_out_dir(args.out)
    write_json(out / "config.json", {
        "command": "ga",
        "preset": args.preset,
        "seed": args.seed,
        "num_walks": args.num_walks,
        "env": params.to_dict(),
        "ga": config.to_dict(),
    })

    key = jax.random.PRNGKey(args.seed)
    k_ga, k_mc = jax.random.split(key)
    t0 = time.perf_counter()
    compiled = make_ga(params, config).lower(k_ga).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = jax.block_until_ready(compiled(k_ga))
    wall_s = time.perf_counter() - t0

    log = MetricsLog(out / "metrics.jsonl")
    best_h, mean_h = np.asarray(result.history), np.asarray(result.mean_history)
    for i in range(config.iterations):
        log.write({"generation": i + 1, "best_fitness": float(best_h[i]), "mean_fitness": float(mean_h[i]),
                   "env_steps": (config.population + (i + 1) * (config.population - config.elites))
                   * params.max_steps})

    best = np.asarray(result.best_actions)

    @jax.jit  # one compile instead of op-by-op dispatch of three rollouts
    def score(actions, key):
        p_mc, stderr = monte_carlo_detection(params, actions, key, args.num_walks)
        return rollout(params, actions), predicted_detection_of_plan(params, actions), p_mc, stderr

    traj, p_pred, p_mc, stderr = score(result.best_actions, k_mc)
    p_pred = float(p_pred)
    write_plan(out, params, best, p_pred)

    from ..plotting import plot_tracks

    plot_tracks(out / "tracks.png", params, traj,
                f"GA plan ({args.preset}): J = {float(result.best_fitness):.2f}, P_pred = {p_pred:.3f}")

    env_steps = ga_env_steps(params, config)
    summary = {
        "best_fitness": float(result.best_fitness),
        "initial_best_fitness": float(result.initial_best),
        "detection_prob_predicted": p_pred,
        "detection_prob_monte_carlo": float(p_mc),
        "stderr": float(stderr),
        "num_walks": args.num_walks,
        "separation_violations": int(np.asarray(traj.violations).sum()),
        "wall_s": wall_s,
        "compile_s": compile_s,
        "env_steps": env_steps,
        "env_steps_per_s": env_steps / wall_s if wall_s > 0 else None,
        "device": str(jax.devices()[0]),
    }
    write_json(out / "summary.json", summary)
    print(
        f"ga: best J = {summary['best_fitness']:.3f}, P_pred = {p_pred:.4f}, "
        f"P_mc = {summary['detection_prob_monte_carlo']:.4f} +- {summary['stderr']:.4f}, "
        f"violations = {summary['separation_violations']}, wall {wall_s:.2f} s (+ compile {compile_s:.2f} s), "
        f"{summary['env_steps_per_s']:.3g} env steps/s -> {out}"
    )
    return 0

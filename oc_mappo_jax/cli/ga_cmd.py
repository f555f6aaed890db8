"""`oc-mappo ga`: plan each scenario offline with the genetic algorithm (paper Sec. 6.4, Table 3)
and write a run directory: config.json, metrics.jsonl (best/mean fitness per generation: the mean
over scenarios, and per scenario when there are several), plans.jsonl (one plan per scenario, in
order), plan.json (its first line), tracks.png and, last, summary.json.

The scenarios are those `oc-mappo eval` judges every method on: `--scenarios FILE` (a JSON list of
EnvParams overrides), else every target start within +-target_spread of the nominal one (169 on
`various`: 169 GA runs, vmapped into one program), else the scenario alone. Each scenario gets its
own search with its own key."""

from __future__ import annotations

import dataclasses

import time

import jax
import numpy as np

from ..env import get_preset
from ..evaluate import public, score_plans, write_evaluation
from ..scenarios import scenario_set, stack
from ..planners.ga import CROSSOVERS, MUTATIONS, PAIRINGS, SELECTIONS, GAConfig, ga_env_steps, make_ga, pygad_operators
from ..training.runs import MetricsLog, claimed_out_dir, write_json
from .common import add_common_args, env_from_args

_DEFAULT = GAConfig()


def register(sub) -> None:
    p = sub.add_parser("ga", help="offline genetic-algorithm plan for each scenario", description=__doc__)
    add_common_args(p)
    p.add_argument("--scenarios", metavar="FILE", default=None,
                   help="JSON list of EnvParams overrides, one scenario each (default: the +-target-spread "
                        "square of starts, or the scenario alone)")
    g = p.add_argument_group("genetic algorithm (sizes: the paper's Table 3; operators: planners/ga.py)")
    g.add_argument("--iterations", type=int, default=_DEFAULT.iterations, help="generations (300)")
    g.add_argument("--population", type=int, default=_DEFAULT.population, help="population size (100)")
    g.add_argument("--parents", type=int, default=_DEFAULT.parents, help="mating pool size (20)")
    g.add_argument("--elites", type=int, default=_DEFAULT.elites, help="carried over unchanged (10)")
    g.add_argument("--mutation-rate", type=float, default=_DEFAULT.mutation_rate,
                   help="per-gene mutation probability (0.1)")
    g.add_argument("--crossover", choices=CROSSOVERS, default=_DEFAULT.crossover,
                   help=f"crossover of two parents' flattened plans ({_DEFAULT.crossover})")
    g.add_argument("--selection", choices=SELECTIONS, default=_DEFAULT.selection,
                   help=f"how the mating pool is chosen ({_DEFAULT.selection})")
    g.add_argument("--tournament-size", type=int, default=_DEFAULT.tournament_size,
                   help=f"solutions per tournament, with --selection tournament ({_DEFAULT.tournament_size})")
    g.add_argument("--pairing", choices=PAIRINGS, default=_DEFAULT.pairing,
                   help=f"how offspring pick their two parents in the pool ({_DEFAULT.pairing})")
    g.add_argument("--mutation", choices=MUTATIONS, default=_DEFAULT.mutation,
                   help=f"other: switch to another action; resample: redraw from the initial distribution "
                        f"({_DEFAULT.mutation})")
    g.add_argument("--init-straight", type=float, default=_DEFAULT.init_straight,
                   help=f"probability of straight in random genes; 1/3 = uniform ({_DEFAULT.init_straight})")
    g.add_argument("--no-repair", dest="repair", action="store_false",
                   help="score moves off the grid as clipped instead of repairing them")
    g.add_argument("--pygad-operators", action="store_true",
                   help="PyGAD's default operators on the same sizes (overrides the operator flags)")
    g.add_argument("--num-walks", type=int, default=10000,
                   help="Monte Carlo target walks against each scenario's best plan (10000)")
    p.set_defaults(func=run)


def run(args) -> int:
    params, spread = env_from_args(args)
    if params.reward_mode != "oc":
        raise ValueError("--reward-mode: the GA optimises the OC objective; use --reward-mode oc")
    if args.num_walks < 1:
        raise ValueError(f"--num-walks: must be >= 1, got {args.num_walks}")
    try:
        # every GAConfig field has its flag (register): the config is the flags' values
        config = GAConfig(**{f.name: getattr(args, f.name) for f in dataclasses.fields(GAConfig)})
        if args.pygad_operators:
            config = pygad_operators(config)
    except ValueError as e:  # "GAConfig.mutation_rate: ..." -> "--mutation-rate (GAConfig.mutation_rate): ..."
        field, _, msg = str(e).partition(": ")
        name = field.removeprefix("GAConfig.")
        raise ValueError(f"--{name.replace('_', '-')} ({field}): {msg}") from None
    scenarios, source = scenario_set(params, spread, args.scenarios, spread_given=args.target_spread is not None,
                                     space=get_preset(args.preset).space)
    with claimed_out_dir(args.out) as out:  # created and locked until its summary.json is written
        return _search(args, params, spread, config, scenarios, source, out)


def _search(args, params, spread, config, scenarios, source, out) -> int:
    """The searches, one per scenario, and --out's files."""
    n_scen = len(scenarios)
    write_json(out / "config.json", {
        "command": "ga",
        "preset": args.preset,
        "seed": args.seed,
        "num_walks": args.num_walks,
        "env": params.to_dict(),
        "target_spread": spread,
        "scenarios": source,
        "ga": config.to_dict(),
    })

    key = jax.random.PRNGKey(args.seed)
    k_ga, k_mc = jax.random.split(key)
    batch, keys = stack(scenarios), jax.random.split(k_ga, n_scen)
    # one search per scenario, vmapped: the GA closes over its scenario's (traced) leaves
    search = jax.jit(jax.vmap(lambda p, k: make_ga(p, config)(k)))
    t0 = time.perf_counter()
    compiled = search.lower(batch, keys).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = jax.block_until_ready(compiled(batch, keys))
    wall_s = time.perf_counter() - t0

    log = MetricsLog(out / "metrics.jsonl")
    best_h, mean_h = np.asarray(result.history), np.asarray(result.mean_history)  # [S, iterations]
    for i in range(config.iterations):
        rec = {"generation": i + 1, "best_fitness": float(best_h[:, i].mean()),
               "mean_fitness": float(mean_h[:, i].mean()),
               "env_steps": (config.population + (i + 1) * (config.population - config.elites))
               * params.max_steps * n_scen}
        if n_scen > 1:
            rec["best_fitness_per_scenario"] = best_h[:, i].tolist()
        log.write(rec)

    ev = score_plans(scenarios, result.best_actions, k_mc, args.num_walks)
    fitness = np.asarray(result.best_fitness, np.float64)
    title = f"GA plan ({args.preset}): J = {fitness[0]:.2f}"
    write_evaluation(out, ev, title)

    env_steps = ga_env_steps(params, config) * n_scen
    summary = {
        "best_fitness": float(fitness.mean()),
        "initial_best_fitness": float(np.mean(np.asarray(result.initial_best))),
        **public(ev.figures()),
        "num_walks": args.num_walks,
        "wall_s": wall_s,
        "compile_s": compile_s,
        "env_steps": env_steps,
        "env_steps_per_s": env_steps / wall_s if wall_s > 0 else None,
        "device": str(jax.devices()[0]),
    }
    if n_scen > 1:
        summary["best_fitness_per_scenario"] = fitness.tolist()
    write_json(out / "summary.json", summary)
    print(
        f"ga: best J = {summary['best_fitness']:.3f}, P_pred = {summary['detection_prob_predicted']:.4f}, "
        f"P_mc = {summary['detection_prob_monte_carlo']:.4f} +- {summary['stderr']:.4f} over {n_scen} scenario(s), "
        f"violations = {summary['separation_violations']:.2f}, wall {wall_s:.2f} s (+ compile {compile_s:.2f} s), "
        f"{summary['env_steps_per_s']:.3g} env steps/s -> {out}"
    )
    return 0

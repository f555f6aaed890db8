"""`oc-mappo bench ga`: the JAX genetic algorithm against PyGAD on the same budget, in one run.

Same budget (the paper's Table 3): population 100, 300 generations, 20 parents, 10 elites,
per-gene mutation probability 0.1. Same fitness: the OC objective sum(rollout(params, plan).reward),
one jitted function per call shape. PyGAD runs its default operators (steady-state selection "sss",
single-point crossover, mutation over gene_space [0, 1, 2], keep_elitism); so does the `jax_pygad`
row (`planners.ga.pygad_operators`: one algorithm in two implementations), while the `jax` row runs
our default operators (planners/ga.py: repair of clipped moves, straight-biased genes, random
pairing, two-point crossover), on the same budget.

Rows, each over `seeds` seeds (median reported, per-seed values in the JSON):
- jax:         `make_ga` with the default operators, the whole run as one XLA program (vmap over
               the population, lax.scan over generations). Compile time (lower + compile, once) is
               reported apart from wall time.
- jax_pygad:   `make_ga` with PyGAD's default operators.
- pygad:       PyGAD as usually run: the fitness function is called once per solution, and calls
               the jitted single-plan rollout.
- pygad_batch: PyGAD with fitness_batch_size = population: one call per batch of solutions, which
               calls the vmapped rollout (batches padded to a fixed size so nothing recompiles).
Both PyGAD rows compile their jitted fitness before the clock starts; fitness_s is the time spent
inside the fitness function (the rest of wall_s is PyGAD's own Python). Fitness of PyGAD's best is
re-checked with rollout. env_steps counts the rollout steps the fitness calls simulated.
"""

from __future__ import annotations

import os
import statistics
import time

from .common import preset_name

MODES = ("jax", "jax_pygad", "pygad", "pygad_batch")


def _pygad():
    try:
        import pygad
    except ImportError:
        raise ValueError(
            "PyGAD is not installed: pip install -e '.[bench]' (or pip install pygad), "
            "or measure the jax modes only"
        ) from None
    return pygad


def _measure_jax(params, config, seed: int, compiled=None):
    import jax

    from ..planners.ga import ga_env_steps, make_ga

    compile_s = None
    if compiled is None:
        t0 = time.perf_counter()
        compiled = make_ga(params, config).lower(jax.random.PRNGKey(0)).compile()
        compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = jax.block_until_ready(compiled(jax.random.PRNGKey(seed)))
    wall = time.perf_counter() - t0
    return compiled, {
        "seed": seed,
        "wall_s": wall,
        "compile_s": compile_s,
        "best_fitness": float(res.best_fitness),
        "best_actions": res.best_actions,
        "env_steps": ga_env_steps(params, config),
    }


def _fitness_fns(params, batch: int):
    import jax
    import jax.numpy as jnp

    from ..planners.ga import make_fitness

    fit = make_fitness(params)
    single = jax.jit(fit)
    batched = jax.jit(jax.vmap(fit))
    shape = (params.max_steps, params.num_uavs)
    jax.block_until_ready(single(jnp.zeros(shape, jnp.int32)))  # compile before the clock
    jax.block_until_ready(batched(jnp.zeros((batch, *shape), jnp.int32)))
    return single, batched


def _measure_pygad(params, config, seed: int, batched_mode: bool, fns):
    import numpy as np

    pygad = _pygad()
    single, batched = fns
    t, u = params.max_steps, params.num_uavs
    calls = {"solutions": 0, "fitness_s": 0.0}

    if batched_mode:
        b = config.population

        def fitness_func(ga, solutions, idx):
            t0 = time.perf_counter()
            sols = np.asarray(solutions, np.int32).reshape(-1, t, u)
            n = sols.shape[0]
            calls["solutions"] += n
            pad = np.zeros((b, t, u), np.int32)
            pad[:n] = sols
            out = np.asarray(batched(pad))[:n].tolist()
            calls["fitness_s"] += time.perf_counter() - t0
            return out
    else:

        def fitness_func(ga, solution, idx):
            t0 = time.perf_counter()
            calls["solutions"] += 1
            out = float(single(np.asarray(solution, np.int32).reshape(t, u)))
            calls["fitness_s"] += time.perf_counter() - t0
            return out

    ga = pygad.GA(
        num_generations=config.iterations,
        num_parents_mating=config.parents,
        sol_per_pop=config.population,
        num_genes=t * u,
        gene_space=[0, 1, 2],
        gene_type=int,
        fitness_func=fitness_func,
        fitness_batch_size=config.population if batched_mode else None,
        parent_selection_type="sss",
        crossover_type="single_point",
        mutation_type="random",
        mutation_probability=config.mutation_rate,
        keep_elitism=config.elites,
        random_seed=seed,
        suppress_warnings=True,
    )
    t0 = time.perf_counter()
    ga.run()
    wall = time.perf_counter() - t0
    fit = np.asarray(ga.last_generation_fitness, float)
    i = int(np.argmax(fit))
    best = np.asarray(ga.population[i], np.int32).reshape(t, u)
    return {
        "seed": seed,
        "wall_s": wall,
        "compile_s": None,
        "fitness_s": calls["fitness_s"],  # time inside the fitness function; the rest is PyGAD
        "best_fitness": float(fit[i]),
        "best_actions": best,
        "env_steps": calls["solutions"] * t,
    }


def _fmt(x, spec):
    return "-".rjust(int(spec.split(".")[0] or 0)) if x is None else format(x, spec)


def run(params, *, seeds: int = 5, generations: int = 300, population: int = 100, parents: int = 20,
        elites: int = 10, mutation_rate: float = 0.1, modes: tuple[str, ...] = MODES, seed: int = 0) -> dict:
    """Each of `modes` (the module docstring's rows) on `params` at Table 3's budget (the
    defaults), over seeds seed, seed + 1, ...: the medians and per-seed figures, as written to JSON."""
    import jax
    import jax.numpy as jnp

    from ..env import predicted_detection_of_plan, rollout
    from ..planners.ga import GAConfig, pygad_operators

    if seeds < 1:
        raise ValueError(f"seeds: must be >= 1, got {seeds}")
    bad = [m for m in modes if m not in MODES]
    if bad or not modes:
        raise ValueError(f"modes: expected names among {','.join(MODES)}, got {','.join(modes) or 'none'}")
    config = GAConfig(iterations=generations, population=population, parents=parents, elites=elites,
                      mutation_rate=mutation_rate)
    if any(m.startswith("pygad") for m in modes):
        _pygad()  # fail before any work if it is missing
    run_seeds = [seed + i for i in range(seeds)]
    score = jax.jit(lambda a: (jnp.sum(rollout(params, a).reward), predicted_detection_of_plan(params, a)))

    rows = []
    fns = None
    for mode in modes:
        per_seed = []
        compiled = None
        compile_s = None
        for s in run_seeds:
            if mode.startswith("jax"):
                ops = config if mode == "jax" else pygad_operators(config)
                compiled, r = _measure_jax(params, ops, s, compiled)
                compile_s = r["compile_s"] if compile_s is None else compile_s
            else:
                if fns is None:
                    t0 = time.perf_counter()
                    fns = _fitness_fns(params, config.population)
                    fit_compile_s = time.perf_counter() - t0
                compile_s = fit_compile_s
                r = _measure_pygad(params, config, s, mode == "pygad_batch", fns)
            j, p = score(jnp.asarray(r.pop("best_actions")))
            r["rescored_fitness"] = float(j)
            r["detection_prob_predicted"] = float(p)
            r["env_steps_per_s"] = r["env_steps"] / r["wall_s"]
            per_seed.append(r)
            print(f"  {mode:12s} seed {s}: best J {r['best_fitness']:.3f} (rollout {float(j):.3f}), "
                  f"P_pred {float(p):.4f}, wall {r['wall_s']:.2f} s", flush=True)
        med = lambda k: statistics.median(x[k] for x in per_seed)  # noqa: E731
        rows.append({
            "mode": mode,
            "wall_s": med("wall_s"),
            "compile_s": compile_s,
            "fitness_s": med("fitness_s") if mode.startswith("pygad") else None,
            "best_fitness": med("best_fitness"),
            "detection_prob_predicted": med("detection_prob_predicted"),
            "env_steps": med("env_steps"),
            "env_steps_per_s": med("env_steps_per_s"),
            "per_seed": per_seed,
        })

    base = next((r["wall_s"] for r in rows if r["mode"] == "pygad"), None)
    print(f"\nbench ga: preset {preset_name(params)}, {params.height}x{params.width}, {params.num_uavs} UAVs, "
          f"T={params.max_steps}; population {config.population}, {config.iterations} generations, "
          f"{config.parents} parents, {config.elites} elites, mutation {config.mutation_rate}; "
          f"median over {len(run_seeds)} seeds; device {jax.devices()[0]}")
    hdr = (f"{'mode':12s} {'wall_s':>9s} {'fitness_s':>9s} {'compile_s':>9s} {'speedup':>8s} {'best_J':>8s} "
           f"{'P_pred':>7s} {'steps/s':>10s}")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        sp = base / r["wall_s"] if base else None
        print(f"{r['mode']:12s} {r['wall_s']:9.2f} {_fmt(r['fitness_s'], '9.2f')} {_fmt(r['compile_s'], '9.2f')} "
              f"{_fmt(sp, '7.1f') + 'x' if sp else '       -'} "
              f"{r['best_fitness']:8.3f} {r['detection_prob_predicted']:7.4f} {r['env_steps_per_s']:10.3g}")
    out = {
        "bench": "ga",
        "preset": preset_name(params),
        "env": params.to_dict(),
        "ga": config.to_dict(),
        "ga_pygad_operators": pygad_operators(config).to_dict(),
        "seeds": run_seeds,
        "device": str(jax.devices()[0]),
        "jax_version": jax.__version__,
        "pygad_version": _pygad_version(),
        "cpu_count": os.cpu_count(),
        "rows": rows,
    }
    return out


def _pygad_version():
    try:
        import pygad

        return pygad.__version__
    except ImportError:
        return None

"""The paper's genetic-algorithm baseline (Sec. 6.4, Table 3): an offline planner of the whole
T x U action sequence for one scenario, in one jitted function.

Genome: the plan itself, int32 [T, U] with genes in {0, 1, 2} (turn left, straight, turn right).
Fitness: the OC objective J = sum_t rollout(params, plan).reward, i.e. the same env functions as
everything else; the env reward already subtracts the separation penalty. A move off the grid is
clipped by the env, so every genome is a valid plan and no repair is needed.

Table 3 gives only numbers (300 iterations, population 100, 20 parents, 10 elites, mutation rate
0.1); its vocabulary is PyGAD's (num_parents_mating, keep_elitism, mutation percent), so the
operators default to PyGAD's defaults, which makes `oc-mappo bench ga` compare one algorithm in two
implementations rather than two algorithms:

- selection: steady-state / truncation. The `parents` fittest solutions of the generation are the
  mating pool (PyGAD "sss").
- pairing and crossover: offspring k mates parent k mod K with parent (k+1) mod K (PyGAD's
  pairing); `one_point` (default, PyGAD "single_point") cuts the flattened genome (step-major, so a
  cut may fall inside a step) at a point drawn uniformly from [0, T*U); `uniform` takes each gene
  from either parent with probability 1/2.
- mutation: each gene independently, with probability `mutation_rate`, is replaced by one of the
  two *other* actions, uniformly (PyGAD's mutation_probability with gene_space [0, 1, 2], which
  never redraws the current value).
- elitism: the `elites` fittest solutions pass unchanged (and keep their fitness, so they are not
  re-evaluated); the other population - elites slots are offspring.
- initial population: actions drawn uniformly from {0, 1, 2}.

Why not evosax: its strategies (CMA-ES, OpenES, SimpleGA, ...) search a continuous R^d with
Gaussian perturbations; a three-valued discrete genome would need a rounding/argmax decoding that
changes the operators Table 3 describes (mutation rate as a per-gene resampling probability,
crossover of discrete plans) and adds a dependency for ~40 lines of code. The operators here are
plain jax.random calls, so the whole run (vmap over the population, lax.scan over generations)
compiles to one XLA program.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
from flax import struct

from ..config_io import check_fields
from ..env import NUM_ACTIONS, EnvParams, rollout

CROSSOVERS = ("one_point", "uniform")


@dataclasses.dataclass(frozen=True)
class GAConfig:
    """GA hyper-parameters; defaults are the paper's Table 3. JSON-ready via `to_dict`."""

    iterations: int = 300  # generations after the initial population
    population: int = 100
    parents: int = 20  # mating pool: the fittest `parents` solutions
    elites: int = 10  # carried over unchanged (keep_elitism)
    mutation_rate: float = 0.1  # per-gene probability of switching to another action
    crossover: str = "one_point"  # "one_point" | "uniform"

    def __post_init__(self):
        def bad(field, msg):
            return ValueError(f"GAConfig.{field}: {msg}")

        for name in ("iterations", "population", "parents"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise bad(name, f"must be a positive int, got {v!r}")
        if not isinstance(self.elites, int) or isinstance(self.elites, bool) or self.elites < 0:
            raise bad("elites", f"must be a non-negative int, got {self.elites!r}")
        if self.parents > self.population:
            raise bad("parents", f"{self.parents} exceeds the population {self.population}")
        if self.elites >= self.population:
            raise bad("elites", f"{self.elites} leaves no room for offspring in a population of {self.population}")
        if not 0.0 <= float(self.mutation_rate) <= 1.0:
            raise bad("mutation_rate", f"must lie in [0, 1], got {self.mutation_rate!r}")
        if self.crossover not in CROSSOVERS:
            raise bad("crossover", f"unknown {self.crossover!r}; choose one of {CROSSOVERS}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "GAConfig":
        check_fields(cls, d)
        return cls(**d)


@struct.dataclass
class GAResult:
    best_actions: jax.Array  # [T, U] int32, the fittest plan found
    best_fitness: jax.Array  # [] its fitness, sum(rollout(params, best_actions).reward)
    history: jax.Array  # [iterations] best fitness in the population after each generation
    mean_history: jax.Array  # [iterations] mean fitness of the population after each generation
    initial_best: jax.Array  # [] best fitness of the random initial population
    population: jax.Array  # [P, T, U] final population
    fitness: jax.Array  # [P] its fitness


def make_fitness(params: EnvParams) -> Callable[[jax.Array], jax.Array]:
    """J(plan) = sum_t rollout(params, plan).reward (OC objective minus separation penalties)."""

    def fitness(actions: jax.Array) -> jax.Array:
        return jnp.sum(rollout(params, actions).reward)

    return fitness


def ga_env_steps(params: EnvParams, config: GAConfig) -> int:
    """Env steps one run simulates: the initial population, then population - elites per generation."""
    evals = config.population + config.iterations * (config.population - config.elites)
    return evals * params.max_steps


def random_plans(key: jax.Array, n: int, params: EnvParams) -> jax.Array:
    return jax.random.randint(key, (n, params.max_steps, params.num_uavs), 0, NUM_ACTIONS, jnp.int32)


def make_ga(params: EnvParams, config: GAConfig = GAConfig()) -> Callable[[jax.Array], GAResult]:
    """-> run(key) -> GAResult, jitted: the whole search is one XLA program."""
    fitness = jax.vmap(make_fitness(params))
    pop_n, k_par, n_el = config.population, config.parents, config.elites
    n_off = pop_n - n_el
    t, u = params.max_steps, params.num_uavs
    genes = t * u
    rate = float(config.mutation_rate)
    idx = jnp.arange(n_off)
    mate1, mate2 = idx % k_par, (idx + 1) % k_par

    def offspring(key, pop, order):
        k_cross, k_mut, k_val = jax.random.split(key, 3)
        parents = pop[order[:k_par]].reshape(k_par, genes)
        p1, p2 = parents[mate1], parents[mate2]
        if config.crossover == "one_point":
            cut = jax.random.randint(k_cross, (n_off, 1), 0, genes)
            take1 = jnp.arange(genes)[None, :] < cut
        else:
            take1 = jax.random.bernoulli(k_cross, 0.5, (n_off, genes))
        child = jnp.where(take1, p1, p2)
        flip = jax.random.bernoulli(k_mut, rate, (n_off, genes))
        other = (child + jax.random.randint(k_val, (n_off, genes), 1, NUM_ACTIONS)) % NUM_ACTIONS
        child = jnp.where(flip, other, child)
        return child.reshape(n_off, t, u).astype(jnp.int32)

    def generation(carry, key):
        pop, fit, best_a, best_f = carry
        order = jnp.argsort(-fit)  # stable: ties keep index order
        elites, elite_fit = pop[order[:n_el]], fit[order[:n_el]]
        children = offspring(key, pop, order)
        pop = jnp.concatenate([elites, children])
        fit = jnp.concatenate([elite_fit, fitness(children)])
        i = jnp.argmax(fit)
        better = fit[i] > best_f
        best_a = jnp.where(better, pop[i], best_a)
        best_f = jnp.where(better, fit[i], best_f)
        return (pop, fit, best_a, best_f), (jnp.max(fit), jnp.mean(fit))

    @jax.jit
    def run(key: jax.Array) -> GAResult:
        k_init, k_gen = jax.random.split(key)
        pop = random_plans(k_init, pop_n, params)
        fit = fitness(pop)
        i = jnp.argmax(fit)
        initial_best = fit[i]
        # The best ever is tracked apart: with elites >= 1 it is also in the final population,
        # with elites = 0 it may have been lost from it.
        (pop, fit, best_a, best_f), (best_h, mean_h) = jax.lax.scan(
            generation, (pop, fit, pop[i], fit[i]), jax.random.split(k_gen, config.iterations)
        )
        return GAResult(
            best_actions=best_a,
            best_fitness=best_f,
            history=best_h,
            mean_history=mean_h,
            initial_best=initial_best,
            population=pop,
            fitness=fit,
        )

    return run

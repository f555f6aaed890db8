"""The paper's genetic-algorithm baseline (Sec. 6.4, Table 3): an offline planner of the whole
T x U action sequence for one scenario, in one jitted function.

Genome: the plan itself, int32 [T, U] with genes in {0, 1, 2} (turn left, straight, turn right).
Fitness: the OC objective J = sum_t rollout(params, plan).reward, i.e. the same env functions as
everything else; the env reward already subtracts the separation penalty.

Table 3 fixes only the sizes: 300 iterations, population 100, 20 parents, 10 elites, mutation rate
0.1. The operators are ours to choose. The defaults are those that gave the best plan on that
budget on the paper preset (measured over seeds, see README "Baselines"); each alternative stays
selectable, and `pygad_operators()` gives PyGAD's defaults, which `oc-mappo bench ga` runs against
PyGAD itself:

- repair (default on): a gene the env would clip (a move off the grid; the masked policies can
  never make it) is replaced before the plan is scored, by straight if that is available, else by
  an available turn. The repaired plan is written back into the genome (so the population
  only holds plans a masked policy could play). `repair=False` scores the clipped move as is.
- initial population: each gene straight with probability `init_straight`, else one of the two
  turns (`init_straight` = 1/3 is uniform). Uniform plans are random walks that mostly stay near
  the start corner; a bias towards straight makes first plans that reach the target area.
- selection of the mating pool of `parents` solutions: `truncation` (the fittest `parents`,
  PyGAD's "sss") or `tournament` (each parent the fittest of `tournament_size` drawn uniformly).
- pairing: `random` (each offspring's two parents drawn uniformly from the pool, distinct) or
  `cyclic` (offspring k mates parent k mod K with parent (k+1) mod K, PyGAD's pairing).
- crossover of the flattened genome (step-major): `one_point` (cut drawn uniformly in [1, T*U)),
  `two_point` (the segment between two cuts from the second parent) or `uniform` (each gene from
  either parent with probability 1/2).
- mutation, per gene with probability `mutation_rate`: `other` (replaced by one of the two other
  actions, uniformly, as PyGAD's mutation_probability over gene_space [0, 1, 2] does) or
  `resample` (redrawn uniformly from all three, so one draw in three keeps the gene).
- elitism: the `elites` fittest solutions pass unchanged (and keep their fitness, so they are not
  re-evaluated); the other population - elites slots are offspring.

Why not evosax: its strategies (CMA-ES, OpenES, SimpleGA, ...) search a continuous R^d with
Gaussian perturbations; a three-valued discrete genome would need a rounding/argmax decoding that
changes the operators Table 3 describes (mutation rate as a per-gene resampling probability,
crossover of discrete plans) and adds a dependency for ~60 lines of code. The operators here are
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
from ..env import NUM_ACTIONS, EnvParams, available_actions, reset, rollout, step_state
from ..env import dynamics as dyn

SELECTIONS = ("truncation", "tournament")
PAIRINGS = ("random", "cyclic")
CROSSOVERS = ("one_point", "two_point", "uniform")
MUTATIONS = ("other", "resample")
STRAIGHT = 1


@dataclasses.dataclass(frozen=True)
class GAConfig:
    """GA sizes (the paper's Table 3) and operators (ours). JSON-ready via `to_dict`."""

    iterations: int = 300  # generations after the initial population
    population: int = 100
    parents: int = 20  # mating pool size
    elites: int = 10  # carried over unchanged (keep_elitism)
    mutation_rate: float = 0.1  # per-gene mutation probability
    crossover: str = "two_point"
    selection: str = "truncation"
    tournament_size: int = 3
    pairing: str = "random"
    mutation: str = "resample"
    init_straight: float = 0.8
    repair: bool = True

    def __post_init__(self):
        def bad(field, msg):
            return ValueError(f"GAConfig.{field}: {msg}")

        def is_int(v):
            return isinstance(v, int) and not isinstance(v, bool)

        for name in ("iterations", "population", "parents", "tournament_size"):
            v = getattr(self, name)
            if not is_int(v) or v < 1:
                raise bad(name, f"must be a positive int, got {v!r}")
        if not is_int(self.elites) or self.elites < 0:
            raise bad("elites", f"must be a non-negative int, got {self.elites!r}")
        if self.parents > self.population:
            raise bad("parents", f"{self.parents} exceeds the population {self.population}")
        if self.pairing == "random" and self.parents < 2:
            raise bad("parents", "random pairing needs at least 2 parents")
        if self.elites >= self.population:
            raise bad("elites", f"{self.elites} leaves no room for offspring in a population of {self.population}")
        for name in ("mutation_rate", "init_straight"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= float(v) <= 1.0:
                raise bad(name, f"must lie in [0, 1], got {v!r}")
        for name, choices in (("crossover", CROSSOVERS), ("selection", SELECTIONS), ("pairing", PAIRINGS),
                              ("mutation", MUTATIONS)):
            if getattr(self, name) not in choices:
                raise bad(name, f"unknown {getattr(self, name)!r}; choose one of {choices}")
        if not isinstance(self.repair, bool):
            raise bad("repair", f"must be true or false, got {self.repair!r}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "GAConfig":
        check_fields(cls, d)
        return cls(**d)


def pygad_operators(config: GAConfig = GAConfig()) -> GAConfig:
    """The same sizes with PyGAD's default operators (what `bench ga` compares with PyGAD)."""
    return dataclasses.replace(config, crossover="one_point", selection="truncation", pairing="cyclic",
                               mutation="other", init_straight=1.0 / 3.0, repair=False)


@struct.dataclass
class GAResult:
    best_actions: jax.Array  # [T, U] int32, the fittest plan found (repaired if config.repair)
    best_fitness: jax.Array  # [] its fitness, sum(rollout(params, best_actions).reward)
    history: jax.Array  # [iterations] best fitness in the population after each generation
    mean_history: jax.Array  # [iterations] mean fitness of the population after each generation
    initial_best: jax.Array  # [] best fitness of the initial population
    population: jax.Array  # [P, T, U] final population
    fitness: jax.Array  # [P] its fitness


def make_fitness(params: EnvParams) -> Callable[[jax.Array], jax.Array]:
    """J(plan) = sum_t rollout(params, plan).reward (OC objective minus separation penalties)."""

    def fitness(actions: jax.Array) -> jax.Array:
        return jnp.sum(rollout(params, actions).reward)

    return fitness


def _fix(avail: jax.Array, a: jax.Array) -> jax.Array:
    """a [U] with each action that `avail` [U, 3] rules out replaced by the first available of:
    straight, the opposite turn (a turn off the grid: the other one), the left turn."""
    pick = lambda c: jnp.take_along_axis(avail, c[:, None], axis=1)[:, 0]  # noqa: E731
    opposite = jnp.where(a == STRAIGHT, 0, 2 - a)
    out = jnp.where(pick(opposite), opposite, 2 - opposite)  # straight unavailable: some turn is
    out = jnp.where(avail[:, STRAIGHT], STRAIGHT, out)
    return jnp.where(pick(a), a, out).astype(jnp.int32)


def repair(params: EnvParams, actions: jax.Array) -> jax.Array:
    """The plan with every move the env would clip replaced by an available one (`_fix`: straight
    if it is available, else a turn that is). A plan with no such move comes back unchanged; the repaired
    plan never leaves the grid (a UAV always has an available action except facing out of a
    corner, where all three are clipped and the gene is kept)."""
    pos0 = jnp.asarray(params.uav_starts, jnp.int32).reshape(params.num_uavs, 2)
    head0 = jnp.asarray(params.uav_headings, jnp.int32).reshape(params.num_uavs)

    def body(carry, a):
        pos, heading = carry
        a = _fix(dyn.available_actions(pos, heading, params), a)
        return dyn.move(pos, heading, a, params), a

    _, fixed = jax.lax.scan(body, (pos0, head0), actions.astype(jnp.int32))
    return fixed


def make_repaired_fitness(params: EnvParams) -> Callable[[jax.Array], tuple[jax.Array, jax.Array]]:
    """plan -> (J(repair(plan)), repair(plan)) in one pass: each step's action is fixed with the
    mask the previous env step returned, then played, so the repair costs nearly nothing."""
    if params.reward_mode != "oc":
        params = params.replace(reward_mode="oc")
    key = jax.random.PRNGKey(0)  # the OC reward draws nothing; rollout uses the same key

    def fitness(actions: jax.Array):
        _, state = reset(key, params)

        def body(carry, a):
            state, avail = carry
            a = _fix(avail, a)
            state, reward, _, _, info = step_state(key, state, a, params)
            return (state, info["avail"]), (info["actions"], reward)  # as flown, after any shield

        _, (fixed, reward) = jax.lax.scan(body, (state, available_actions(state, params)),
                                          actions.astype(jnp.int32))
        return jnp.sum(reward), fixed

    return fitness


def ga_env_steps(params: EnvParams, config: GAConfig) -> int:
    """Env steps one run simulates: the initial population, then population - elites per generation."""
    evals = config.population + config.iterations * (config.population - config.elites)
    return evals * params.max_steps


def random_genes(key: jax.Array, shape: tuple, straight: float = 1.0 / 3.0) -> jax.Array:
    """Genes straight with probability `straight`, else either turn with equal probability."""
    k_s, k_t = jax.random.split(key)
    turn = 2 * jax.random.randint(k_t, shape, 0, 2, jnp.int32)  # 0 (left) or 2 (right)
    return jnp.where(jax.random.bernoulli(k_s, straight, shape), STRAIGHT, turn).astype(jnp.int32)


def random_plans(key: jax.Array, n: int, params: EnvParams, straight: float = 1.0 / 3.0) -> jax.Array:
    """[n, T, U] plans of `random_genes`."""
    return random_genes(key, (n, params.max_steps, params.num_uavs), straight)


def _pool(key, fit, order, config: GAConfig) -> jax.Array:
    """Indices of the mating pool."""
    if config.selection == "truncation":
        return order[: config.parents]
    draws = jax.random.randint(key, (config.parents, config.tournament_size), 0, fit.shape[0])
    return jnp.take_along_axis(draws, jnp.argmax(fit[draws], axis=1)[:, None], axis=1)[:, 0]


def _mates(key, n_off: int, config: GAConfig) -> tuple[jax.Array, jax.Array]:
    """Positions in the pool of each offspring's two parents."""
    k = config.parents
    if config.pairing == "cyclic":
        idx = jnp.arange(n_off)
        return idx % k, (idx + 1) % k
    k1, k2 = jax.random.split(key)
    m1 = jax.random.randint(k1, (n_off,), 0, k)
    m2 = (m1 + jax.random.randint(k2, (n_off,), 1, k)) % k  # distinct from m1
    return m1, m2


def _crossover(key, p1, p2, config: GAConfig) -> jax.Array:
    n, genes = p1.shape
    pos = jnp.arange(genes)[None, :]
    if config.crossover == "uniform":
        take1 = jax.random.bernoulli(key, 0.5, (n, genes))
    elif config.crossover == "one_point":
        take1 = pos < jax.random.randint(key, (n, 1), 1, max(genes, 2))
    else:
        cuts = jnp.sort(jax.random.randint(key, (n, 2), 0, genes + 1), axis=1)
        take1 = (pos < cuts[:, :1]) | (pos >= cuts[:, 1:])
    return jnp.where(take1, p1, p2)


def _mutate(key, child, config: GAConfig) -> jax.Array:
    k_mut, k_val = jax.random.split(key)
    flip = jax.random.bernoulli(k_mut, float(config.mutation_rate), child.shape)
    if config.mutation == "other":
        new = (child + jax.random.randint(k_val, child.shape, 1, NUM_ACTIONS)) % NUM_ACTIONS
    else:  # a fresh gene from the initial population's distribution
        new = random_genes(k_val, child.shape, config.init_straight)
    return jnp.where(flip, new, child)


def make_ga(params: EnvParams, config: GAConfig = GAConfig()) -> Callable[[jax.Array], GAResult]:
    """-> run(key) -> GAResult, jitted: the whole search is one XLA program."""
    if config.repair:
        score = jax.vmap(make_repaired_fitness(params))  # -> (fitness, repaired plans)
    else:
        plain = jax.vmap(make_fitness(params))
        score = lambda plans: (plain(plans), plans)  # noqa: E731
    pop_n, n_el = config.population, config.elites
    n_off = pop_n - n_el
    t, u = params.max_steps, params.num_uavs

    def offspring(key, pop, fit, order):
        k_pool, k_mate, k_cross, k_mut = jax.random.split(key, 4)
        pool = pop[_pool(k_pool, fit, order, config)].reshape(config.parents, t * u)
        m1, m2 = _mates(k_mate, n_off, config)
        child = _crossover(k_cross, pool[m1], pool[m2], config)
        child = _mutate(k_mut, child, config)
        return child.reshape(n_off, t, u).astype(jnp.int32)

    def generation(carry, key):
        pop, fit, best_a, best_f = carry
        order = jnp.argsort(-fit)  # stable: ties keep index order
        elites, elite_fit = pop[order[:n_el]], fit[order[:n_el]]
        child_fit, children = score(offspring(key, pop, fit, order))
        pop = jnp.concatenate([elites, children])
        fit = jnp.concatenate([elite_fit, child_fit])
        i = jnp.argmax(fit)
        better = fit[i] > best_f
        best_a = jnp.where(better, pop[i], best_a)
        best_f = jnp.where(better, fit[i], best_f)
        return (pop, fit, best_a, best_f), (jnp.max(fit), jnp.mean(fit))

    @jax.jit
    def run(key: jax.Array) -> GAResult:
        k_init, k_gen = jax.random.split(key)
        fit, pop = score(random_plans(k_init, pop_n, params, config.init_straight))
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

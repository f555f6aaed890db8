"""The JAX GA: end to end on a tiny config, fitness = the rollout's OC objective, elitism keeps
the best, it beats random plans, repaired plans never make a move the env would clip, each
operator does what it says, and `oc-mappo ga` writes a complete run directory."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.cli.main import main
from oc_mappo_jax.env import available_actions, get_preset, reset, rollout, step_state
from oc_mappo_jax.planners import ga as ga_mod
from oc_mappo_jax.planners.ga import (GAConfig, ga_env_steps, make_fitness, make_ga, make_repaired_fitness,
                                      pygad_operators, random_genes, random_plans, repair)

TINY = dataclasses.replace(get_preset("quick").env, max_steps=12)
CFG = GAConfig(iterations=15, population=24, parents=6, elites=3)
FITNESS = jax.jit(jax.vmap(make_fitness(TINY)))  # one compile, batches of CFG.population
J = jax.jit(lambda a: jnp.sum(rollout(TINY, a).reward))  # the objective, straight from rollout


@pytest.fixture(scope="module")
def result():
    return make_ga(TINY, CFG)(jax.random.PRNGKey(0))


def test_shapes(result):
    assert result.best_actions.shape == (TINY.max_steps, TINY.num_uavs)
    assert result.best_actions.dtype == jnp.int32
    assert result.history.shape == (CFG.iterations,)
    assert result.mean_history.shape == (CFG.iterations,)
    assert result.population.shape == (CFG.population, TINY.max_steps, TINY.num_uavs)
    a = np.asarray(result.population)
    assert a.min() >= 0 and a.max() <= 2


def test_best_fitness_is_rollout_reward(result):
    j = float(J(result.best_actions))
    assert float(result.best_fitness) == pytest.approx(j, rel=1e-5, abs=1e-5)
    # the whole final population's fitness too
    np.testing.assert_allclose(np.asarray(FITNESS(result.population)), np.asarray(result.fitness),
                               rtol=1e-5, atol=1e-5)


def test_elitism_never_loses_the_best(result):
    h = np.asarray(result.history)
    assert np.all(np.diff(h) >= 0)
    assert h[0] >= float(result.initial_best)
    assert float(result.best_fitness) == pytest.approx(h[-1])
    assert float(result.best_fitness) > float(result.initial_best)  # it learned something


def test_beats_random_plans(result):
    plans = random_plans(jax.random.PRNGKey(1), 8 * CFG.population, TINY)
    rand = jnp.concatenate([FITNESS(b) for b in plans.reshape(8, CFG.population, *plans.shape[1:])])
    assert float(result.best_fitness) > float(jnp.max(rand))


def test_config_validation_and_json():
    d = GAConfig().to_dict()
    # Table 3's sizes are the defaults
    assert {k: d[k] for k in ("iterations", "population", "parents", "elites", "mutation_rate")} == {
        "iterations": 300, "population": 100, "parents": 20, "elites": 10, "mutation_rate": 0.1}
    assert GAConfig.from_dict(json.loads(json.dumps(d))) == GAConfig()
    py = pygad_operators()
    assert (py.crossover, py.selection, py.pairing, py.mutation, py.repair) == (
        "one_point", "truncation", "cyclic", "other", False)
    assert py.init_straight == pytest.approx(1 / 3) and py.population == 100
    for bad in ({"elites": 100}, {"parents": 101}, {"mutation_rate": 1.5}, {"crossover": "x"},
                {"iterations": 0}, {"selection": "roulette"}, {"pairing": "x"}, {"mutation": "x"},
                {"init_straight": -0.1}, {"repair": 1}, {"tournament_size": 0}):
        with pytest.raises(ValueError, match="GAConfig." + next(iter(bad))):
            GAConfig(**bad)
    assert ga_env_steps(TINY, CFG) == (24 + 15 * 21) * 12


def test_cli_writes_run_dir(tmp_path, capsys):
    out = tmp_path / "ga"
    rc = main(["ga", "--preset", "quick", "--max-steps", "12", "--out", str(out), "--iterations", "5",
               "--population", "16", "--parents", "4", "--elites", "2", "--num-walks", "500", "--seed", "3"])
    assert rc == 0
    for name in ("config.json", "plan.json", "summary.json", "metrics.jsonl", "tracks.png"):
        assert (out / name).is_file(), name
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["ga"]["iterations"] == 5 and cfg["env"]["max_steps"] == 12
    s = json.loads((out / "summary.json").read_text())
    for k in ("detection_prob_predicted", "detection_prob_monte_carlo", "stderr", "separation_violations",
              "wall_s", "compile_s", "env_steps", "env_steps_per_s", "best_fitness"):
        assert k in s, k
    assert 0.0 < s["detection_prob_predicted"] < 1.0
    assert abs(s["detection_prob_monte_carlo"] - s["detection_prob_predicted"]) < 5 * s["stderr"] + 0.02
    lines = (out / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 5 and "best_fitness" in json.loads(lines[0])
    plan = json.loads((out / "plan.json").read_text())
    assert plan["scenario"] == TINY.to_dict()
    j = float(J(jnp.asarray(plan["actions"], jnp.int32)))
    assert j == pytest.approx(s["best_fitness"], rel=1e-5, abs=1e-5)
    # an existing run directory is refused with a clean error
    assert main(["ga", "--preset", "quick", "--out", str(out), "--iterations", "1"]) == 2
    assert "not empty" in capsys.readouterr().err
    assert main(["ga", "--preset", "quick", "--out", str(tmp_path / "x"), "--elites", "100"]) == 2
    assert "--elites" in capsys.readouterr().err


# ------------------------------------------------------------------ repair: no clipped moves
# the env's reset, step and mask, each one program (op by op, the plan checks below took seconds)
_reset = jax.jit(lambda params: reset(jax.random.PRNGKey(0), params)[1], static_argnums=0)
_step = jax.jit(lambda state, a, params: step_state(jax.random.PRNGKey(0), state, a, params)[0], static_argnums=2)
_available = jax.jit(available_actions, static_argnums=1)


def clipped_moves(params, plan) -> int:
    """How many of the plan's moves the env would clip (actions the mask rules out), by env.step."""
    state = _reset(params)
    bad = 0
    for a in np.asarray(plan):
        avail = np.asarray(_available(state, params))
        bad += int(sum(not avail[u, a[u]] for u in range(params.num_uavs)))
        state = _step(state, jnp.asarray(a), params)
    return bad


CORNER = dataclasses.replace(TINY, max_steps=10)  # from the lower-left corner: clipping is common


def test_repair_removes_every_clipped_move_and_keeps_the_rest():
    plans = np.asarray(random_plans(jax.random.PRNGKey(2), 6, CORNER))
    fixed = np.asarray(jax.jit(jax.vmap(lambda a: repair(CORNER, a)))(jnp.asarray(plans)))  # (op by op: seconds)
    assert sum(clipped_moves(CORNER, p) for p in plans) > 0  # the test means something
    for p, f in zip(plans, fixed):
        assert clipped_moves(CORNER, f) == 0
        # a gene changes only where the move was clipped, and the first change is one
        diff = np.argwhere(p != f)
        if len(diff):
            t, u = diff[0]
            state = _reset(CORNER)
            for a in f[:t]:
                state = _step(state, jnp.asarray(a), CORNER)
            assert not bool(_available(state, CORNER)[u, p[t, u]])
    np.testing.assert_array_equal(np.asarray(jax.jit(lambda a: repair(CORNER, a))(jnp.asarray(fixed[0]))),
                                  fixed[0])  # idempotent


def test_repaired_fitness_is_the_rollout_of_the_repaired_plan():
    plans = random_plans(jax.random.PRNGKey(3), 4, CORNER)
    # each a program of its own (op by op: seconds), so no compile shares work between them
    j, fixed = jax.jit(jax.vmap(make_repaired_fitness(CORNER)))(plans)
    np.testing.assert_array_equal(np.asarray(fixed), np.asarray(jax.jit(jax.vmap(lambda a: repair(CORNER, a)))(plans)))
    want = jax.jit(jax.vmap(lambda a: jnp.sum(rollout(CORNER, a).reward)))(fixed)
    np.testing.assert_allclose(np.asarray(j), np.asarray(want), rtol=1e-5, atol=1e-5)


def test_ga_population_holds_only_playable_plans(result):
    assert CFG.repair
    for p in np.asarray(result.population)[:5]:
        assert clipped_moves(TINY, p) == 0


# ------------------------------------------------------------------ the operators
def test_random_genes_straight_share():
    for share in (1 / 3, 0.8):
        g = np.asarray(random_genes(jax.random.PRNGKey(4), (20000,), share))
        assert abs(np.mean(g == 1) - share) < 0.015
        assert abs(np.mean(g == 0) - np.mean(g == 2)) < 0.02 and set(np.unique(g)) <= {0, 1, 2}


@pytest.mark.parametrize("kind", ["one_point", "two_point", "uniform"])
def test_crossover_takes_each_gene_from_a_parent(kind):
    cfg = GAConfig(crossover=kind)
    p1, p2 = jnp.zeros((200, 30), jnp.int32), jnp.ones((200, 30), jnp.int32)
    child = np.asarray(ga_mod._crossover(jax.random.PRNGKey(5), p1, p2, cfg))
    switches = np.sum(np.diff(child, axis=1) != 0, axis=1)
    if kind == "one_point":  # a prefix of p1, then p2, with a proper cut
        assert np.all(switches == 1) and np.all(child[:, 0] == 0) and np.all(child[:, -1] == 1)
    elif kind == "two_point":  # at most one segment of p2 inside p1
        assert np.all(switches <= 2) and np.all((child[:, 0] == 0) | (child[:, -1] == 0) | (switches == 0))
    else:
        assert abs(child.mean() - 0.5) < 0.03 and switches.mean() > 10


def test_mutation_rate_and_kinds():
    child = jnp.ones((400, 50), jnp.int32)
    other = np.asarray(ga_mod._mutate(jax.random.PRNGKey(6), child, GAConfig(mutation="other", mutation_rate=0.1)))
    assert abs(np.mean(other != 1) - 0.1) < 0.01  # "other" always changes a mutated gene
    res = np.asarray(ga_mod._mutate(jax.random.PRNGKey(6), child, GAConfig(mutation="resample", mutation_rate=0.1,
                                                                           init_straight=0.8)))
    assert abs(np.mean(res != 1) - 0.1 * 0.2) < 0.006  # resampling keeps straight 4 times in 5


def test_tournament_pool_and_random_pairing():
    fit = jnp.arange(50.0)
    cfg = GAConfig(population=50, parents=20, elites=2, selection="tournament", tournament_size=3)
    pool = np.asarray(ga_mod._pool(jax.random.PRNGKey(7), fit, jnp.argsort(-fit), cfg))
    assert pool.shape == (20,) and pool.mean() > 30  # the fittest of 3 draws: mean 3/4 of the range
    trunc = np.asarray(ga_mod._pool(jax.random.PRNGKey(7), fit, jnp.argsort(-fit), GAConfig(population=50)))
    assert sorted(trunc) == list(range(30, 50))
    m1, m2 = (np.asarray(x) for x in ga_mod._mates(jax.random.PRNGKey(8), 90, GAConfig()))
    assert np.all(m1 != m2) and m1.min() >= 0 and max(m1.max(), m2.max()) < 20 and len(set(m1)) > 10


def test_pygad_operators_run_and_keep_unrepaired_plans():
    res = make_ga(CORNER, pygad_operators(dataclasses.replace(CFG, iterations=3)))(jax.random.PRNGKey(9))
    np.testing.assert_allclose(np.asarray(FITNESS_CORNER(res.population)), np.asarray(res.fitness),
                               rtol=1e-5, atol=1e-5)


FITNESS_CORNER = jax.jit(jax.vmap(make_fitness(CORNER)))

"""The JAX GA: end to end on a tiny config, fitness = the rollout's OC objective, elitism keeps
the best, it beats random plans, and `oc-mappo ga` writes a complete run directory."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.cli.main import main
from oc_mappo_jax.env import get_preset, rollout
from oc_mappo_jax.planners.ga import GAConfig, ga_env_steps, make_fitness, make_ga, random_plans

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
    assert d == {"iterations": 300, "population": 100, "parents": 20, "elites": 10,
                 "mutation_rate": 0.1, "crossover": "one_point"}
    assert GAConfig.from_dict(json.loads(json.dumps(d))) == GAConfig()
    for bad in ({"elites": 100}, {"parents": 101}, {"mutation_rate": 1.5}, {"crossover": "x"},
                {"iterations": 0}):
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

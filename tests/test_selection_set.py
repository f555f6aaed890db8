"""What a run chooses by: train's best checkpoint and improve's rounds are chosen on the space's
validation set, never on its evaluation set (a tiny space with both, on the tiny grid)."""

import json

import jax
import numpy as np
import pytest

from oc_mappo_jax.env import SPACES, ScenarioSpace
from oc_mappo_jax.evaluate import make_quick_eval
from oc_mappo_jax.scenarios import load_scenarios
from oc_mappo_jax.training.improve import validation_scenarios
from oc_mappo_jax.training.programs import ProgramCache, build_algorithm

from helpers import tiny_config

# the validation targets sit beside the formation (found at once), the evaluation's across the grid:
# a policy scores differently on the two, so the figure the trainer keeps names its set
VALIDATION = [{"target_start": [1, 1], "time_since_lost": 0}, {"target_start": [2, 2], "time_since_lost": 0}]
EVALUATION = [{"target_start": [7, 7], "time_since_lost": 3}, {"target_start": [6, 7], "time_since_lost": 3}]


@pytest.fixture
def space_with_both_sets(tmp_path, monkeypatch):
    files = {}
    for name, entries in (("eval", EVALUATION), ("valid", VALIDATION)):
        files[name] = tmp_path / f"tiny_{name}.json"
        files[name].write_text(json.dumps(entries))
    # an absolute file name: scenarios.py's DATA / name is that file
    space = ScenarioSpace("tiny-sets", "the tiny grid's spread space, with both committed sets",
                          eval_file=str(files["eval"]), validation_file=str(files["valid"]))
    monkeypatch.setitem(SPACES, space.name, space)
    return space.name


def test_the_best_checkpoint_and_the_rounds_are_chosen_on_the_validation_set(space_with_both_sets):
    config = tiny_config(scenario_space=space_with_both_sets)
    valid, evaluation = (load_scenarios(f, config.env) for f in (SPACES[space_with_both_sets].validation_file,
                                                                 SPACES[space_with_both_sets].eval_file))
    algo = build_algorithm(config)
    keys = jax.random.split(jax.random.PRNGKey(0), 1)
    params = algo.policy_params(algo.init_seeds(keys))
    kept_by = float(ProgramCache().get(config, algo, 1).quick_eval(params, keys)[0])
    on = {name: float(make_quick_eval(algo.make_policy, scen)(params, keys)[0])
          for name, scen in (("validation", valid), ("evaluation", evaluation))}
    assert abs(on["validation"] - on["evaluation"]) > 0.05  # the two sets tell apart
    assert kept_by == pytest.approx(on["validation"], abs=1e-6)
    # improve's rounds: the same validation set, and config.json says which
    scen, where = validation_scenarios(config)
    assert [np.asarray(s.target_start).tolist() for s in scen] == [e["target_start"] for e in VALIDATION]
    assert "validation set" in where["source"] and "no validation set" not in where["source"]

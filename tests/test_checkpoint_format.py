"""Checkpoints record their format; a step of format 1 (MAPPO's state before it was named Params /
OptStates) loads into today's learner state, leaf for leaf, and a newer format is refused."""

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import pytest

from oc_mappo_jax.agents.mappo import make_trainer
from oc_mappo_jax.training.checkpoint import FORMAT, Checkpoints, digest

from helpers import tiny_config


@pytest.fixture(scope="module")
def state():
    """A one-member learner state and its best-policy record, every optimiser leaf distinct."""
    ls = make_trainer(tiny_config()).init_seeds(jax.random.split(jax.random.PRNGKey(0), 1))

    def marked(chain, base):
        adam = chain[1][0]
        adam = adam._replace(count=adam.count + 7, mu=jax.tree.map(lambda x: x + base, adam.mu),
                             nu=jax.tree.map(lambda x: x + base + 1.0, adam.nu))
        return (chain[0], (adam, *chain[1][1:]), *chain[2:])

    ls = ls.replace(opt=ls.opt._replace(actor=marked(ls.opt.actor, 1.0), critic=marked(ls.opt.critic, 3.0)))
    best = {"params": ls.params.actor, "eval": np.full(1, 0.5, np.float32), "update": np.full(1, 4, np.int32)}
    return ls, best


def _save_raw(directory, step, tree, meta):
    manager = ocp.CheckpointManager(directory)
    manager.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(tree), meta=ocp.args.JsonSave(meta)))
    manager.wait_until_finished()
    manager.close()


def _format_1(ls):
    """The tree format 1 saved: RunnerState's field names, each optimiser state Adam's alone."""
    return {"actor_params": ls.params.actor, "critic_params": ls.params.critic,
            "actor_opt": ls.opt.actor[1][0], "critic_opt": ls.opt.critic[1][0], "env_state": ls.env_state,
            "episodes": ls.episodes, "key": ls.key, "update": ls.update, "hparams": ls.hparams}


def test_a_format_1_step_loads_into_the_learner_state(tmp_path, state):
    ls, best = state
    old = [_format_1(ls), best]
    _save_raw(tmp_path / "old", 4, old, {"update": 4, "wall_s": 1.5,
                                         "digest": np.asarray(digest(old)).tolist()})
    got, meta = Checkpoints(tmp_path / "old").restore((ls, best))
    assert meta == {"update": 4, "wall_s": 1.5}
    assert jax.tree.structure(got) == jax.tree.structure((ls, best))
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves((ls, best))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_a_save_records_the_format_and_a_newer_one_is_refused(tmp_path, state):
    ls, best = state
    ckpt = Checkpoints(tmp_path / "new")
    ckpt.save(2, (ls, best), {"update": 2, "wall_s": 0.0})
    ckpt.close()
    manager = ocp.CheckpointManager(tmp_path / "new")
    assert manager.restore(2, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]["format"] == FORMAT
    manager.close()
    _save_raw(tmp_path / "newer", 2, [ls, best], {"update": 2, "wall_s": 0.0, "format": FORMAT + 1})
    with pytest.raises(ValueError, match=f"format {FORMAT + 1}, newer than"):
        Checkpoints(tmp_path / "newer").restore((ls, best))


def test_a_format_1_step_of_other_shapes_is_refused_in_one_line(tmp_path, state):
    ls, best = state
    old = _format_1(ls)
    old["critic_params"] = jax.tree.map(lambda x: jnp.zeros(x.shape + (2,), x.dtype), old["critic_params"])
    _save_raw(tmp_path / "other", 4, [old, best], {"update": 4, "wall_s": 0.0})
    with pytest.raises(ValueError, match=r"\(step 4\) does not match the config: 0/params/critic/") as e:
        Checkpoints(tmp_path / "other").restore((ls, best))
    assert "\n" not in str(e.value)

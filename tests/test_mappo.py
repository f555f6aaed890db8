"""The fused MAPPO trainer: ratio maths, masking, data order, learning, seeds."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.agents.config import default_config
from oc_mappo_jax.agents.mappo import clipped_surrogate, flatten_steps, make_train, make_trainer
from oc_mappo_jax.env import available_actions
from oc_mappo_jax.evaluate import actor_policy, make_evaluator
from oc_mappo_jax.planners.classic import get_policy

from helpers import TINY_ENV, tiny_config

def test_joint_ratio_is_product_of_per_uav_ratios():
    rng = np.random.default_rng(1)
    logp, logp_old = (jnp.asarray(rng.normal(size=(7, 3)) * 0.1) for _ in range(2))
    adv = jnp.asarray(rng.normal(size=7))
    _, ratio, _ = clipped_surrogate(logp, logp_old, adv, 0.2, "joint")
    per_uav = np.exp(np.asarray(logp) - np.asarray(logp_old))
    np.testing.assert_allclose(np.asarray(ratio), per_uav.prod(-1), rtol=1e-5)
    _, ratio_pa, _ = clipped_surrogate(logp, logp_old, adv, 0.2, "per_agent")
    np.testing.assert_allclose(np.asarray(ratio_pa), per_uav, rtol=1e-5)
    # the clipped objective by hand, joint mode
    r, a = per_uav.prod(-1), np.asarray(adv)
    expect = -np.mean(np.minimum(r * a, np.clip(r, 0.8, 1.2) * a))
    loss, _, _ = clipped_surrogate(logp, logp_old, adv, 0.2, "joint")
    assert float(loss) == pytest.approx(expect, rel=1e-5)


@pytest.fixture(scope="module")
def collected():
    config = tiny_config()
    trainer = make_trainer(config)
    rs = jax.jit(trainer.init)(jax.random.PRNGKey(0))  # (each a program: op by op is seconds)
    rs, traj, _ = jax.jit(trainer.collect)(rs)
    data = flatten_steps((traj, *jax.jit(trainer.advantages)(rs, traj)))
    return config, trainer, rs, data, traj


def test_masked_actions_are_never_sampled(collected):
    config, _, _, (batch, _, _), _ = collected
    state = batch.state
    avail = jax.jit(jax.vmap(lambda s: available_actions(s, config.env)))(state)  # [B, U, 3]
    taken = np.take_along_axis(np.asarray(avail), np.asarray(batch.actions)[..., None], -1)
    assert taken.all()
    assert not np.asarray(avail).all(), "the tiny grid must have unavailable actions for this test to bite"


def test_stored_logp_and_values_match_recomputation_in_loss_order(collected):
    """The flattened [T*N] batch the loss sees lines up env by env, UAV by UAV, with the rollout."""
    _, trainer, rs, (batch, adv, ret), traj = collected
    state = batch.state

    def recompute(params, state, actions):  # one program (op by op: seconds)
        lg = jax.vmap(trainer.logits_fn, (None, 0))(params.actor, state)
        logp = jnp.take_along_axis(jax.nn.log_softmax(lg), actions[..., None], -1)[..., 0]
        return logp, jax.vmap(trainer.value_fn, (None, 0))(params.critic, state)

    logp, v = jax.jit(recompute)(rs.params, state, batch.actions)
    np.testing.assert_allclose(np.asarray(logp), np.asarray(batch.logp), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(v), np.asarray(batch.value), rtol=1e-5, atol=1e-5)
    # and the flattening is step-major: sample i*N + e is step i of env e
    n = traj.state.pos.shape[1]
    np.testing.assert_array_equal(np.asarray(batch.state.pos[3 * n + 2]), np.asarray(traj.state.pos[3, 2]))
    np.testing.assert_allclose(np.asarray(ret - adv), np.asarray(batch.value), rtol=1e-5, atol=1e-5)


@pytest.mark.slow
def test_trains_past_random_on_quick_preset():
    """Measured: random 0.43 predicted detection on `quick`, 12 updates of this config 0.85 (argmax);
    the training curve's mean over its first 4 updates 0.47, over its last 4 0.78."""
    config = default_config("quick", num_envs=32, rollout_steps=48, num_updates=12, eval_envs=16)
    rs, metrics = jax.jit(make_train(config))(jax.random.PRNGKey(0))
    trainer = make_trainer(config)
    evaluate = make_evaluator(config.env, 16, 10, 0)
    trained, *_ = jax.jit(lambda k: evaluate(actor_policy(trainer.logits_fn, rs.params.actor, True), k,
                                             with_mc=False))(jax.random.PRNGKey(1))
    rand, *_ = jax.jit(lambda k: evaluate(get_policy("random", config.env), k, with_mc=False))(jax.random.PRNGKey(1))
    p_trained, p_random = float(trained["detection_prob_predicted"]), float(rand["detection_prob_predicted"])
    print(f"quick preset: trained {p_trained:.3f} vs random {p_random:.3f}")
    assert p_trained > p_random + 0.15
    curve = np.asarray(metrics["detection_prob_predicted"])
    assert curve[-4:].mean() > curve[:4].mean() + 0.03  # the training curve rises


def test_sparse_reward_baseline_trains_end_to_end():
    """reward_mode='sparse' (paper Fig. 6 baseline) is one flag: a hidden target, reward 1 on detection,
    episodes that end early (terminated) and are not bootstrapped."""
    env = TINY_ENV.replace(reward_mode="sparse", p_detect=1.0, target_start=(2, 2), time_since_lost=0)
    config = tiny_config(env=env, num_updates=2)
    rs, m = jax.jit(make_train(config))(jax.random.PRNGKey(0))
    assert np.all(np.asarray(m["detection_rate_sampled"]) > 0)  # targets near the start get found
    assert np.all(np.isfinite(np.asarray(m["actor_loss"])))
    assert np.all(np.asarray(m["episode_return"]) <= 1.0)  # at most one unit of reward per episode

"""GAE against a plain NumPy reference, and the finite horizon: the time limit ends the problem."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.agents.config import TrainConfig
from oc_mappo_jax.agents.gae import gae
from oc_mappo_jax.agents.mappo import make_trainer

from helpers import TINY_ENV


def gae_reference(reward, value, last_value, done, gamma, lam):
    """Written from the definition, one environment and one step at a time."""
    t_len, n = reward.shape
    adv = np.zeros((t_len, n))
    for e in range(n):
        acc = 0.0
        for t in reversed(range(t_len)):
            if done[t, e]:
                v_next, acc = 0.0, 0.0  # found or out of time: no future
            else:
                v_next = value[t + 1, e] if t + 1 < t_len else last_value[e]  # cut by the rollout
            delta = reward[t, e] + gamma * v_next - value[t, e]
            acc = delta + gamma * lam * acc
            adv[t, e] = acc
    return adv, adv + value


def test_gae_matches_reference():
    rng = np.random.default_rng(0)
    t_len, n = 13, 5
    reward, value = (rng.normal(size=(t_len, n)).astype(np.float32) for _ in range(2))
    last_value = rng.normal(size=n).astype(np.float32)
    done = rng.random((t_len, n)) < 0.25
    assert done.any() and not done[-1].all()
    adv, ret = gae(*map(jnp.asarray, (reward, value, last_value, done)), 0.99, 0.95)
    adv_ref, ret_ref = gae_reference(reward, value, last_value, done, 0.99, 0.95)
    np.testing.assert_allclose(np.asarray(adv), adv_ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(ret), ret_ref, rtol=1e-5, atol=1e-5)


def test_rollout_cut_bootstraps_and_episode_end_does_not():
    r, v, lv = jnp.ones((1, 1)), jnp.zeros((1, 1)), jnp.full((1,), 5.0)
    adv_cut, _ = gae(r, v, lv, jnp.zeros((1, 1), bool), 0.5, 1.0)
    adv_end, _ = gae(r, v, lv, jnp.ones((1, 1), bool), 0.5, 1.0)
    assert float(adv_cut[0, 0]) == pytest.approx(1.0 + 0.5 * 5.0)
    assert float(adv_end[0, 0]) == pytest.approx(1.0)


def _deterministic_rollout():
    """A real rollout of the trainer on an episode that the rollout holds whole (T = max_steps):
    the OC reward is deterministic given the actions, so the reward-to-go is exact."""
    config = TrainConfig(env=TINY_ENV, preset="tiny", num_envs=3, rollout_steps=TINY_ENV.max_steps, num_updates=1,
                         num_minibatches=1, conv_features=(8, 8), conv_patches=(2, 2), hidden=16, gae_lambda=1.0)
    trainer = make_trainer(config)
    rs = jax.jit(trainer.init)(jax.random.PRNGKey(0))  # (each a program: op by op is seconds)
    rs, traj, _ = jax.jit(trainer.collect)(rs)
    adv, ret = jax.jit(trainer.advantages)(rs, traj)
    return config, traj, np.asarray(ret), np.asarray(adv)


def test_value_targets_are_the_discounted_reward_to_go():
    config, traj, ret, _ = _deterministic_rollout()
    reward = np.asarray(traj.reward, np.float64)
    done = np.asarray(traj.terminated | traj.truncated)
    assert done[-1].all() and done[:-1].sum() == 0  # one whole episode per env, ended by the time limit
    rtg = np.zeros_like(reward)
    acc = np.zeros(reward.shape[1])
    for t in reversed(range(reward.shape[0])):
        acc = reward[t] + config.gamma * acc
        rtg[t] = acc
    np.testing.assert_allclose(ret, rtg, rtol=1e-4, atol=1e-4)
    # at the last step the target is the last reward: nothing is bootstrapped past the time limit
    np.testing.assert_allclose(ret[-1], reward[-1], rtol=1e-6, atol=1e-6)
    assert np.abs(reward).max() > 0.1  # the check bites: the rewards are not all zero


def test_last_step_target_is_the_last_reward_for_any_lambda():
    rng = np.random.default_rng(3)
    reward, value = (rng.normal(size=(6, 4)).astype(np.float32) for _ in range(2))
    done = np.zeros((6, 4), bool)
    done[-1] = True
    for lam in (0.0, 0.5, 0.95):
        _, ret = gae(jnp.asarray(reward), jnp.asarray(value), jnp.full(4, 100.0), jnp.asarray(done), 0.99, lam)
        np.testing.assert_allclose(np.asarray(ret)[-1], reward[-1], rtol=1e-6)

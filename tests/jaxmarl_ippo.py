"""A small IPPO in the style of JaxMARL's feed-forward baselines (PureJaxRL layout: LogWrapper,
agents batched into one actor axis, one shared actor-critic MLP, GAE, clipped PPO over epochs and
minibatches, everything under one jit), written here to train on the JaxMARL adapter in a test.
Action masks from get_avail_actions are applied to the logits."""

from __future__ import annotations

from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax.training.train_state import TrainState
from jaxmarl.wrappers.baselines import LogWrapper


class ActorCritic(nn.Module):
    num_actions: int
    hidden: int = 64

    @nn.compact
    def __call__(self, x):
        init = nn.initializers.orthogonal(np.sqrt(2))
        a = nn.tanh(nn.Dense(self.hidden, kernel_init=init)(x))
        a = nn.tanh(nn.Dense(self.hidden, kernel_init=init)(a))
        logits = nn.Dense(self.num_actions, kernel_init=nn.initializers.orthogonal(0.01))(a)
        v = nn.tanh(nn.Dense(self.hidden, kernel_init=init)(x))
        v = nn.tanh(nn.Dense(self.hidden, kernel_init=init)(v))
        return logits, nn.Dense(1, kernel_init=nn.initializers.orthogonal(1.0))(v)[..., 0]


class Transition(NamedTuple):
    done: jax.Array
    action: jax.Array
    value: jax.Array
    reward: jax.Array
    log_prob: jax.Array
    obs: jax.Array
    avail: jax.Array
    info: dict


def batchify(x: dict, agents, num_actors):
    return jnp.stack([x[a] for a in agents]).reshape((num_actors, -1))


def unbatchify(x, agents, num_envs):
    x = x.reshape((len(agents), num_envs))
    return {a: x[i] for i, a in enumerate(agents)}


def make_train(env, num_envs=8, num_steps=24, num_updates=4, update_epochs=2, num_minibatches=2, lr=3e-3,
               gamma=0.99, gae_lambda=0.95, clip_eps=0.2, ent_coef=0.01, vf_coef=0.5):
    agents = env.agents
    num_actors = env.num_agents * num_envs
    env = LogWrapper(env)

    def masked(logits, avail):
        return jnp.where(avail, logits, -1e9)

    def train(rng):
        net = ActorCritic(env.action_space(agents[0]).n)
        rng, k_init, k_reset = jax.random.split(rng, 3)
        params = net.init(k_init, jnp.zeros(env.observation_space(agents[0]).shape))
        state = TrainState.create(apply_fn=net.apply, params=params,
                                  tx=optax.chain(optax.clip_by_global_norm(0.5), optax.adam(lr, eps=1e-5)))
        obs, env_state = jax.vmap(env.reset)(jax.random.split(k_reset, num_envs))

        def update(runner, _):
            def env_step(runner, _):
                state, env_state, obs, rng = runner
                avail = jax.vmap(env.get_avail_actions)(env_state.env_state)
                avail_b = batchify(avail, agents, num_actors)
                obs_b = batchify(obs, agents, num_actors)
                logits, value = net.apply(state.params, obs_b)
                logits = masked(logits, avail_b)
                rng, k_act, k_step = jax.random.split(rng, 3)
                action = jax.random.categorical(k_act, logits)
                log_prob = jnp.take_along_axis(jax.nn.log_softmax(logits), action[:, None], -1)[:, 0]
                obs, env_state, reward, done, info = jax.vmap(env.step)(
                    jax.random.split(k_step, num_envs), env_state, unbatchify(action, agents, num_envs))
                info = jax.tree.map(lambda x: x.swapaxes(0, 1).reshape(num_actors), info)
                tr = Transition(batchify(done, agents, num_actors)[:, 0], action, value,
                                batchify(reward, agents, num_actors)[:, 0], log_prob, obs_b, avail_b, info)
                return (state, env_state, obs, rng), tr

            runner, traj = jax.lax.scan(env_step, runner, None, num_steps)
            state, env_state, obs, rng = runner
            _, last_v = net.apply(state.params, batchify(obs, agents, num_actors))

            def gae_step(carry, tr):
                gae, next_v = carry
                delta = tr.reward + gamma * next_v * (1 - tr.done) - tr.value
                gae = delta + gamma * gae_lambda * (1 - tr.done) * gae
                return (gae, tr.value), gae

            _, adv = jax.lax.scan(gae_step, (jnp.zeros_like(last_v), last_v), traj, reverse=True)
            targets = adv + traj.value

            def loss_fn(params, tr, adv, targets):
                logits, value = net.apply(params, tr.obs)
                logp_all = jax.nn.log_softmax(masked(logits, tr.avail))
                logp = jnp.take_along_axis(logp_all, tr.action[:, None], -1)[:, 0]
                v_clip = tr.value + jnp.clip(value - tr.value, -clip_eps, clip_eps)
                v_loss = 0.5 * jnp.maximum((value - targets) ** 2, (v_clip - targets) ** 2).mean()
                ratio = jnp.exp(logp - tr.log_prob)
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                pg = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - clip_eps, 1 + clip_eps) * adv).mean()
                probs = jnp.exp(logp_all)
                entropy = -jnp.sum(jnp.where(probs > 0, probs * logp_all, 0.0), -1).mean()
                return pg + vf_coef * v_loss - ent_coef * entropy, (v_loss, pg, entropy)

            def epoch(carry, _):
                state, rng = carry
                rng, k = jax.random.split(rng)
                batch = num_steps * num_actors
                perm = jax.random.permutation(k, batch)
                data = jax.tree.map(lambda x: x.reshape((batch,) + x.shape[2:])[perm], (traj, adv, targets))
                data = jax.tree.map(lambda x: x.reshape((num_minibatches, -1) + x.shape[1:]), data)

                def minibatch(state, mb):
                    tr, a, t = mb
                    (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params, tr, a, t)
                    return state.apply_gradients(grads=grads), (loss, *aux)

                state, losses = jax.lax.scan(minibatch, state, data)
                return (state, rng), losses

            (state, rng), losses = jax.lax.scan(epoch, (state, rng), None, update_epochs)
            ended = traj.info["returned_episode"]
            n_end = jnp.maximum(ended.sum(), 1)
            metrics = {
                "loss": losses[0].mean(),
                "episodes": ended.sum() / env.num_agents,
                "episode_return": jnp.sum(traj.info["returned_episode_returns"] * ended) / n_end,
                "episode_length": jnp.sum(traj.info["returned_episode_lengths"] * ended) / n_end,
                "detection_prob": jnp.sum(traj.info["detection_prob"] * traj.done) / jnp.maximum(traj.done.sum(), 1),
            }
            return (state, env_state, obs, rng), metrics

        params0 = state.params
        runner, metrics = jax.lax.scan(update, (state, env_state, obs, rng), None, num_updates)
        return runner, metrics, params0

    return train

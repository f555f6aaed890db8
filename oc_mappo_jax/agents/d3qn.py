"""D3QN baseline (paper 6.3, Table 2): dueling double DQN, fused under jit like the PPO trainer.

    d3qn = make_d3qn(config, d3qn_config); s = d3qn.init(key)
    s, metrics = d3qn.update(s)          # rollout_steps vector steps, each followed by a learn step

How the paper's Table 2 is read here (the paper gives the numbers, not their meaning):
- gamma 0.99, capacity 10000 (joint transitions: one environment step, all UAVs), lr 1e-3 (Adam),
  hidden 128 (TrainConfig.hidden, the same torso as the actor), 10 environments
  (TrainConfig.num_envs; pass --num-envs 10 for the paper's count, the presets use more).
- "Soft update frequency 100": the target network is updated every 100 gradient steps, by
  target <- tau * online + (1 - tau) * target with tau = 1 (a hard copy) by default.
- "Epsilon init 0.9, min 0.005, decay 0.9": multiplicative decay once per update (one update =
  rollout_steps vectorised environment steps, i.e. one episode per environment on the paper
  preset where rollout_steps = max_steps = 60): eps_k = max(0.005, 0.9 * 0.9**k) for update k.
  Decaying per environment step would end exploration after 49 steps, so it cannot be meant.
- "Horizon len 819 batch_size 16 environment numbers" is a garbled cell; read as a minibatch of
  16 transitions sampled uniformly from the replay buffer per gradient step, one gradient step per
  vectorised environment step.

Multi-agent reading (the paper does not say): per-UAV independent Q-learning with parameter
sharing. One network (the actor's factored patch-conv torso, UAV ID included, see nets.py) gives
each UAV u its own Q_u(s, a_u) over its 3 actions; every UAV's target uses the shared team reward:
    a*_u = argmax_{a available} Q_online_u(s', a),
    y_u  = r + gamma * (1 - done) * Q_target_u(s', a*_u),   done = terminated or truncated,
and the loss is the mean over UAVs and the batch. The time limit is a true end, as for the PPO
trainer (agents/gae.py): the observation carries the time left, so no bootstrap there, and the
target of a final step is its reward. Dueling aggregation per UAV:
Q = V + A - mean_a(A), the mean over all 3 actions (availability only enters action choice and the
argmax). Unavailable actions are never chosen: greedy and exploratory actions and a*_u all go
through the availability mask.

The replay buffer is a hand-written ring buffer (a flax.struct pytree of fixed-size arrays) holding
environment *states* (TPM, positions, headings, time) for s and s', like the PPO rollout buffer:
network inputs are rebuilt per minibatch.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from ..config_io import check_fields
from ..env import EnvState, available_actions, reset
from .config import TrainConfig
from .episodes import EpisodeStats, episode_metrics, reset_env, step_envs
from .nets import ActorNet, Board, masked_logits

LOSSES = ("mse", "huber")


@dataclasses.dataclass(frozen=True)
class D3QNConfig:
    """D3QN settings; Table 2 where it has a number, the rest marked as our choices."""

    gamma: float = 0.99
    buffer_capacity: int = 10000  # joint transitions
    target_update_every: int = 100  # gradient steps ("soft update frequency")
    target_tau: float = 1.0  # 1 = hard copy at each target update
    epsilon_init: float = 0.9
    epsilon_min: float = 0.005
    epsilon_decay: float = 0.9  # multiplicative, once per update
    lr: float = 1e-3
    batch_size: int = 16  # transitions per gradient step
    # --- our choices (Table 2 is silent)
    learning_starts: int = 1000  # transitions in the buffer before the first gradient step
    grad_steps_per_env_step: int = 1  # gradient steps per vectorised environment step
    loss: str = "mse"  # TD loss: mse (as Algorithm 1's critic) or huber
    huber_delta: float = 1.0
    max_grad_norm: float = 10.0  # 0 = no clipping

    def __post_init__(self):
        def bad(field, msg):
            raise ValueError(f"D3QNConfig.{field}: {msg}")

        for f in ("buffer_capacity", "target_update_every", "batch_size", "grad_steps_per_env_step"):
            v = getattr(self, f)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                bad(f, f"must be a positive int, got {v!r}")
        if not isinstance(self.learning_starts, int) or self.learning_starts < 0:
            bad("learning_starts", f"must be an int >= 0, got {self.learning_starts!r}")
        if not 0.0 <= self.gamma <= 1.0:
            bad("gamma", f"must lie in [0, 1], got {self.gamma!r}")
        if not 0.0 < self.target_tau <= 1.0:
            bad("target_tau", f"must lie in (0, 1], got {self.target_tau!r}")
        for f in ("epsilon_init", "epsilon_min", "epsilon_decay"):
            if not 0.0 <= getattr(self, f) <= 1.0:
                bad(f, f"must lie in [0, 1], got {getattr(self, f)!r}")
        if self.epsilon_min > self.epsilon_init:
            bad("epsilon_min", f"must be <= epsilon_init = {self.epsilon_init}")
        for f in ("lr", "huber_delta"):
            if not getattr(self, f) > 0:
                bad(f, f"must be > 0, got {getattr(self, f)!r}")
        if not self.max_grad_norm >= 0:
            bad("max_grad_norm", f"must be >= 0, got {self.max_grad_norm!r}")
        if self.loss not in LOSSES:
            bad("loss", f"unknown {self.loss!r}; choose one of {LOSSES}")

    def epsilon(self, update):
        """Exploration rate during update number `update` (0-based); works on ints and arrays."""
        return jnp.maximum(self.epsilon_min, self.epsilon_init * jnp.power(self.epsilon_decay, update))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "D3QNConfig":
        check_fields(cls, d)
        return cls(**d)


# ----------------------------------------------------------------------------- pure pieces


def dueling(value: jax.Array, adv: jax.Array) -> jax.Array:
    """Q = V + A - mean(A): value [...], adv [..., A] -> Q [..., A]."""
    return value[..., None] + adv - jnp.mean(adv, -1, keepdims=True)


def masked_argmax(q: jax.Array, avail: jax.Array) -> jax.Array:
    """argmax over the available actions only: q, avail [..., A] -> int32 [...]."""
    return jnp.argmax(masked_logits(q, avail), -1).astype(jnp.int32)


def double_q_target(reward, terminated, q_next_online, q_next_target, next_avail, gamma):
    """Double-Q target per UAV on the shared team reward.

    reward, terminated [B]; q_next_online, q_next_target, next_avail [B, U, A] -> y [B, U]:
    a* = argmax_{available a} Q_online(s', a), y = r + gamma (1 - terminated) Q_target(s', a*).
    """
    a_star = masked_argmax(q_next_online, next_avail)
    q_star = jnp.take_along_axis(q_next_target, a_star[..., None], -1)[..., 0]
    not_done = 1.0 - jnp.asarray(terminated, jnp.float32)
    return jnp.asarray(reward, jnp.float32)[..., None] + gamma * not_done[..., None] * q_star


def epsilon_greedy(key, q, avail, epsilon):
    """Per UAV: with probability epsilon a uniform available action, else the masked argmax."""
    k_explore, k_rand = jax.random.split(key)
    greedy = masked_argmax(q, avail)
    rand = jax.random.categorical(k_rand, jnp.where(avail, 0.0, -1e9)).astype(jnp.int32)
    explore = jax.random.uniform(k_explore, greedy.shape) < epsilon
    return jnp.where(explore, rand, greedy)


@struct.dataclass
class Replay:
    """Ring buffer of `capacity` items; `data` is a pytree of arrays [capacity, ...]."""

    data: Any
    pos: jax.Array  # [] int32 next slot to write
    size: jax.Array  # [] int32 slots filled

    @property
    def capacity(self) -> int:
        return jax.tree.leaves(self.data)[0].shape[0]


def replay_init(example, capacity: int) -> Replay:
    """An empty buffer for items shaped like `example` (one item, no leading axis)."""
    data = jax.tree.map(lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example)
    return Replay(data, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))


def replay_add(buf: Replay, items) -> Replay:
    """Write a batch of items (leading axis n <= capacity) at the ring position, wrapping around."""
    n = jax.tree.leaves(items)[0].shape[0]
    cap = buf.capacity
    if n > cap:
        raise ValueError(f"replay_add: batch of {n} does not fit a buffer of capacity {cap}")
    idx = (buf.pos + jnp.arange(n)) % cap
    data = jax.tree.map(lambda d, x: d.at[idx].set(x), buf.data, items)
    return Replay(data, ((buf.pos + n) % cap).astype(jnp.int32), jnp.minimum(buf.size + n, cap).astype(jnp.int32))


def replay_sample(buf: Replay, key, batch_size: int):
    """batch_size items drawn uniformly (with replacement) from the filled slots."""
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buf.size, 1))
    return jax.tree.map(lambda d: d[idx], buf.data)


# ----------------------------------------------------------------------------- network


class QNet(nn.Module):
    """Dueling Q per UAV: the actor's torso (ActorNet) with 1 + num_actions linear outputs, the
    first the value stream V_u, the rest the advantage stream A_u. -> Q [U, num_actions]."""

    num_uavs: int
    features: tuple = (16, 32)
    patches: tuple = (4, 2)
    hidden: int = 128
    activation: str = "tanh"
    num_actions: int = 3

    @nn.compact
    def __call__(self, board: Board):
        out = ActorNet(self.num_uavs, self.features, self.patches, self.hidden, self.activation,
                       num_actions=1 + self.num_actions)(board)  # [U, 1 + A]
        return dueling(out[..., 0], out[..., 1:])


class Obs(NamedTuple):
    """What the buffer keeps of an environment state (enough for the network and the mask)."""

    tpm: jax.Array
    pos: jax.Array
    heading: jax.Array
    t: jax.Array


class Transition(NamedTuple):
    obs: Obs
    actions: jax.Array  # [U]
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    next_obs: Obs  # the pre-reset next state


def _obs(state: EnvState) -> Obs:
    return Obs(state.tpm, state.pos, state.heading, state.t)


def _state(o: Obs) -> EnvState:
    z = jnp.zeros(o.t.shape, jnp.float32)
    return EnvState(tpm=o.tpm, off_mass=z, pos=o.pos, heading=o.heading, t=o.t,
                    target=jnp.zeros(o.pos.shape[:-2] + (2,), jnp.int32))


@struct.dataclass
class D3QNState:
    params: Any
    target_params: Any
    opt_state: Any
    buffer: Replay
    env_state: EnvState  # [N]
    episodes: EpisodeStats  # [N]
    key: jax.Array
    update: jax.Array  # [] int32 updates done
    grad_steps: jax.Array  # [] int32 gradient steps done


class D3QN(NamedTuple):
    init: Any  # key -> D3QNState
    update: Any  # D3QNState -> (D3QNState, metrics)
    init_seeds: Any  # jitted: keys [K] -> D3QNState[K]
    q_fn: Any  # (params, state) -> Q [U, A] for ONE environment (unmasked)
    logits_fn: Any  # (params, state) -> masked Q [U, A] (for evaluate.actor_policy, argmax)


def make_d3qn(config: TrainConfig, d3qn_config: D3QNConfig | None = None) -> D3QN:
    dq = D3QNConfig() if d3qn_config is None else d3qn_config
    env = config.env
    n, t_roll = config.num_envs, config.rollout_steps
    if n > dq.buffer_capacity:
        raise ValueError(f"D3QNConfig.buffer_capacity: {dq.buffer_capacity} is smaller than num_envs = {n}")
    net = QNet(num_uavs=env.num_uavs, features=tuple(config.conv_features), patches=tuple(config.conv_patches),
               hidden=config.hidden, activation=config.activation)
    chain = [optax.clip_by_global_norm(dq.max_grad_norm)] if dq.max_grad_norm > 0 else []
    tx = optax.chain(*chain, optax.adam(dq.lr))
    start = max(dq.learning_starts, dq.batch_size)

    def q_fn(params, state: EnvState):
        return net.apply(params, Board.of(state, env))

    def logits_fn(params, state: EnvState, params_env=None):  # the env the Q-network was sized for: its own
        return masked_logits(q_fn(params, state), available_actions(state, env))

    def fresh_env(key):
        return reset_env(key, env, config.target_spread, config.scenario_space)

    def init(key) -> D3QNState:
        k_net, k_env, key = jax.random.split(key, 3)
        _, s0 = reset(k_env, env)
        params = net.init(k_net, Board.of(s0, env))
        u = env.num_uavs
        example = Transition(_obs(s0), jnp.zeros(u, jnp.int32), jnp.zeros((), jnp.float32),
                             jnp.zeros((), bool), jnp.zeros((), bool), _obs(s0))
        env_state = jax.vmap(fresh_env)(jax.random.split(k_env, n))
        return D3QNState(params, params, tx.init(params), replay_init(example, dq.buffer_capacity), env_state,
                         EpisodeStats.zeros(n), key, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))

    def loss_fn(params, target_params, batch: Transition):
        s, s2 = _state(batch.obs), _state(batch.next_obs)
        q = jax.vmap(q_fn, (None, 0))(params, s)  # [B, U, A]
        q_sa = jnp.take_along_axis(q, batch.actions[..., None], -1)[..., 0]  # [B, U]
        q2_online = jax.vmap(q_fn, (None, 0))(jax.lax.stop_gradient(params), s2)
        q2_target = jax.vmap(q_fn, (None, 0))(target_params, s2)
        avail2 = jax.vmap(lambda st: available_actions(st, env))(s2)
        done = batch.terminated | batch.truncated  # the time limit ends the problem (module docstring)
        y = jax.lax.stop_gradient(double_q_target(batch.reward, done, q2_online, q2_target, avail2, dq.gamma))
        td = q_sa - y
        if dq.loss == "mse":
            loss = jnp.mean(td**2)
        else:
            loss = jnp.mean(optax.huber_loss(q_sa, y, dq.huber_delta))
        return loss, jnp.mean(q_sa)

    def grad_step(ds: D3QNState, key):
        """One gradient step on a sampled minibatch, then the periodic target update."""
        batch = replay_sample(ds.buffer, key, dq.batch_size)
        (loss, q_mean), g = jax.value_and_grad(loss_fn, has_aux=True)(ds.params, ds.target_params, batch)
        upd, opt_state = tx.update(g, ds.opt_state, ds.params)
        params = optax.apply_updates(ds.params, upd)
        steps = ds.grad_steps + 1
        due = steps % dq.target_update_every == 0
        target = jax.tree.map(lambda o, t: jnp.where(due, dq.target_tau * o + (1 - dq.target_tau) * t, t),
                              params, ds.target_params)
        return ds.replace(params=params, target_params=target, opt_state=opt_state, grad_steps=steps), (loss, q_mean)

    def learn(ds: D3QNState, key):
        """grad_steps_per_env_step gradient steps once the buffer holds `learning_starts` items."""

        def run(ds):
            ds, (loss, q_mean) = jax.lax.scan(grad_step, ds, jax.random.split(key, dq.grad_steps_per_env_step))
            return ds, (jnp.mean(loss), jnp.mean(q_mean), jnp.ones((), jnp.float32))

        def skip(ds):
            z = jnp.zeros((), jnp.float32)
            return ds, (z, z, z)

        return jax.lax.cond(ds.buffer.size >= start, run, skip, ds)

    def env_step(ds: D3QNState, key):
        """One epsilon-greedy step of all N environments (auto-reset), store, learn."""
        k_act, k_step, k_reset, k_learn = jax.random.split(key, 4)
        eps = dq.epsilon(ds.update)

        def act(state, k):
            return epsilon_greedy(k, q_fn(ds.params, state), available_actions(state, env), eps)

        actions = jax.vmap(act)(ds.env_state, jax.random.split(k_act, n))
        nxt, s = step_envs((k_step, k_reset), ds.env_state, actions, env, fresh_env)
        tr = Transition(jax.vmap(_obs)(ds.env_state), actions, s.reward, s.terminated, s.truncated,
                        jax.vmap(_obs)(s.next_state))
        episodes, totals = ds.episodes.add(s.reward, s.info["log_miss"], s.info["violations"], s.done)
        ds = ds.replace(env_state=nxt, episodes=episodes, buffer=replay_add(ds.buffer, tr))
        ds, (loss, q_mean, learned) = learn(ds, k_learn)
        return ds, (s.done, totals, loss, q_mean, learned, s.info["shielded"])

    def update(ds: D3QNState):
        key, k_roll = jax.random.split(ds.key)
        eps = dq.epsilon(ds.update)
        ds, (done, totals, loss, q_mean, learned, shielded) = jax.lax.scan(
            env_step, ds.replace(key=key), jax.random.split(k_roll, t_roll))
        n_learn = jnp.maximum(learned.sum(), 1.0)
        metrics = dict(
            loss=jnp.sum(loss * learned) / n_learn,
            q_mean=jnp.sum(q_mean * learned) / n_learn,
            epsilon=jnp.asarray(eps, jnp.float32),
            grad_steps=ds.grad_steps,
            buffer_size=ds.buffer.size,
            shielded_per_step=jnp.mean(shielded),
            **episode_metrics(done, totals),
        )
        return ds.replace(update=ds.update + 1), metrics

    return D3QN(init=init, update=update, init_seeds=jax.jit(jax.vmap(init)), q_fn=q_fn, logits_fn=logits_fn)

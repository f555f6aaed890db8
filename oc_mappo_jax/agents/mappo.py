"""OC-MAPPO fused end to end: rollout + GAE + PPO epochs, all under one jit (PureJaxRL style).

    train = make_train(config); out = jax.jit(train)(key)                # the whole run
    trainer = make_trainer(config); ls = trainer.init(key)               # experiment mode
    ls, metrics = trainer.update(ls)                                      #   (training/loop.py)

One update (`update`, paper Algorithm 1): COLLECT `rollout_steps` steps of `num_envs` environments
(scan over steps, vmap over envs; every environment draws its own scenario at each reset, paper
5.3), ADVANTAGES by GAE on the shared team reward, LEARN in `update_epochs` x `num_minibatches` PPO
steps with separate actor and critic optimisers, DIAGNOSTICS. A rollout is one record type,
`Transition` [T, N]: it holds env *states* (TPM, positions, headings, time), not observations,
and the networks rebuild their inputs per minibatch, which keeps memory at T x N x H x W floats.

The learner's state, `LearnerState`, carries `params = Params(actor, critic)` and `opt =
OptStates(actor, critic)` (optax), the environments, the RNG, the update count and HParams: the
continuous settings (learning rates, ent_coef, clip_eps, gamma, gae_lambda, vf_coef, max_grad_norm,
target_kl) are values in the state, not constants of the compiled program, so `jax.vmap` over
states trains a batch of (setting, seed) members as one program; `init_seeds(keys, hparams)` builds
that batch.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from ..env import EnvParams, EnvState, available_actions, reset
from ..env import active_mask as env_active_mask
from .episodes import (EpisodeStats, env_of, episode_metrics, reset_env, reset_sized_env, step_envs,
                       step_sized_envs)
from .features import ego_view
from .config import HParams, TrainConfig
from .gae import gae
from .nets import ActorNet, Board, CriticNet, FleetActorNet, FleetCriticNet, masked_logits


class Params(NamedTuple):
    """The networks' parameters (flax variables)."""

    actor: Any
    critic: Any


class OptStates(NamedTuple):
    """Each network's optimiser state (`optimizer`)."""

    actor: Any
    critic: Any


@struct.dataclass
class LearnerState:
    """Everything one member of a run carries from update to update (what a checkpoint holds)."""

    params: Params
    opt: OptStates
    env_state: EnvState  # [N]
    episodes: EpisodeStats  # [N] running totals of the current episodes
    key: jax.Array
    update: jax.Array  # [] int32 updates done
    hparams: HParams  # the continuous settings this member trains with
    # training over sizes (TrainConfig.train_cells): each environment's own env, the leaves of its
    # drawn cell padded into the config's static shapes (episodes.env_leaves [N]); None: config.env
    envs: Any = None


# The LearnerState fields with an environment axis (N): a data-parallel run splits them over devices.
PER_ENV_FIELDS = ("env_state", "episodes", "envs")


class Transition(NamedTuple):
    """One step of one environment ([T, N] in a rollout, [T*N] in the batch PPO learns from)."""

    state: EnvState  # what the networks read: the state the actions were chosen in
    actions: jax.Array  # [U]
    logp: jax.Array  # [U] their log-probabilities under the policy that chose them
    value: jax.Array  # V(state) of the critic that collected the step
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    info: dict  # step_state's info (log_miss, violations, shielded, ...)
    env: Any = None  # training over sizes: the leaves of the step's environment (episodes.env_leaves); else None

    @property
    def done(self) -> jax.Array:
        return self.terminated | self.truncated


def flatten_steps(tree):
    """[T, N, ...] -> [T*N, ...], step-major (sample i*N + e is step i of env e)."""
    return jax.tree.map(lambda x: x.reshape((x.shape[0] * x.shape[1],) + x.shape[2:]), tree)


def optimizer(learning_rate, max_grad_norm) -> optax.GradientTransformation:
    """Adam (eps 1e-5) after global-norm clipping. Both settings may be traced values, so every
    member of a vmapped run steps with its own; max_grad_norm 0 clips nothing."""
    limit = jnp.where(max_grad_norm > 0, max_grad_norm, jnp.inf)
    return optax.chain(optax.clip_by_global_norm(limit), optax.adam(learning_rate, eps=1e-5))


def clipped_surrogate(logp, logp_old, adv, clip_eps, ratio_mode):
    """PPO's clipped policy loss. logp, logp_old [B, U]; adv [B] (the team advantage).

    joint (paper Eq. 14): one ratio per sample, the product over UAVs of the per-UAV ratios,
    i.e. exp of the summed log-ratio. per_agent: one ratio per UAV, each with the team advantage.
    -> (loss, ratio, log_ratio)."""
    diff = logp - logp_old
    if ratio_mode == "joint":
        log_ratio, a = jnp.sum(diff, -1), adv
    else:
        log_ratio, a = diff, adv[:, None]
    ratio = jnp.exp(log_ratio)
    clipped = jnp.clip(ratio, 1 - clip_eps, 1 + clip_eps)
    return -jnp.mean(jnp.minimum(ratio * a, clipped * a)), ratio, log_ratio


def networks(config: TrainConfig):
    kw = dict(features=config.conv_features, patches=config.conv_patches, hidden=config.hidden,
              activation=config.activation)
    if config.network == "fleet":
        return FleetActorNet(**kw), FleetCriticNet(critic_input=config.critic_input, **kw)
    return ActorNet(num_uavs=config.env.num_uavs, **kw), CriticNet(critic_input=config.critic_input, **kw)


def active_mask(env: EnvParams) -> jax.Array | None:
    """The per-UAV active mask [U] of a masked, padded fleet (EnvParams.active, a size leaf); None
    where the env masks no UAV (every UAV flies: nothing traced). Only the fleet networks read it."""
    return None if env.active is None else env_active_mask(env)


def network_inputs(config: TrainConfig):
    """-> (actor_inputs(state, env) -> the actor's arguments, critic_inputs(state, env) -> the
    critic's), one env; `env` (default: the config's) is the environment the state is of, which the
    fleet networks may take of any size, padded or not (its size leaves: the active UAVs, the
    valid area, the horizon)."""

    def actor_inputs(state: EnvState, env=None):
        env = config.env if env is None else env
        if config.network == "fleet":
            active = active_mask(env)
            ego = ego_view(state, env, config.ego_radius, active) if config.ego_radius > 0 else None
            return Board.of(state, env), ego, active
        ego = ego_view(state, env, config.ego_radius) if config.ego_radius > 0 else None
        return Board.of(state, env), ego

    def critic_inputs(state: EnvState, env=None):
        env = config.env if env is None else env
        return (Board.of(state, env), active_mask(env)) if config.network == "fleet" else (Board.of(state, env),)

    return actor_inputs, critic_inputs


def make_policy_fns(config: TrainConfig):
    """Pure functions on ONE environment: logits(actor_params, state), value(critic_params, state),
    each with an optional `env`, the state's environment (default: the config's)."""
    actor, critic = networks(config)
    actor_inputs, critic_inputs = network_inputs(config)

    def logits_fn(actor_params, state: EnvState, env=None):
        env = config.env if env is None else env
        lg = actor.apply(actor_params, *actor_inputs(state, env))
        return masked_logits(lg, available_actions(state, env))

    def value_fn(critic_params, state: EnvState, env=None):
        return critic.apply(critic_params, *critic_inputs(state, env))

    return actor, critic, logits_fn, value_fn


def keep_where(stop: jax.Array, old, new):
    """`old` where `stop`, else `new` (a traced choice between two pytrees of the same shapes)."""
    return jax.tree.map(lambda o, n: jnp.where(stop, o, n), old, new)


class Trainer(NamedTuple):
    init: Any  # key -> LearnerState
    collect: Any  # LearnerState -> (LearnerState, Transition [T, N], episode totals [T, N])
    advantages: Any  # (LearnerState, Transition [T, N]) -> (advantages, value targets) [T, N]
    learn: Any  # (LearnerState, (Transition, advantages, targets) [T*N]) -> (LearnerState, aux [E, M])
    update: Any  # LearnerState -> (LearnerState, metrics): the three above and the metrics
    collect_batch: Any  # LearnerState -> (LearnerState, the [T*N] batch learn takes): for timing apart
    init_seeds: Any  # jitted: (keys [K], hparams [K] or None) -> LearnerState[K]
    loss_actor: Any  # (actor params, Transition batch, adv, hparams) -> (loss, aux)
    loss_critic: Any  # (critic params, Transition batch, targets, hparams) -> loss
    logits_fn: Any
    value_fn: Any


def make_trainer(config: TrainConfig) -> Trainer:
    env = config.env
    n, t_roll = config.num_envs, config.rollout_steps
    actor, critic, logits_fn, value_fn = make_policy_fns(config)
    actor_inputs, critic_inputs = network_inputs(config)

    sized = bool(config.train_cells)  # over sizes: every env carries its own (padded) EnvParams

    def fresh_env(key):
        if sized:  # -> (state, its env_leaves)
            return reset_sized_env(key, env, config.train_cells, config.scenario_space)
        return reset_env(key, env, config.target_spread, config.scenario_space)

    def learning_rate(base, update):
        """The rate of this update: `base`, or with anneal_lr decayed linearly to 0 over the run."""
        return optax.linear_schedule(base, 0.0, config.num_updates)(update) if config.anneal_lr else base

    def init(key, hparams: HParams | None = None) -> LearnerState:
        hparams = HParams.from_config(config) if hparams is None else hparams
        k_a, k_c, k_env, key = jax.random.split(key, 4)
        _, s0 = reset(k_env, env)
        params = Params(actor.init(k_a, *actor_inputs(s0)), critic.init(k_c, *critic_inputs(s0)))
        opt = OptStates(optimizer(hparams.actor_lr, hparams.max_grad_norm).init(params.actor),
                        optimizer(hparams.critic_lr, hparams.max_grad_norm).init(params.critic))
        env_state, envs = jax.vmap(fresh_env)(jax.random.split(k_env, n)) if sized else \
            (jax.vmap(fresh_env)(jax.random.split(k_env, n)), None)
        return LearnerState(params, opt, env_state, EpisodeStats.zeros(n), key, jnp.zeros((), jnp.int32), hparams,
                            envs)

    def init_seeds(keys, hparams: HParams | None = None) -> LearnerState:
        """A batch of members: keys [K] and, optionally, hparams with leaves [K] (else the config's)."""
        return jax.vmap(init)(keys) if hparams is None else jax.vmap(init)(keys, hparams)

    def act(params: Params, state: EnvState, key, leaves=None):
        """One env: the sampled joint action, its log-probabilities [U] and V(state)."""
        env_k = None if leaves is None else env_of(env, leaves)
        lg = logits_fn(params.actor, state, env_k)
        a = jax.random.categorical(key, lg)
        logp = jnp.take_along_axis(jax.nn.log_softmax(lg), a[:, None], -1)[:, 0]
        return a, logp, value_fn(params.critic, state, env_k)

    def over_envs(fn, net_params, states, envs):
        """fn(net_params, state[, env]) over a batch of states (and, over sizes, their env_leaves)."""
        if envs is None:
            return jax.vmap(fn, (None, 0))(net_params, states)
        return jax.vmap(lambda p, s, e: fn(p, s, env_of(env, e)), (None, 0, 0))(net_params, states, envs)

    def env_step(ls: LearnerState, key):
        """All N environments one step, with auto-reset. -> (ls, (Transition [N], episode totals [N]))."""
        k_act, k_step, k_reset = jax.random.split(key, 3)
        keys = jax.random.split(k_act, n)
        if sized:
            actions, logp, value = jax.vmap(act, (None, 0, 0, 0))(ls.params, ls.env_state, keys, ls.envs)
            nxt, envs, step = step_sized_envs((k_step, k_reset), ls.env_state, ls.envs, actions, env, fresh_env)
        else:
            actions, logp, value = jax.vmap(act, (None, 0, 0))(ls.params, ls.env_state, keys)
            (nxt, step), envs = step_envs((k_step, k_reset), ls.env_state, actions, env, fresh_env), None
        tr = Transition(ls.env_state, actions, logp, value, step.reward, step.terminated, step.truncated, step.info,
                        ls.envs)
        episodes, totals = ls.episodes.add(step.reward, step.info["log_miss"], step.info["violations"], tr.done)
        return ls.replace(env_state=nxt, episodes=episodes, envs=envs), (tr, totals)

    def loss_actor(actor_params, traj: Transition, adv, hp: HParams):
        lg = over_envs(logits_fn, actor_params, traj.state, traj.env)  # [B, U, 3]
        logp_all = jax.nn.log_softmax(lg)
        logp = jnp.take_along_axis(logp_all, traj.actions[..., None], -1)[..., 0]  # [B, U]
        probs = jnp.exp(logp_all)
        entropy = -jnp.sum(jnp.where(probs > 0, probs * logp_all, 0.0), -1)  # [B, U]
        pg, ratio, log_ratio = clipped_surrogate(logp, traj.logp, adv, hp.clip_eps, config.ratio)
        ent = jnp.mean(entropy)
        aux = {
            "entropy": ent,
            "approx_kl": jnp.mean((ratio - 1) - log_ratio),
            "clip_frac": jnp.mean((jnp.abs(ratio - 1) > hp.clip_eps).astype(jnp.float32)),
            "actor_loss": pg,
        }
        return pg - hp.ent_coef * ent, aux

    def loss_critic(critic_params, traj: Transition, targets, hp: HParams):
        v = over_envs(value_fn, critic_params, traj.state, traj.env)
        return hp.vf_coef * jnp.mean((v - targets) ** 2)

    def collect(ls: LearnerState):
        """rollout_steps steps of the N environments. -> (ls, Transition [T, N], episode totals [T, N])."""
        key, k_roll = jax.random.split(ls.key)
        ls, (traj, totals) = jax.lax.scan(env_step, ls.replace(key=key), jax.random.split(k_roll, t_roll))
        return ls, traj, totals

    def advantages(ls: LearnerState, traj: Transition):
        """GAE on the team reward; V of the state after the rollout bootstraps where it cuts an episode."""
        last_value = over_envs(value_fn, ls.params.critic, ls.env_state, ls.envs)
        return gae(traj.reward, traj.value, last_value, traj.done, ls.hparams.gamma, ls.hparams.gae_lambda)

    def learn(ls: LearnerState, batch):
        """update_epochs x num_minibatches PPO steps on batch = (Transition, advantages, targets), [T*N].
        -> (ls, aux [E, M])."""
        key, k_perm = jax.random.split(ls.key)
        mb_size = config.batch_size // config.num_minibatches
        hp = ls.hparams
        actor_tx = optimizer(learning_rate(hp.actor_lr, ls.update), hp.max_grad_norm)
        critic_tx = optimizer(learning_rate(hp.critic_lr, ls.update), hp.max_grad_norm)

        def minibatch_step(carry, idx):
            params, opt, stopped = carry
            traj, adv, targets = jax.tree.map(lambda x: x[idx], batch)
            if config.normalize_advantages:
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            (_, aux), actor_grads = jax.value_and_grad(loss_actor, has_aux=True)(params.actor, traj, adv, hp)
            critic_loss, critic_grads = jax.value_and_grad(loss_critic)(params.critic, traj, targets, hp)
            # KL guard: once the policy has moved too far from the one that collected the data,
            # the rest of this update's policy steps are skipped (the critic keeps learning)
            stopped = stopped | ((hp.target_kl > 0) & (aux["approx_kl"] > 1.5 * hp.target_kl))
            step, actor_opt = actor_tx.update(actor_grads, opt.actor, params.actor)
            actor, actor_opt = keep_where(stopped, (params.actor, opt.actor),
                                          (optax.apply_updates(params.actor, step), actor_opt))
            step, critic_opt = critic_tx.update(critic_grads, opt.critic, params.critic)
            critic = optax.apply_updates(params.critic, step)
            aux = {**aux, "actor_grad_norm": optax.tree.norm(actor_grads),
                   "critic_grad_norm": optax.tree.norm(critic_grads), "critic_loss": critic_loss,
                   "policy_steps": 1.0 - stopped.astype(jnp.float32)}
            return (Params(actor, critic), OptStates(actor_opt, critic_opt), stopped), aux

        def epoch(carry, k):
            order = jax.random.permutation(k, config.batch_size).reshape(config.num_minibatches, mb_size)
            return jax.lax.scan(minibatch_step, carry, order)

        (params, opt, _), aux = jax.lax.scan(epoch, (ls.params, ls.opt, jnp.zeros((), bool)),
                                             jax.random.split(k_perm, config.update_epochs))
        return ls.replace(params=params, opt=opt, key=key, update=ls.update + 1), aux

    def diagnostics(aux: dict, traj: Transition, totals: EpisodeStats, adv, targets, hp: HParams) -> dict:
        """The per-update metrics, reduced inside jit (O(1) memory per update): the PPO steps' means,
        the episodes that ended, and the critic's health."""
        metrics = {k: jnp.mean(v) for k, v in aux.items()}
        metrics["approx_kl_max"] = jnp.max(aux["approx_kl"])  # one wild minibatch is what breaks a policy
        metrics.update(episode_metrics(traj.done, totals))
        found = traj.terminated.astype(jnp.float32)
        # explained variance of the GAE targets, and mean V against the mean discounted return-to-go
        # actually collected (GAE with lambda 1)
        _, rtg = gae(traj.reward, traj.value, jnp.zeros_like(traj.value[0]), traj.done, hp.gamma, 1.0)
        explained = 1.0 - jnp.var(adv) / jnp.maximum(jnp.var(targets), 1e-12)  # targets - V = adv
        metrics.update(detection_rate_sampled=jnp.sum(found) / jnp.maximum(jnp.sum(traj.done), 1),
                       value_mean=jnp.mean(traj.value), return_to_go_mean=jnp.mean(rtg),
                       explained_variance=explained, shielded_per_step=jnp.mean(traj.info["shielded"]))
        return metrics

    def update(ls: LearnerState):
        """One update of paper Algorithm 1."""
        # COLLECT: rollout_steps steps of the num_envs environments under the current policy
        ls, traj, totals = collect(ls)
        # ADVANTAGES: GAE on the shared team reward
        adv, targets = advantages(ls, traj)
        # LEARN: the PPO epochs on the rollout flattened to [T*N] samples
        ls, aux = learn(ls, flatten_steps((traj, adv, targets)))
        # DIAGNOSTICS: the update's metrics
        return ls, diagnostics(aux, traj, totals, adv, targets, ls.hparams)

    def collect_batch(ls: LearnerState):
        ls, traj, _ = collect(ls)
        return ls, flatten_steps((traj, *advantages(ls, traj)))

    return Trainer(
        init=init,
        collect=collect,
        advantages=advantages,
        learn=learn,
        update=update,
        collect_batch=collect_batch,
        init_seeds=jax.jit(init_seeds),
        loss_actor=loss_actor,
        loss_critic=loss_critic,
        logits_fn=logits_fn,
        value_fn=value_fn,
    )


def make_train(config: TrainConfig):
    """PureJaxRL's single entry point: train(key) -> (LearnerState, metrics [num_updates]) that
    jit-compiles whole. vmap it over keys for seeds."""
    trainer = make_trainer(config)

    def train(key):
        rs = trainer.init(key)
        return jax.lax.scan(lambda r, _: trainer.update(r), rs, None, length=config.num_updates)

    return train

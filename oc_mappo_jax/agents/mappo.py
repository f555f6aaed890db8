"""OC-MAPPO fused end to end: rollout + GAE + PPO epochs, all under one jit (PureJaxRL style).

    train = make_train(config); out = jax.jit(train)(key)                # the whole run
    trainer = make_trainer(config); rs = trainer.init(key)               # experiment mode
    rs, metrics = trainer.update(rs)                                      #   (training/loop.py)

One update: `rollout_steps` steps of `num_envs` environments (scan over steps, vmap over envs;
every environment draws its own scenario at each reset, paper 5.3), GAE on the shared team reward,
then `update_epochs` x `num_minibatches` PPO steps with separate actor and critic optimisers. The
rollout buffer holds env *states* (TPM, positions, headings, time), not observations: the network
inputs are rebuilt per minibatch, which keeps memory at T x N x H x W floats.
Seeds and settings: the continuous hyperparameters (HParams: learning rates, ent_coef, clip_eps,
gamma, gae_lambda, vf_coef, max_grad_norm, target_kl) live in the RunnerState, not in the compiled program, so
`jax.vmap` over states trains a batch of (setting, seed) members as one program; `init_seeds(keys,
hparams)` builds that batch.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from ..env import EnvState, available_actions, reset
from .episodes import EpisodeStats, episode_metrics, reset_env, step_envs
from .features import ego_view
from .config import HParams, TrainConfig
from .gae import gae
from .nets import ActorNet, Board, CriticNet, masked_logits


@struct.dataclass
class RunnerState:
    actor_params: Any
    critic_params: Any
    actor_opt: Any
    critic_opt: Any
    env_state: EnvState  # [N]
    episodes: EpisodeStats  # [N] running totals of the current episodes
    key: jax.Array
    update: jax.Array  # [] int32 updates done
    hparams: HParams  # the continuous settings this member trains with


# The RunnerState fields with an environment axis (N): a data-parallel run splits them over devices.
PER_ENV_FIELDS = ("env_state", "episodes")


class Learner(NamedTuple):
    """The carry of the PPO steps of one update."""

    actor: Any
    critic: Any
    actor_opt: Any
    critic_opt: Any
    policy_stopped: jax.Array  # [] bool: the KL guard has stopped this update's policy steps


class Transition(NamedTuple):
    tpm: jax.Array
    pos: jax.Array
    heading: jax.Array
    t: jax.Array
    actions: jax.Array  # [U]
    logp: jax.Array  # [U]
    value: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array


class Batch(NamedTuple):
    """What the PPO steps learn from: the rollout flattened to [T*N, ...] with its GAE targets."""

    transitions: Transition
    advantages: jax.Array
    returns: jax.Array


class Rollout(NamedTuple):
    """The rollout as collected, [T, N]: for the metrics."""

    traj: Transition
    done: jax.Array
    totals: EpisodeStats
    shielded: jax.Array  # [T, N] bool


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
    return ActorNet(num_uavs=config.env.num_uavs, **kw), CriticNet(critic_input=config.critic_input, **kw)


def state_of(tr) -> EnvState:
    """An EnvState with just the fields the networks read (batched like `tr`)."""
    z = jnp.zeros(tr.t.shape, jnp.float32)
    return EnvState(tpm=tr.tpm, off_mass=z, pos=tr.pos, heading=tr.heading, t=tr.t,
                    target=jnp.zeros(tr.pos.shape[:-2] + (2,), jnp.int32))


def network_inputs(config: TrainConfig):
    """-> (actor_inputs(state) -> ActorNet's arguments, critic_input(state) -> CriticNet's), one env."""
    params = config.env

    def actor_inputs(state: EnvState):
        ego = ego_view(state, params, config.ego_radius) if config.ego_radius > 0 else None
        return Board.of(state, params), ego

    def critic_input(state: EnvState):
        return Board.of(state, params)

    return actor_inputs, critic_input


def make_policy_fns(config: TrainConfig):
    """Pure functions on ONE environment: logits(actor_params, state), value(critic_params, state)."""
    actor, critic = networks(config)
    params = config.env
    actor_inputs, critic_input = network_inputs(config)

    def logits_fn(actor_params, state: EnvState):
        lg = actor.apply(actor_params, *actor_inputs(state))
        return masked_logits(lg, available_actions(state, params))

    def value_fn(critic_params, state: EnvState):
        return critic.apply(critic_params, critic_input(state))

    return actor, critic, logits_fn, value_fn


def adam_step(tx, grads, opt_state, params, *, lr, max_norm, frac):
    """Adam with a traced learning rate (x frac, the annealing factor) and global-norm clipping
    (max_norm 0 = none): optax.chain(clip_by_global_norm, adam) with the settings as arguments.
    Written out rather than with optax.inject_hyperparams, whose update applies the rate in
    another order (not the same numbers bit for bit as the runs and checkpoints made so far).
    -> (params, opt_state, the gradients' global norm before clipping)."""
    norm = optax.tree.norm(grads)
    scale = jnp.where(max_norm > 0, jnp.minimum(1.0, max_norm / jnp.maximum(norm, 1e-12)), 1.0)
    grads = jax.tree.map(lambda g: g * scale, grads)
    upd, opt_state = tx.update(grads, opt_state, params)
    params = jax.tree.map(lambda p, u: p - lr * frac * u, params, upd)
    return params, opt_state, norm


def keep_where(stop: jax.Array, old, new):
    """`old` where `stop`, else `new` (a traced choice between two pytrees of the same shapes)."""
    return jax.tree.map(lambda o, n: jnp.where(stop, o, n), old, new)


class Trainer(NamedTuple):
    init: Any  # key -> RunnerState
    collect: Any  # RunnerState -> (RunnerState, Batch, Rollout)
    learn: Any  # (RunnerState, Batch) -> (RunnerState, aux)
    update: Any  # RunnerState -> (RunnerState, metrics)
    init_seeds: Any  # jitted: (keys [K], hparams [K] or None) -> RunnerState[K]
    loss_actor: Any  # (actor_params, Transition batch, adv, hparams) -> (loss, aux)
    loss_critic: Any  # (critic_params, Transition batch, returns, hparams) -> loss
    logits_fn: Any
    value_fn: Any


def make_trainer(config: TrainConfig) -> Trainer:
    env = config.env
    n, t_roll = config.num_envs, config.rollout_steps
    actor, critic, logits_fn, value_fn = make_policy_fns(config)
    actor_inputs, critic_input = network_inputs(config)
    actor_tx = critic_tx = optax.scale_by_adam(eps=1e-5)  # the learning rates come from the hparams

    def fresh_env(key):
        return reset_env(key, env, config.target_spread, config.scenario_space)

    def init(key, hparams: HParams | None = None) -> RunnerState:
        hparams = HParams.from_config(config) if hparams is None else hparams
        k_a, k_c, k_env, key = jax.random.split(key, 4)
        _, s0 = reset(k_env, env)
        actor_params = actor.init(k_a, *actor_inputs(s0))
        critic_params = critic.init(k_c, critic_input(s0))
        env_state = jax.vmap(fresh_env)(jax.random.split(k_env, n))
        return RunnerState(actor_params, critic_params, actor_tx.init(actor_params), critic_tx.init(critic_params),
                           env_state, EpisodeStats.zeros(n), key, jnp.zeros((), jnp.int32), hparams)

    def init_seeds(keys, hparams: HParams | None = None) -> RunnerState:
        """A batch of members: keys [K] and, optionally, hparams with leaves [K] (else the config's)."""
        return jax.vmap(init)(keys) if hparams is None else jax.vmap(init)(keys, hparams)

    def env_step(rs: RunnerState, key):
        """One step of all N environments, with auto-reset. -> (rs, (Transition [N], (done, totals)))."""

        def act(state, k):
            lg = logits_fn(rs.actor_params, state)
            a = jax.random.categorical(k, lg)
            logp = jnp.take_along_axis(jax.nn.log_softmax(lg), a[:, None], -1)[:, 0]
            return a, (logp, value_fn(rs.critic_params, state))

        nxt, s, done = step_envs(tuple(jax.random.split(key, 3)), rs.env_state, act, env, fresh_env)
        logp, v = s.policy_out
        tr = Transition(s.state.tpm, s.state.pos, s.state.heading, s.state.t, s.actions, logp, v, s.reward,
                        s.terminated, s.truncated)
        episodes, totals = rs.episodes.add(s.reward, s.log_miss, s.violations, done)
        return rs.replace(env_state=nxt, episodes=episodes), (tr, (done, totals, s.shielded))

    def loss_actor(actor_params, batch, adv, hp: HParams):
        lg = jax.vmap(logits_fn, (None, 0))(actor_params, state_of(batch))  # [B, U, 3]
        logp_all = jax.nn.log_softmax(lg)
        logp = jnp.take_along_axis(logp_all, batch.actions[..., None], -1)[..., 0]  # [B, U]
        probs = jnp.exp(logp_all)
        entropy = -jnp.sum(jnp.where(probs > 0, probs * logp_all, 0.0), -1)  # [B, U]
        pg, ratio, log_ratio = clipped_surrogate(logp, batch.logp, adv, hp.clip_eps, config.ratio)
        ent = jnp.mean(entropy)
        aux = {
            "entropy": ent,
            "approx_kl": jnp.mean((ratio - 1) - log_ratio),
            "clip_frac": jnp.mean((jnp.abs(ratio - 1) > hp.clip_eps).astype(jnp.float32)),
            "actor_loss": pg,
        }
        return pg - hp.ent_coef * ent, aux

    def loss_critic(critic_params, batch, returns, hp: HParams):
        v = jax.vmap(value_fn, (None, 0))(critic_params, state_of(batch))
        return hp.vf_coef * jnp.mean((v - returns) ** 2)

    def collect(rs: RunnerState) -> tuple[RunnerState, Batch, Rollout]:
        """Rollout + GAE: the batch flattened to [T*N, ...], and the rollout as collected [T, N]."""
        key, k_roll = jax.random.split(rs.key)
        rs, (traj, (done, totals, shielded)) = jax.lax.scan(env_step, rs.replace(key=key),
                                                            jax.random.split(k_roll, t_roll))
        last_value = jax.vmap(value_fn, (None, 0))(rs.critic_params, rs.env_state)
        hp = rs.hparams
        adv, returns = gae(traj.reward, traj.value, last_value, traj.terminated | traj.truncated,
                           hp.gamma, hp.gae_lambda)
        flat = lambda x: x.reshape((t_roll * n,) + x.shape[2:])  # noqa: E731
        return rs, Batch(jax.tree.map(flat, traj), flat(adv), flat(returns)), Rollout(traj, done, totals, shielded)

    def learn(rs: RunnerState, batch: Batch):
        """update_epochs x num_minibatches PPO steps on the collected batch. -> (rs, aux [E, M])."""
        key, k_perm = jax.random.split(rs.key)
        mb_size = config.batch_size // config.num_minibatches
        hp = rs.hparams
        # linear decay to 0 over the run when annealing, one factor for every minibatch of this update
        frac = 1.0 - rs.update.astype(jnp.float32) / config.num_updates if config.anneal_lr else 1.0

        def minibatch_step(ls: Learner, idx):
            mb = jax.tree.map(lambda x: x[idx], batch)
            adv = mb.advantages
            if config.normalize_advantages:
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            (_, aux), actor_grads = jax.value_and_grad(loss_actor, has_aux=True)(ls.actor, mb.transitions, adv, hp)
            critic_loss, critic_grads = jax.value_and_grad(loss_critic)(ls.critic, mb.transitions, mb.returns, hp)
            # KL guard: once the policy has moved too far from the one that collected the data,
            # the rest of this update's policy steps are skipped (the critic keeps learning)
            stopped = ls.policy_stopped | ((hp.target_kl > 0) & (aux["approx_kl"] > 1.5 * hp.target_kl))
            actor, actor_opt, actor_norm = adam_step(actor_tx, actor_grads, ls.actor_opt, ls.actor,
                                                     lr=hp.actor_lr, max_norm=hp.max_grad_norm, frac=frac)
            actor, actor_opt = keep_where(stopped, (ls.actor, ls.actor_opt), (actor, actor_opt))
            critic, critic_opt, critic_norm = adam_step(critic_tx, critic_grads, ls.critic_opt, ls.critic,
                                                        lr=hp.critic_lr, max_norm=hp.max_grad_norm, frac=frac)
            aux = {**aux, "actor_grad_norm": actor_norm, "critic_grad_norm": critic_norm, "critic_loss": critic_loss,
                   "policy_steps": 1.0 - stopped.astype(jnp.float32)}
            return Learner(actor, critic, actor_opt, critic_opt, stopped), aux

        def epoch(ls: Learner, k):
            order = jax.random.permutation(k, config.batch_size).reshape(config.num_minibatches, mb_size)
            return jax.lax.scan(minibatch_step, ls, order)

        ls = Learner(rs.actor_params, rs.critic_params, rs.actor_opt, rs.critic_opt, jnp.zeros((), bool))
        ls, aux = jax.lax.scan(epoch, ls, jax.random.split(k_perm, config.update_epochs))
        rs = rs.replace(actor_params=ls.actor, critic_params=ls.critic, actor_opt=ls.actor_opt,
                        critic_opt=ls.critic_opt, key=key, update=rs.update + 1)
        return rs, aux

    def diagnostics(aux: dict, batch: Batch, rollout: Rollout, hp: HParams) -> dict:
        """The per-update metrics, reduced inside jit (O(1) memory per update): the PPO steps' means,
        the episodes that ended, and the critic's health."""
        metrics = {k: jnp.mean(v) for k, v in aux.items()}
        metrics["approx_kl_max"] = jnp.max(aux["approx_kl"])  # one wild minibatch is what breaks a policy
        metrics.update(episode_metrics(rollout.done, rollout.totals))
        traj = rollout.traj
        found = traj.terminated.astype(jnp.float32)
        values = batch.returns - batch.advantages
        # explained variance of the GAE targets, and mean V against the mean discounted return-to-go
        # actually collected (GAE with lambda 1)
        _, rtg = gae(traj.reward, traj.value, jnp.zeros_like(traj.value[0]), traj.terminated | traj.truncated,
                     hp.gamma, 1.0)
        explained = 1.0 - jnp.var(batch.returns - values) / jnp.maximum(jnp.var(batch.returns), 1e-12)
        metrics.update(detection_rate_sampled=jnp.sum(found) / jnp.maximum(jnp.sum(rollout.done), 1),
                       value_mean=jnp.mean(traj.value), return_to_go_mean=jnp.mean(rtg),
                       explained_variance=explained, shielded_per_step=jnp.mean(rollout.shielded))
        return metrics

    def update(rs: RunnerState):
        """One update of paper Algorithm 1: collect, advantages (inside collect), PPO steps."""
        rs, batch, rollout = collect(rs)
        rs, aux = learn(rs, batch)
        return rs, diagnostics(aux, batch, rollout, rs.hparams)

    return Trainer(
        init=init,
        collect=collect,
        learn=learn,
        update=update,
        init_seeds=jax.jit(init_seeds),
        loss_actor=loss_actor,
        loss_critic=loss_critic,
        logits_fn=logits_fn,
        value_fn=value_fn,
    )


def make_train(config: TrainConfig):
    """PureJaxRL's single entry point: train(key) -> (RunnerState, metrics [num_updates]) that
    jit-compiles whole. vmap it over keys for seeds."""
    trainer = make_trainer(config)

    def train(key):
        rs = trainer.init(key)
        return jax.lax.scan(lambda r, _: trainer.update(r), rs, None, length=config.num_updates)

    return train

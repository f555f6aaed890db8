"""What every trainer does around the env: reset into a freshly drawn scenario, auto-reset on
episode end, and keep per-env episode totals that become the per-update metrics."""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from ..env import EnvParams, EnvState, reset, sample_scenario, step_state


def reset_env(key: jax.Array, env: EnvParams, target_spread: int, space: str = "spread") -> EnvState:
    """A reset into a scenario drawn from the training distribution (paper 5.3; env/presets.py)."""
    k_scn, k_reset = jax.random.split(key)
    _, state = reset(k_reset, sample_scenario(k_scn, env, target_spread, space))
    return state


def reset_where(done: jax.Array, fresh: EnvState, state: EnvState) -> EnvState:
    return jax.tree.map(lambda f, s: jnp.where(done, f, s), fresh, state)


class EnvStep(NamedTuple):
    """One step of one environment as a trainer records it ([N] under `step_envs`)."""

    state: EnvState  # before the step
    actions: jax.Array  # [U]
    policy_out: Any  # what the policy returned beside the actions (log-probs, values, ...)
    next_state: EnvState  # after the step, before any auto-reset
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    log_miss: jax.Array
    violations: jax.Array
    shielded: jax.Array  # the separation shield replaced the joint action (the env flew another)


def step_envs(keys: tuple[jax.Array, jax.Array, jax.Array], states: EnvState, act: Callable, env: EnvParams,
              fresh_env: Callable) -> tuple[EnvState, EnvStep, jax.Array]:
    """All N environments one step, each reset into `fresh_env(key)` where its episode ended.

    keys: (for the actions, for the env step, for the resets), each split over the N envs.
    act(state, key) -> (actions [U], policy_out), for one env.
    -> (the states to go on from [N], the steps [N], done [N])."""
    k_act, k_step, k_reset = (jax.random.split(k, states.t.shape[0]) for k in keys)

    def one(state, k_act, k_step):
        actions, policy_out = act(state, k_act)
        nxt, reward, term, trunc, info = step_state(k_step, state, actions, env)
        return EnvStep(state, actions, policy_out, nxt, reward, term, trunc, info["log_miss"],
                       info["violations"], info["shielded"]), term | trunc

    s, done = jax.vmap(one)(states, k_act, k_step)
    # A reset costs several steps (a categorical draw over the map, up to time_since_lost diffusions).
    # Under the OC reward every episode ends on the same step, so the reset is built only on the
    # steps where one ended: outside vmap this cond branches; under a vmap over members it selects.
    go_on = jax.lax.cond(jnp.any(done),
                         lambda: jax.vmap(reset_where)(done, jax.vmap(fresh_env)(k_reset), s.next_state),
                         lambda: s.next_state)
    return go_on, s, done


@struct.dataclass
class EpisodeStats:
    """Running totals of the current episode of each env [N]."""

    ret: jax.Array  # return, penalties included
    log_miss: jax.Array  # sum of ln(1 - up): the episode's predicted miss probability, in log
    violations: jax.Array

    @classmethod
    def zeros(cls, n: int) -> "EpisodeStats":
        z = jnp.zeros(n, jnp.float32)
        return cls(z, z, z)

    def add(self, reward, log_miss, violations, done):
        """-> (totals for the next step, zeroed where an episode ended; totals including this step)."""
        total = EpisodeStats(self.ret + reward, self.log_miss + log_miss, self.violations + violations)
        keep = 1.0 - done.astype(jnp.float32)
        return jax.tree.map(lambda x: x * keep, total), total


def episode_metrics(done: jax.Array, totals: EpisodeStats) -> dict:
    """Means over the episodes that ended in a rollout (done, totals: [T, N])."""
    d = done.astype(jnp.float32)
    cnt = jnp.maximum(d.sum(), 1.0)
    mean_done = lambda x: jnp.sum(x * d) / cnt  # noqa: E731
    return dict(
        episodes=d.sum(),
        episode_return=mean_done(totals.ret),
        detection_prob_predicted=mean_done(1.0 - jnp.exp(totals.log_miss)),
        separation_violations=mean_done(totals.violations),
    )

"""What every trainer does around the env: reset into a freshly drawn scenario, auto-reset on
episode end, and keep per-env episode totals that become the per-update metrics."""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from ..env import EnvParams, EnvState, reset, sample_cells, sample_scenario, step_state
from ..env.params import SCENARIO_FIELDS, SIZE_FIELDS


def reset_env(key: jax.Array, env: EnvParams, target_spread: int, space: str = "spread") -> EnvState:
    """A reset into a scenario drawn from the training distribution (paper 5.3; env/presets.py)."""
    k_scn, k_reset = jax.random.split(key)
    _, state = reset(k_reset, sample_scenario(k_scn, env, target_spread, space))
    return state


# what each environment of a run over sizes carries: the leaves of its drawn, padded EnvParams, as a
# dict (a plain pytree: checkpoints restore it, where a rebuilt EnvParams would validate placeholders)
ENV_LEAVES = SCENARIO_FIELDS + SIZE_FIELDS


def env_leaves(params: EnvParams) -> dict:
    """The leaves one environment of a run over sizes carries (ENV_LEAVES -> arrays)."""
    return {f: getattr(params, f) for f in ENV_LEAVES}


def env_of(env: EnvParams, leaves: dict) -> EnvParams:
    """The environment those leaves stand for: `env`'s static shapes and modes, the leaves' values."""
    return env.replace(**leaves)


def reset_sized_env(key: jax.Array, env: EnvParams, cells, space: str = "fleet") -> tuple[EnvState, dict]:
    """Training over sizes: a reset into a (side, fleet) cell drawn from `cells` and a scenario drawn
    in it, padded into env's static shapes (env/presets.py sample_cells) -> (state, its env_leaves)."""
    k_scn, k_reset = jax.random.split(key)
    drawn = sample_cells(k_scn, env, cells, space)
    _, state = reset(k_reset, drawn)
    return state, env_leaves(drawn)


def reset_where(done: jax.Array, fresh: EnvState, state: EnvState) -> EnvState:
    return jax.tree.map(lambda f, s: jnp.where(done, f, s), fresh, state)


class EnvStep(NamedTuple):
    """What `step_state` returns for one environment ([N] under `step_envs`)."""

    next_state: EnvState  # after the step, before any auto-reset
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    info: dict  # log_miss, violations, shielded (the separation shield flew another joint action), ...

    @property
    def done(self) -> jax.Array:
        return self.terminated | self.truncated


def step_envs(keys: tuple[jax.Array, jax.Array], states: EnvState, actions: jax.Array, env: EnvParams,
              fresh_env: Callable) -> tuple[EnvState, EnvStep]:
    """All N environments one step with their joint actions [N, U], each reset into
    `fresh_env(key)` where its episode ended.

    keys: (for the env step, for the resets), each split over the N envs.
    -> (the states to go on from [N], the steps [N])."""
    k_step, k_reset = (jax.random.split(k, states.t.shape[0]) for k in keys)
    s = jax.vmap(lambda k, state, a: EnvStep(*step_state(k, state, a, env)))(k_step, states, actions)
    done = s.done
    # A reset costs several steps (a categorical draw over the map, up to time_since_lost diffusions).
    # Under the OC reward every episode ends on the same step, so the reset is built only on the
    # steps where one ended: outside vmap this cond branches; under a vmap over members it selects.
    go_on = jax.lax.cond(jnp.any(done),
                         lambda: jax.vmap(reset_where)(done, jax.vmap(fresh_env)(k_reset), s.next_state),
                         lambda: s.next_state)
    return go_on, s


def step_sized_envs(keys: tuple[jax.Array, jax.Array], states: EnvState, envs: dict, actions: jax.Array,
                    env: EnvParams, fresh_env: Callable) -> tuple[EnvState, dict, EnvStep]:
    """`step_envs` over sizes: each environment steps with its own env, `env_of(env, envs[i])` (envs:
    env_leaves [N]), and where its episode ended (its own horizon) it is reset into
    `fresh_env(key)`'s (state, env_leaves). -> (the states and envs to go on from [N], the steps [N])."""
    k_step, k_reset = (jax.random.split(k, states.t.shape[0]) for k in keys)
    s = jax.vmap(lambda k, state, a, e: EnvStep(*step_state(k, state, a, env_of(env, e))))(k_step, states, actions,
                                                                                         envs)
    done = s.done
    go_on = jax.lax.cond(jnp.any(done),
                         lambda: jax.vmap(reset_where)(done, jax.vmap(fresh_env)(k_reset), (s.next_state, envs)),
                         lambda: (s.next_state, envs))
    return *go_on, s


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

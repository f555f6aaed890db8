"""The search env as a JaxMARL `MultiAgentEnv`: pure JAX, jittable and vmappable, so JaxMARL's
baselines (IPPO, MAPPO) and wrappers (LogWrapper, ...) run on it unchanged.

    from oc_mappo_jax.adapters.jaxmarl import make
    env = make("quick", flat_obs=True)               # or preset="paper", with EnvParams overrides
    obs, state = env.reset(key)                      # obs: {"uav_0": [H*W*C], ...}
    actions = {a: env.action_space(a).sample(k) for a, k in zip(env.agents, keys)}
    obs, state, rewards, dones, infos = env.step(key, state, actions)   # auto-resets on dones["__all__"]

- agents `uav_0 .. uav_{U-1}`; observations `Box` float32 [H, W, C] (`flat_obs=True`: [H*W*C],
  the form JaxMARL's feed-forward baselines expect), actions `Discrete(3)`: 0 = turn left,
  1 = straight, 2 = turn right;
- rewards: the team reward for every agent; dones: per agent and "__all__", true at the time limit
  (a true end: the observation carries the time left, so do not bootstrap there) or when the
  target is found (sparse reward mode); JaxMARL's `step` then auto-resets;
- `get_avail_actions(state)`: bool [3] per agent (the moves that stay on the grid);
- `world_state(state)`: the centralised critic's input [H, W, 5] (flat with flat_obs), and
  `world_state_obs=True` adds it to the observations as obs["world_state"] [U, ...], the way
  JaxMARL's MAPPO baselines read it;
- infos: per-agent arrays [U] (what JaxMARL's baselines reshape): "up" (each UAV's scan
  probability this step), "violations" (separation breaches this step) and "detection_prob"
  (the episode's predicted detection probability so far, 1 - prod(1 - up));
- a preset with a training distribution (e.g. "various") draws a new target start at every reset.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
from flax import struct
from jaxmarl.environments import spaces
from jaxmarl.environments.multi_agent_env import MultiAgentEnv, State

from ..env import (
    GLOBAL_CHANNELS,
    NUM_ACTIONS,
    EnvParams,
    EnvState,
    available_actions,
    global_state,
    observe,
    reset,
    sample_scenario,
    step_state,
)
from . import agent_names, observation_bounds, resolve

__all__ = ["OCSearchJaxMARL", "SearchState", "make"]


@struct.dataclass
class SearchState(State):
    """JaxMARL's State (done, step) plus the native state and the scenario drawn at reset."""

    env_state: EnvState
    target_start: jax.Array  # int32 [2]: this episode's target start (varies under a spread)
    log_miss: jax.Array  # float32 []: sum of ln(1 - up) so far in the episode


class OCSearchJaxMARL(MultiAgentEnv):
    """See the module docstring. Built by `make(preset, flat_obs=..., **overrides)`."""

    def __init__(self, params: EnvParams, target_spread: int = 0, flat_obs: bool = False,
                 world_state_obs: bool = False):
        super().__init__(num_agents=params.num_uavs)
        self.params, self.target_spread = params, int(target_spread)
        self.flat_obs, self.world_state_obs = bool(flat_obs), bool(world_state_obs)
        self.max_steps = params.max_steps
        self.agents = agent_names(params.num_uavs)
        self._low, self._high = observation_bounds(params)
        self._ws_low, self._ws_high = observation_bounds(params, GLOBAL_CHANNELS)
        shape = self._shape(self._low.shape)
        self.observation_spaces = {
            a: spaces.Box(self._low.reshape(shape), self._high.reshape(shape), shape) for a in self.agents
        }
        self.action_spaces = {a: spaces.Discrete(NUM_ACTIONS) for a in self.agents}

    @property
    def name(self) -> str:
        return "OCSearch"

    @property
    def agent_classes(self) -> dict:
        return {"uav": list(self.agents)}

    def world_state_space(self) -> spaces.Box:
        shape = self._shape(self._ws_low.shape)
        return spaces.Box(self._ws_low.reshape(shape), self._ws_high.reshape(shape), shape)

    # --- MultiAgentEnv --------------------------------------------------------------------------
    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key: jax.Array):
        k_scn, k_reset = jax.random.split(key)
        scen = sample_scenario(k_scn, self.params, self.target_spread)
        _, env_state = reset(k_reset, scen)
        state = SearchState(done=jnp.zeros((), bool), step=jnp.zeros((), jnp.int32), env_state=env_state,
                            target_start=jnp.asarray(scen.target_start, jnp.int32),
                            log_miss=jnp.zeros((), jnp.float32))
        return self.get_obs(state), state

    @partial(jax.jit, static_argnums=(0,))
    def step(self, key: jax.Array, state: SearchState, actions: dict, reset_state: SearchState | None = None):
        """MultiAgentEnv.step with the same keys and results, cheaper: the next state is chosen
        (stepped, or reset when dones["__all__"]) before its observation is built, so each step
        builds one observation instead of two."""
        key, key_reset = jax.random.split(key)
        stepped, rewards, dones, infos = self._transition(key, state, actions)
        fresh = self.reset(key_reset)[1] if reset_state is None else reset_state
        state = jax.tree.map(lambda x, y: jax.lax.select(dones["__all__"], x, y), fresh, stepped)
        return self.get_obs(state), state, rewards, dones, infos

    def step_env(self, key: jax.Array, state: SearchState, actions: dict):
        state, rewards, dones, infos = self._transition(key, state, actions)
        return self.get_obs(state), state, rewards, dones, infos

    def get_obs(self, state: SearchState) -> dict:
        obs = observe(state.env_state, self._scenario(state))
        out = {a: self._shape_array(obs[i]) for i, a in enumerate(self.agents)}
        if self.world_state_obs:
            out["world_state"] = jnp.broadcast_to(self.world_state(state), (self.num_agents,) + self._ws_shape())
        return out

    @partial(jax.jit, static_argnums=(0,))
    def get_avail_actions(self, state: SearchState) -> dict:
        avail = available_actions(state.env_state, self._scenario(state))
        return {a: avail[i] for i, a in enumerate(self.agents)}

    def world_state(self, state: SearchState) -> jax.Array:
        """The global state for a centralised critic: [H, W, GLOBAL_CHANNELS] (flat: [H*W*5])."""
        return self._shape_array(global_state(state.env_state, self._scenario(state)))

    # --- helpers --------------------------------------------------------------------------------
    def _transition(self, key: jax.Array, state: SearchState, actions: dict):
        """One native step without the observation: -> (state, rewards, dones, infos)."""
        acts = jnp.stack([jnp.reshape(actions[a], ()) for a in self.agents])
        env_state, reward, term, trunc, info = step_state(key, state.env_state, acts, self._scenario(state))
        done = term | trunc
        log_miss = state.log_miss + jnp.sum(jnp.log1p(-jnp.clip(info["up"], 0.0, 1.0)))
        state = state.replace(done=done, step=env_state.t, env_state=env_state, log_miss=log_miss)
        u = self.num_agents
        rewards = {a: reward for a in self.agents}
        dones = {a: done for a in self.agents}
        dones["__all__"] = done
        infos = {
            "up": info["up"],
            "violations": jnp.full((u,), info["violations"]),
            "detection_prob": jnp.full((u,), 1.0 - jnp.exp(log_miss)),
        }
        return state, rewards, dones, infos

    def _scenario(self, state: SearchState) -> EnvParams:
        return self.params.replace(target_start=state.target_start)

    def _shape(self, shape: tuple) -> tuple:
        return (math.prod(shape),) if self.flat_obs else tuple(shape)

    def _ws_shape(self) -> tuple:
        return self._shape(self._ws_low.shape)

    def _shape_array(self, x: jax.Array) -> jax.Array:
        return x.reshape(-1) if self.flat_obs else x


def make(preset: str = "paper", flat_obs: bool = False, world_state_obs: bool = False,
         **overrides) -> OCSearchJaxMARL:
    """A JaxMARL MultiAgentEnv of the named preset with EnvParams `overrides` (and `target_spread`)."""
    params, spread = resolve(preset, overrides)
    return OCSearchJaxMARL(params, spread, flat_obs=flat_obs, world_state_obs=world_state_obs)

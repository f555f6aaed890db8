"""Adapters of the search env to other ecosystems. Each sits on top of `oc_mappo_jax.env` alone
and imports its ecosystem only when imported itself:

- `oc_mappo_jax.adapters.pettingzoo.parallel_env(preset, **overrides)`: a PettingZoo ParallelEnv
  (NumPy in and out; `pip install 'oc_mappo_jax[pettingzoo]'`);
- `oc_mappo_jax.adapters.jaxmarl.make(preset, flat_obs=False, **overrides)`: a JaxMARL
  MultiAgentEnv (pure JAX, jittable, vmappable; `pip install 'oc_mappo_jax[jaxmarl]'`).
"""

from __future__ import annotations

import dataclasses

from ..env import EnvParams, get_preset

AGENT_PREFIX = "uav_"
TIME_LEFT_ROUNDING = 1e-6


def agent_names(num_uavs: int) -> list[str]:
    return [f"{AGENT_PREFIX}{i}" for i in range(num_uavs)]


def resolve(preset: str, overrides: dict) -> tuple[EnvParams, int]:
    """The preset's EnvParams with `overrides` (EnvParams fields, plus `target_spread`) applied.
    -> (params, target_spread). Unknown names and bad values raise ValueError naming them."""
    base = get_preset(preset)
    over = dict(overrides)
    spread = int(over.pop("target_spread", base.target_spread))
    if spread < 0:
        raise ValueError(f"target_spread: must be >= 0, got {spread}")
    known = {f.name for f in dataclasses.fields(EnvParams)}
    unknown = sorted(set(over) - known)
    if unknown:
        raise ValueError(f"unknown EnvParams field(s) {unknown}; known: {sorted(known)} and target_spread")
    return dataclasses.replace(base.env, **over), spread


def observation_bounds(params: EnvParams, channels: int | None = None):
    """(low, high) float32 [H, W, C] of `observe` (channels=None) or of `global_state`
    (channels=GLOBAL_CHANNELS), channel by channel (see env/observe.py): TPM/max, time left, own
    position and IDs in [0, 1]; UAV occupancy in [0, U]; summed cos/sin of headings in [-U, U];
    own cos/sin in [-1, 1]. The time left is 1 - t / T in float32, which at t = T can come out a
    rounding error below 0, so its lower bound is -TIME_LEFT_ROUNDING rather than 0."""
    import numpy as np

    from ..env import GLOBAL_CHANNELS, obs_channels

    u = params.num_uavs
    c = obs_channels(u) if channels is None else channels
    low, high = np.zeros(c, np.float32), np.ones(c, np.float32)
    low[4] = -TIME_LEFT_ROUNDING
    high[1] = u
    low[2:4], high[2:4] = -u, u
    if c > GLOBAL_CHANNELS:
        low[6:8] = -1.0
    shape = (params.height, params.width, c)
    return np.broadcast_to(low, shape).copy(), np.broadcast_to(high, shape).copy()

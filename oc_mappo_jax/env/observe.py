"""Observations as image channels (paper 5.1.2-5.1.3, Fig. 4), channels last: [..., H, W, C].

Global state (critic), GLOBAL_CHANNELS:
  0 TPM / max(TPM)  (shape of the belief; its absolute scale is 1 under exact Bayes)
  1 UAV occupancy   (how many UAVs sit in each cell)
  2 cos(heading), 3 sin(heading) summed over the UAVs in each cell
  4 fraction of the episode left (a constant plane: the value of a finite horizon depends on it)
Actor observation for UAV u: the global channels, then
  5 own position (one-hot), 6 own cos(heading), 7 own sin(heading) at that cell,
  8.. one-hot UAV ID as constant planes (parameter sharing tells the UAVs apart by it).
Padded (EnvParams' size leaves): a masked UAV is on no plane (its own planes are 0 too), the
global channels are 0 outside the valid area, and the time left counts down to `horizon`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .dynamics import active_mask, area_mask, episode_length
from .params import EnvParams

GLOBAL_CHANNELS = 5
_ANGLES = np.arange(8) * np.pi / 4


def obs_channels(num_uavs: int) -> int:
    return GLOBAL_CHANNELS + 3 + num_uavs


def uav_plane_values(heading: jax.Array) -> jax.Array:
    """[U, 3]: what each UAV's three planes hold at its cell: 1 (position), cos and sin of its heading."""
    cos = jnp.asarray(np.cos(_ANGLES), jnp.float32)[heading]
    sin = jnp.asarray(np.sin(_ANGLES), jnp.float32)[heading]
    return jnp.stack([jnp.ones(heading.shape, jnp.float32), cos, sin], -1)


def uav_planes(state, params: EnvParams) -> jax.Array:
    """[U, H, W, 3]: each UAV's one-hot position, cos and sin of its heading at that cell."""
    rows = jnp.arange(params.height)[None, :, None]
    cols = jnp.arange(params.width)[None, None, :]
    at = (rows == state.pos[:, 0, None, None]) & (cols == state.pos[:, 1, None, None])
    if params.active is not None:
        at = at & active_mask(params)[:, None, None]
    return at.astype(jnp.float32)[..., None] * uav_plane_values(state.heading)[:, None, None, :]


def _global_from_planes(state, params: EnvParams, planes: jax.Array) -> jax.Array:
    tpm = state.tpm / jnp.maximum(jnp.max(state.tpm), 1e-30)
    left = 1.0 - state.t.astype(jnp.float32) / episode_length(params)
    left = jnp.full((params.height, params.width), left, jnp.float32)
    if params.valid_height is not None or params.valid_width is not None:
        left = jnp.where(area_mask(params), left, 0.0)  # the other channels are 0 there already
    return jnp.concatenate([tpm[..., None], planes.sum(0), left[..., None]], axis=-1)


def global_state(state, params: EnvParams) -> jax.Array:
    """[H, W, GLOBAL_CHANNELS] for the centralised critic."""
    return _global_from_planes(state, params, uav_planes(state, params))


def observe(state, params: EnvParams) -> jax.Array:
    """[U, H, W, obs_channels(U)]: one observation per UAV, for the shared actor."""
    planes = uav_planes(state, params)
    g = _global_from_planes(state, params, planes)
    u = params.num_uavs
    ids = jnp.broadcast_to(jnp.eye(u, dtype=jnp.float32)[:, None, None, :], (u, params.height, params.width, u))
    g = jnp.broadcast_to(g[None], (u,) + g.shape)
    return jnp.concatenate([g, planes, ids], axis=-1)

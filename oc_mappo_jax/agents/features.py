"""Network inputs beyond the paper's image channels: what makes the task learnable.

The paper's actor sees the whole map through patch convolutions (4x4 cells per patch on 32x32).
It chooses a *turn*, so what it needs most is where the probability mass lies relative to itself,
in its own heading frame, at full resolution nearby; a 4x4 patch blurs exactly that. And the
paper's global state sums the UAV planes, so the critic cannot tell which UAV is where.

- `ego_view`: per UAV, a (2r+1) x (2r+1) crop of the map centred on the UAV, turned by quarter
  turns so that its heading points the same way in every crop (odd, diagonal headings point along
  one diagonal of the crop and are flagged), with channels: belief (scaled like the global state),
  inside-the-grid, other UAVs. Beside it, scalars: time left, the diagonal flag, the available
  actions, the UAV's cell as fractions of the grid.
- `critic_state`: the global state with one position / cos / sin plane triple per UAV in ID order
  instead of their sums.

Both are pure functions of one environment's state; the trainer vmaps them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..env import available_actions
from ..env.dynamics import episode_length, valid_area
from ..env.observe import uav_planes
from ..env.params import EnvParams

EGO_CHANNELS = 3
EGO_SCALARS = 8  # time left, diagonal flag, 3 available actions, row / H, col / W, bias 1


def ego_view(state, params: EnvParams, radius: int, active: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """-> (crops [U, 2r+1, 2r+1, EGO_CHANNELS], scalars [U, EGO_SCALARS]). With `active` [U] bool, the
    other-UAV channel shows only the active UAVs (masked, padding UAVs are nowhere). On a padded grid
    (EnvParams' size leaves) "the grid" is its valid area and the time left counts to the horizon,
    so a padded env's views are the native env's.

    The crop, turned by `rotate_to_heading`, is read straight from the grid: cell (i, j) of UAV u's
    turned crop is grid cell pos_u - r + (A_q[i, j], B_q[i, j]), with (A_q, B_q) the static index
    tables of q = heading // 2 quarter turns. So the belief is one gather from the padded map per
    UAV, and the in-grid and other-UAV channels are index comparisons: no full-size per-UAV maps, no
    crop-then-rotate copies (this runs per sample of every minibatch, so its memory traffic counts).
    """
    u, side = params.num_uavs, 2 * radius + 1
    belief = state.tpm / jnp.maximum(jnp.max(state.tpm), 1e-30)
    padded = jnp.pad(belief, radius)  # zero = off the grid
    a_tab, b_tab = _turned_offsets(side)  # [4, side, side] each
    q = (state.heading // 2)[:, None, None]  # [U, 1, 1]
    pick = lambda tab: sum(jnp.where(q == k, tab[k], 0) for k in range(4))  # noqa: E731  (no gather)
    rows = state.pos[:, 0, None, None] - radius + pick(a_tab)  # [U, side, side] grid rows
    cols = state.pos[:, 1, None, None] - radius + pick(b_tab)
    w_pad = params.width + 2 * radius
    b = padded.reshape(-1).at[(rows + radius) * w_pad + cols + radius].get(mode="promise_in_bounds")
    area = valid_area(params)
    last = (params.height, params.width) if area is None else (area[0], area[1])
    inside = (rows >= 0) & (rows < last[0]) & (cols >= 0) & (cols < last[1])
    others = jnp.zeros(rows.shape, jnp.float32)
    for v in range(u):  # UAVs written out: every UAV but u at each cell
        at_v = (rows == state.pos[v, 0]) & (cols == state.pos[v, 1]) & (jnp.arange(u) != v)[:, None, None]
        if active is not None:
            at_v = at_v & active[v]
        others = others + at_v.astype(jnp.float32)
    crops = jnp.stack([b, inside.astype(jnp.float32), others], -1)
    left = 1.0 - state.t.astype(jnp.float32) / episode_length(params)
    if area is None:
        last_r, last_c = max(params.height - 1, 1), max(params.width - 1, 1)
    else:
        last_r, last_c = (jnp.maximum(area[i] - 1, 1).astype(jnp.float32) for i in (0, 1))
    scalars = jnp.concatenate([
        jnp.full((u, 1), left),
        (state.heading % 2).astype(jnp.float32)[:, None],
        available_actions(state, params).astype(jnp.float32),
        state.pos[:, :1].astype(jnp.float32) / last_r,
        state.pos[:, 1:].astype(jnp.float32) / last_c,
        jnp.ones((u, 1), jnp.float32),
    ], -1)
    return crops, scalars


def _turned_offsets(side: int):
    """(A, B) [4, side, side]: cell (i, j) of a crop turned q quarter turns by `rotate_to_heading`
    holds cell (A[q, i, j], B[q, i, j]) of the unturned crop (numbers known at trace time)."""
    idx = np.arange(side * side).reshape(side, side)
    turned = np.stack([np.rot90(idx, q, axes=(0, 1)) for q in range(4)])
    return turned // side, turned % side


def rotate_to_heading(crops: jax.Array, heading: jax.Array) -> jax.Array:
    """Turn each crop [side, side, C] by heading // 2 quarter turns, offset (d_row, d_col) going to
    (-d_col, d_row) per turn, so that headings k = 0, 2, 4, 6 all point along +col of the result
    and k = 1, 3, 5, 7 along (+row, +col). (All four turns are computed and one is picked: a traced
    number of turns has no rot90.)"""
    turns = jnp.stack([jnp.rot90(crops, q, axes=(1, 2)) for q in range(4)])  # [4, U, side, side, C]
    q = heading // 2
    return turns[q, jnp.arange(crops.shape[0])]


def critic_state(state, params: EnvParams) -> jax.Array:
    """[H, W, 2 + 3U]: belief, time left, then each UAV's position / cos / sin planes in ID order."""
    planes = uav_planes(state, params)  # [U, H, W, 3]
    belief = state.tpm / jnp.maximum(jnp.max(state.tpm), 1e-30)
    left = jnp.full(belief.shape, 1.0 - state.t.astype(jnp.float32) / episode_length(params))
    per_uav = jnp.moveaxis(planes, 0, 2).reshape(params.height, params.width, -1)
    return jnp.concatenate([belief[..., None], left[..., None], per_uav], -1)


def critic_channels(num_uavs: int) -> int:
    return 2 + 3 * num_uavs


"""The three pieces of one step: target motion M, UAV motion, and the scan update B (DESIGN.md).

Every function works on one environment; batching is `jax.vmap`'s job. Grid shapes are static.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .params import EnvParams

# Heading k (k * 45 degrees, 0 = east, counter-clockwise) -> (d_row, d_col); row 0 is the bottom.
HEADING_DELTAS = np.array(
    [[0, 1], [1, 1], [1, 0], [1, -1], [0, -1], [-1, -1], [-1, 0], [-1, 1]], dtype=np.int32
)
NUM_ACTIONS = 3  # 0 = turn left, 1 = straight, 2 = turn right
LOG_GUARD = 1e-6  # up is clipped to 1 - LOG_GUARD before the log


# --------------------------------------------------------------------------- target motion M
def neighbour_count(height: int, width: int) -> np.ndarray:
    """In-grid cells of each cell's 3x3 neighbourhood (itself included): 4, 6 or 9."""
    rows = np.full(height, 3.0)
    rows[0] -= 1
    rows[-1] -= 1 if height > 1 else 0
    cols = np.full(width, 3.0)
    cols[0] -= 1
    cols[-1] -= 1 if width > 1 else 0
    if height == 1:
        rows[:] = 1
    if width == 1:
        cols[:] = 1
    return (rows[:, None] * cols[None, :]).astype(np.float32)


def _box3(x: jax.Array) -> jax.Array:
    """Zero-padded 3x3 box sum, as two separable passes of shifted slices (cheaper than lax.conv
    for this size on CPU, and it fuses with the surrounding elementwise work)."""
    p = jnp.pad(x, ((1, 1), (0, 0)))
    x = p[:-2] + p[1:-1] + p[2:]
    p = jnp.pad(x, ((0, 0), (1, 1)))
    return p[:, :-2] + p[:, 1:-1] + p[:, 2:]


def diffuse(tpm: jax.Array, boundary: str) -> tuple[jax.Array, jax.Array]:
    """One step of the target's random walk applied to the map: returns (tpm', mass that left).

    reflect: each cell's mass is split equally among its in-grid neighbours (mass conserved).
    absorb:  the literal zero-padded 3x3 mean filter; the mass walking off the grid is returned.
    """
    h, w = tpm.shape
    if boundary == "reflect":
        out = _box3(tpm / jnp.asarray(neighbour_count(h, w)))
        return out, jnp.zeros((), tpm.dtype)
    if boundary == "absorb":
        out = _box3(tpm) / 9.0
        off = (9.0 - jnp.asarray(neighbour_count(h, w))) / 9.0  # share of each cell leaving
        return out, jnp.sum(tpm * off)
    raise ValueError(f"EnvParams.boundary: unknown mode {boundary!r}")


# --------------------------------------------------------------------------- UAV motion
def turn(heading: jax.Array, actions: jax.Array, turn_steps: int) -> jax.Array:
    """Action 0 turns left (+turn_steps), 1 keeps the heading, 2 turns right (-turn_steps)."""
    return jnp.mod(heading + turn_steps * (1 - actions), 8)


def heading_delta(heading: jax.Array) -> jax.Array:
    return jnp.asarray(HEADING_DELTAS)[heading]


def _limits(params: EnvParams) -> jax.Array:
    return jnp.array([params.height - 1, params.width - 1], jnp.int32)


def move(pos: jax.Array, heading: jax.Array, actions: jax.Array, params: EnvParams):
    """Turn, then move one cell along the new heading, clipped to the grid. pos [U, 2], heading [U]."""
    new_heading = turn(heading, actions, params.turn_steps)
    new_pos = jnp.clip(pos + heading_delta(new_heading), 0, _limits(params))
    return new_pos, new_heading


def available_actions(pos: jax.Array, heading: jax.Array, params: EnvParams) -> jax.Array:
    """bool [U, 3]: actions whose move stays on the grid. A UAV with none (facing out of a
    corner) gets all three, since the clipped move is then the only thing that can happen."""
    acts = jnp.arange(NUM_ACTIONS, dtype=jnp.int32)
    cand = turn(heading[:, None], acts[None, :], params.turn_steps)  # [U, 3]
    dest = pos[:, None, :] + heading_delta(cand)  # [U, 3, 2]
    ok = jnp.all((dest >= 0) & (dest <= _limits(params)), axis=-1)
    return ok | ~jnp.any(ok, axis=-1, keepdims=True)


def separation_violations(pos: jax.Array, min_separation: int) -> jax.Array:
    """Number of UAV pairs closer than min_separation (Chebyshev)."""
    u = pos.shape[0]
    if u < 2 or min_separation <= 0:
        return jnp.zeros((), jnp.int32)
    d = jnp.max(jnp.abs(pos[:, None, :] - pos[None, :, :]), axis=-1)
    close = (d < min_separation) & jnp.triu(jnp.ones((u, u), bool), 1)
    return jnp.sum(close).astype(jnp.int32)


# --------------------------------------------------------------------------- scan update B
def footprint_masks(pos: jax.Array, params: EnvParams) -> jax.Array:
    """float [U, H, W]: 1 on each UAV's square footprint of Chebyshev radius sensor_radius."""
    rows = jnp.arange(params.height)[None, :, None]
    cols = jnp.arange(params.width)[None, None, :]
    r = params.sensor_radius
    inside_r = jnp.abs(rows - pos[:, 0, None, None]) <= r
    inside_c = jnp.abs(cols - pos[:, 1, None, None]) <= r
    return (inside_r & inside_c).astype(jnp.float32)


def miss_likelihood(pos: jax.Array, params: EnvParams) -> jax.Array:
    """L(c) = prod_u (1 - p 1[c in D_u]): the chance every UAV misses a target sitting in c."""
    return jnp.prod(1.0 - params.p_detect * footprint_masks(pos, params), axis=0)


def scan_update(tpm: jax.Array, off_mass: jax.Array, pos: jax.Array, params: EnvParams):
    """Bayes update B for a no-detection step, UAVs in index order.

    Returns (tpm', off_mass', up [U]). `off_mass` is the probability that the target has walked
    off the grid (absorb borders; 0 under reflect); exact mode keeps it in the normalisation.
    """
    p = jnp.asarray(params.p_detect, tpm.dtype)
    masks = footprint_masks(pos, params)  # [U, H, W]
    if params.bayes == "exact":
        # Joint-likelihood form: partial products L_u = prod_{v<=u} (1 - p m_v) give every UAV's
        # unnormalised survival mass at once; normalise by the actual final sum, never by 1 - up
        # (which would amplify rounding in the total mass at every step).
        partial = jnp.cumprod(1.0 - p * masks, axis=0)  # [U, H, W]
        z = jnp.sum(tpm * partial, axis=(1, 2)) + off_mass  # mass left after UAV u
        z_all = jnp.concatenate([(jnp.sum(tpm) + off_mass)[None], z])  # z_0 .. z_U
        # With p = 1 a footprint can cover all the mass (z = 0: detection is certain); the
        # no-detection posterior is then undefined, so keep the unscanned map rather than 0 / 0.
        prev, last = z_all[:-1], z_all[-1]
        up = jnp.where(prev > 0, (prev - z_all[1:]) / jnp.where(prev > 0, prev, 1.0), 1.0)
        ok = last > 0
        safe = jnp.where(ok, last, 1.0)
        new = jnp.where(ok, tpm * partial[-1] / safe, tpm)
        return new, jnp.where(ok, off_mass / safe, off_mass), up
    if params.bayes == "paper":
        # The per-cell formula as printed (paper Eq. 2), applied once per scanning UAV, no
        # renormalisation: an approximation whose error the experiments measure.
        def one(t, m):
            up_u = jnp.sum(p * m * t)
            denom = (1 - p) * t + p * (1 - t)  # 0 only when p = 1 and t = 1
            scanned = t * (1 - p) / jnp.where(denom > 0, denom, 1.0)
            return jnp.where(m > 0, scanned, t), up_u

        new, up = jax.lax.scan(one, tpm, masks)
        return new, off_mass, up
    raise ValueError(f"EnvParams.bayes: unknown mode {params.bayes!r}")


def team_log_miss(up: jax.Array) -> jax.Array:
    """sum_u ln(1 - up_u), with up guarded below 1 so the log stays finite."""
    return jnp.sum(jnp.log1p(-jnp.clip(up, 0.0, 1.0 - LOG_GUARD)))


# --------------------------------------------------------------------------- the hidden target
OFF_GRID = -1  # a target that walked off an absorbing border is (-1, -1) for good


def walk_target(key: jax.Array, target: jax.Array, params: EnvParams) -> jax.Array:
    """One step of the target's own random walk, the same kernel as `diffuse`.

    reflect: uniform over the in-grid cells of the 3x3 neighbourhood, which is a product of an
    in-grid row choice and an in-grid column choice, so rows and columns are drawn independently.
    absorb: uniform over all 9; leaving the grid is final.
    """
    lim = _limits(params)
    if params.boundary == "reflect":
        lo = jnp.maximum(target - 1, 0)
        hi = jnp.minimum(target + 1, lim)
        u = jax.random.uniform(key, (2,))
        step = jnp.floor(u * (hi - lo + 1)).astype(jnp.int32)
        return jnp.minimum(lo + step, hi)
    d = jax.random.randint(key, (2,), -1, 2)
    new = target + d
    gone = jnp.any((new < 0) | (new > lim)) | jnp.any(target < 0)
    return jnp.where(gone, OFF_GRID, new)


def target_miss_prob(target: jax.Array, pos: jax.Array, params: EnvParams) -> jax.Array:
    """Chance every UAV misses a target at `target` [2]: prod_u (1 - p 1[target in D_u])."""
    inside = jnp.all(jnp.abs(pos - target[None, :]) <= params.sensor_radius, axis=-1)
    inside = inside & jnp.all(target >= 0)
    return jnp.prod(jnp.where(inside, 1.0 - params.p_detect, 1.0))

"""The env's belief update in a form XLA:CPU runs faster: dynamics.diffuse_and_scan (M, then
B) in one pass over the map.

The step (core.step_state) and the beam search use it; tests/test_kernels.py holds it equal to
env/dynamics.py's plain model to float32 rounding. It is the one form kept because it measures
faster than the model's (docs/performance.md, "The physics and its kernels"). Why: the env is
bound by memory traffic, and every full-map pass XLA materialises costs a read and a write of the
map.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .dynamics import active_mask, area_neighbour_count, neighbour_count, valid_area
from .params import EnvParams


def diffuse_and_scan(tpm: jax.Array, off_mass: jax.Array, pos: jax.Array, params: EnvParams):
    """dynamics.diffuse_and_scan with the diffused map never written: -> (tpm', off', up [U]).

    The diffused map is an expression (9 slices of the padded source) that XLA fuses into the one
    pass writing the posterior. The per-UAV sums come from each UAV's footprint block alone, its
    cells read from the padded source (9 taps each). The mass comes from the input map (M moves
    mass and never creates it; absorb: what leaves goes to off_mass), and Z is that mass less what
    the UAVs removed, so no full-map pass over TPM * L is needed. On a padded grid the diffused
    map, full and in blocks, is cut to the valid area (what the box sum spills past its border)."""
    h, w = tpm.shape
    area = valid_area(params)
    n = jnp.asarray(neighbour_count(h, w)) if area is None else area_neighbour_count((h, w), area)
    if params.boundary == "reflect":
        inv_n = jnp.asarray(1.0 / neighbour_count(h, w)) if area is None else 1.0 / n
        src, scale, off = tpm * inv_n, 1.0, off_mass
    elif params.boundary == "absorb":
        leave = (9.0 - n) / 9.0  # share of each cell leaving
        src, scale, off = tpm, 1.0 / 9.0, off_mass + jnp.sum(tpm * leave)
    else:
        raise ValueError(f"EnvParams.boundary: unknown mode {params.boundary!r}")
    padded = jnp.pad(src, 1)
    full = _box_of_padded(padded, h, w) * scale
    if area is not None:
        full = jnp.where((jnp.arange(h)[:, None] < area[0]) & (jnp.arange(w)[None, :] < area[1]), full, 0.0)

    def gather(corner, f):  # block of the diffused map = scale x 3x3 sums of an (F+2)^2 block of `padded`
        block = _box_of_padded(_gather_block(padded, corner, f + 2), f, f) * scale
        if area is None:
            return block
        a = jnp.arange(f)
        inside = ((corner[:, 0:1] + a < area[0])[:, :, None]) & ((corner[:, 1:2] + a < area[1])[:, None, :])
        return jnp.where(inside, block, 0.0)

    return _scan(full, gather, jnp.sum(tpm) + off_mass, off, pos, params)


def _scan(tpm: jax.Array, gather, mass: jax.Array, off_mass: jax.Array, pos: jax.Array, params: EnvParams):
    """dynamics.scan_update of map `tpm` [H, W] (its footprint blocks read through `gather`), whose
    mass with the off-grid part is `mass`. Full-map work is one elementwise pass with the
    footprints rebuilt from row and column indicators inside it."""
    p = jnp.asarray(params.p_detect, tpm.dtype)
    q = 1.0 - p
    one = jnp.ones((), tpm.dtype)
    n_uav = params.num_uavs
    rows, cols = _footprint_rows_cols(pos, params)
    inside = [rows[u][:, None] & cols[u][None, :] for u in range(n_uav)]  # fused, not stored
    blocks, own, cover = _footprint_blocks(gather, pos, params)
    if params.active is not None:  # a masked UAV scans nothing: no footprint, in the map or a block
        on = active_mask(params)
        inside = [m & on[u] for u, m in enumerate(inside)]
        own = own & on[:, None, None]
        cover = cover & on[:, None, None, None]
    if params.bayes == "exact":
        like = jnp.where(inside[0], q, one)
        for m in inside[1:]:
            like = like * jnp.where(m, q, one)
        # UAV u removes p * (its footprint's mass as UAVs 0..u-1 left it), from its block alone:
        # seen_before [U, F, F] = prod over v < u of (1 - p 1[cell in D_v]) on block u.
        earlier = (np.arange(n_uav)[:, None] < np.arange(n_uav)[None, :])[..., None, None]  # [V, U, 1, 1]
        seen_before = jnp.prod(jnp.where(cover & earlier, q, one), axis=0)
        removed = p * jnp.sum(jnp.where(own, blocks * seen_before, 0.0), axis=(1, 2))  # [U]
        # Z is the mass less what the UAVs removed (sum_u removed_u = sum(TPM * (1 - L)) exactly):
        # no pass over TPM * L. z >= (1 - p) mass, so its relative rounding is at most ~eps / (1 - p).
        z = mass - jnp.sum(removed)
        before = mass - (jnp.cumsum(removed) - removed)  # [U] the mass left when u scans
        up = jnp.where(before > 0, removed / jnp.where(before > 0, before, 1.0), 1.0)
        ok = z > 1e-6 * mass
        safe = jnp.where(ok, z, 1.0)
        return jnp.where(ok, tpm * like / safe, tpm), jnp.where(ok, off_mass / safe, off_mass), up
    if params.bayes == "paper":
        def scanned(t):
            denom = q * t + p * (1 - t)  # 0 only when p = 1 and t = 1
            return t * q / jnp.where(denom > 0, denom, 1.0)

        seen = blocks  # block u as UAVs 0..u-1 left it, all blocks at once
        for v in range(n_uav - 1):
            hit = cover[v] & (np.arange(n_uav) > v)[:, None, None]
            seen = jnp.where(hit, scanned(seen), seen)
        up = p * jnp.sum(jnp.where(own, seen, 0.0), axis=(1, 2))
        new = tpm
        for m in inside:
            new = jnp.where(m, scanned(new), new)
        return new, off_mass, up
    raise ValueError(f"EnvParams.bayes: unknown mode {params.bayes!r}")


def _footprint_rows_cols(pos: jax.Array, params: EnvParams):
    """bool [U, H] and [U, W]: the rows and the columns within sensor_radius of each UAV. D_u is
    their outer product, so a full-map mask is computed where it is used and never stored."""
    r = params.sensor_radius
    rows = jnp.abs(jnp.arange(params.height)[None, :] - pos[:, 0:1]) <= r
    cols = jnp.abs(jnp.arange(params.width)[None, :] - pos[:, 1:2]) <= r
    return rows, cols


def _gather_block(x: jax.Array, corner: jax.Array, side: int) -> jax.Array:
    """x's side x side blocks [U, side, side] with corners [U, 2]: one flat gather with indices known
    to be in range (XLA:CPU computes a gather's index arithmetic and clamping per element, so the
    simplest form is the cheapest)."""
    a = jnp.arange(side)
    flat = (corner[:, 0, None, None] + a[:, None]) * x.shape[1] + corner[:, 1, None, None] + a[None, :]
    return x.reshape(-1).at[flat].get(mode="promise_in_bounds")


def _footprint_blocks(gather, pos: jax.Array, params: EnvParams):
    """The F x F block of the map (F = footprint side) around each UAV, its corner clamped into the
    grid so that it holds all of D_u on the grid: blocks [U, F, F] = gather(corners [U, 2], F).
    With it, own [U, F, F] (cell (i, j) of block u lies in D_u) and cover [V, U, F, F] (it lies in
    D_v). The per-UAV sums of the scan update only need these few cells."""
    r, f = params.sensor_radius, params.footprint
    corner = jnp.clip(pos - r, 0, jnp.array([params.height - f, params.width - f], jnp.int32))  # [U, 2]
    rows = corner[:, 0:1] + jnp.arange(f)  # [U, F] grid rows of block u
    cols = corner[:, 1:2] + jnp.arange(f)
    blocks = gather(corner, f)
    in_r = jnp.abs(rows - pos[:, None, 0:1]) <= r  # [V, U, F]
    in_c = jnp.abs(cols - pos[:, None, 1:2]) <= r
    cover = in_r[..., :, None] & in_c[..., None, :]  # [V, U, F, F]
    own = (jnp.abs(rows - pos[:, 0:1]) <= r)[:, :, None] & (jnp.abs(cols - pos[:, 1:2]) <= r)[:, None, :]
    return blocks, own, cover


def _box_of_padded(p: jax.Array, h: int, w: int) -> jax.Array:
    """dynamics.box_sum of a map already padded: reused by the blocks below."""
    return sum(p[..., i : i + h, j : j + w] for i in range(3) for j in range(3))

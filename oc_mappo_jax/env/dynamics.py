"""The three pieces of one step: target motion M, UAV motion, and the scan update B (docs/model.md).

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
    """Zero-padded 3x3 box sum: one pad, then the sum of its 9 shifted slices.

    Why this form: XLA:CPU emits a pad (like any data movement: concatenate, dynamic_update_slice)
    as scalar code, but a sum of slices of a materialised array as vector code. One pad instead of
    the two of the separable form is the cheaper trade (measured 1.6x on the paper grid under vmap;
    lax.conv, lax.reduce_window and the separable sums inside one fusion were slower).
    """
    h, w = x.shape
    return _box3_of_padded(jnp.pad(x, 1), h, w)


def _box3_of_padded(p: jax.Array, h: int, w: int) -> jax.Array:
    return sum(p[..., i : i + h, j : j + w] for i in range(3) for j in range(3))


def diffuse(tpm: jax.Array, boundary: str) -> tuple[jax.Array, jax.Array]:
    """One step of the target's random walk applied to the map: returns (tpm', mass that left).

    reflect: each cell's mass is split equally among its in-grid neighbours (mass conserved).
    absorb:  the literal zero-padded 3x3 mean filter; the mass walking off the grid is returned.
    """
    h, w = tpm.shape
    if boundary == "reflect":
        out = _box3(tpm * jnp.asarray(1.0 / neighbour_count(h, w)))
        return out, jnp.zeros((), tpm.dtype)
    if boundary == "absorb":
        out = _box3(tpm) * (1.0 / 9.0)
        off = (9.0 - jnp.asarray(neighbour_count(h, w))) / 9.0  # share of each cell leaving
        return out, jnp.sum(tpm * off)
    raise ValueError(f"EnvParams.boundary: unknown mode {boundary!r}")


# --------------------------------------------------------------------------- UAV motion
def turn(heading: jax.Array, actions: jax.Array, turn_steps: int) -> jax.Array:
    """Action 0 turns left (+turn_steps), 1 keeps the heading, 2 turns right (-turn_steps)."""
    return jnp.mod(heading + turn_steps * (1 - actions), 8)


def heading_delta(heading: jax.Array) -> jax.Array:
    """[..., 2] (d_row, d_col) of headings 0..7, i.e. HEADING_DELTAS[heading], by arithmetic: under
    vmap a table lookup is a gather, which XLA:CPU runs element by element.
    d_row(k) = round(sin(k * 45deg)) is +1 for k in 1..3, -1 for k in 5..7, else 0; d_col(k) = d_row(k + 2).
    """

    def d_row(k):
        return ((k >= 1) & (k <= 3)).astype(jnp.int32) - (k >= 5).astype(jnp.int32)

    return jnp.stack([d_row(heading), d_row((heading + 2) % 8)], axis=-1)


def _limits(params: EnvParams) -> jax.Array:
    return jnp.array([params.height - 1, params.width - 1], jnp.int32)


def move(pos: jax.Array, heading: jax.Array, actions: jax.Array, params: EnvParams):
    """Turn, then move one cell along the new heading, clipped to the grid. pos [U, 2], heading [U]."""
    new_heading = turn(heading, actions, params.turn_steps)
    new_pos = jnp.clip(pos + heading_delta(new_heading), 0, _limits(params))
    return new_pos, new_heading


def _sum_small(x: jax.Array) -> jax.Array:
    """Sum over the last (small: UAVs, actions, footprint cells) axis as a chain of adds. Under vmap
    a reduction over so few elements becomes a kernel of its own (often several, one per batch
    dimension layout); the adds fuse with the elementwise work around them."""
    total = x[..., 0]
    for k in range(1, x.shape[-1]):
        total = total + x[..., k]
    return total


def available_actions(pos: jax.Array, heading: jax.Array, params: EnvParams) -> jax.Array:
    """bool [U, 3]: actions whose move stays on the grid. A UAV with none (facing out of a
    corner) gets all three, since the clipped move is then the only thing that can happen."""
    acts = jnp.arange(NUM_ACTIONS, dtype=jnp.int32)
    cand = turn(heading[:, None], acts[None, :], params.turn_steps)  # [U, 3]
    dest = pos[:, None, :] + heading_delta(cand)  # [U, 3, 2]
    ok = (dest[..., 0] >= 0) & (dest[..., 0] < params.height) & (dest[..., 1] >= 0) & (dest[..., 1] < params.width)
    none = ~(ok[:, 0] | ok[:, 1] | ok[:, 2])  # written out: tiny reductions are kernels of their own
    return ok | none[:, None]


def separation_violations(pos: jax.Array, min_separation: int) -> jax.Array:
    """Number of UAV pairs closer than min_separation (Chebyshev)."""
    u = pos.shape[0]
    if u < 2 or min_separation <= 0:
        return jnp.zeros((), jnp.int32)
    count = jnp.zeros((), jnp.int32)
    for i, j in zip(*np.triu_indices(u, 1)):  # pairs written out (see _sum_small)
        d = jnp.maximum(jnp.abs(pos[i, 0] - pos[j, 0]), jnp.abs(pos[i, 1] - pos[j, 1]))
        count = count + (d < min_separation).astype(jnp.int32)
    return count


def joint_actions(num_uavs: int) -> np.ndarray:
    """int32 [3^U, U]: every joint action, in the shield's tie order: lexicographic in
    (a_0, ..., a_{U-1}), UAV 0 most significant, actions 0 < 1 < 2."""
    grids = np.meshgrid(*[np.arange(NUM_ACTIONS)] * num_uavs, indexing="ij")
    return np.stack([g.ravel() for g in grids], -1).astype(np.int32)


def joint_moves(pos: jax.Array, heading: jax.Array, params: EnvParams):
    """Every joint action's next step from (pos, heading), for the shield and the planners:
    -> (joint actions [J, U] in `joint_actions` order, cells [J, U, 2], headings [J, U], each UAV's
    action available [J, U], pairs closer than min_separation [J]). Each UAV's 3 moves are made
    once and gathered: a UAV's move does not depend on the others'."""
    u = jnp.arange(params.num_uavs)
    joint = jnp.asarray(joint_actions(params.num_uavs))
    acts = jnp.arange(NUM_ACTIONS, dtype=jnp.int32)
    one = jax.vmap(lambda a: move(pos, heading, jnp.full((params.num_uavs,), a), params), out_axes=1)
    cells, headings = (x[u, joint] for x in one(acts))  # [U, 3, ...] -> [J, U, ...]
    avail = available_actions(pos, heading, params)[u, joint]
    breaches = jax.vmap(lambda p: separation_violations(p, params.min_separation))(cells)
    return joint, cells, headings, avail, breaches


def shield(pos: jax.Array, heading: jax.Array, actions: jax.Array, params: EnvParams):
    """The separation shield: -> (the joint action flown [U], shielded [], the proposal's breaches []).

    A proposal whose move leaves some pair closer than min_separation is replaced by the nearest
    safe joint action: the fewest UAVs changed, each changed UAV taking one of its available actions
    (the shield never steers a UAV into the border clip); ties go to the first in `joint_actions`
    order. With no such action the proposal is flown (and penalised as under "penalty"). All 3^U
    joint actions are tried at once: 27 for the paper's 3 UAVs, cheap beside the scan update."""
    cand, _, _, avail, breaches = joint_moves(pos, heading, params)
    n = cand.shape[0]
    proposed_breaches = separation_violations(move(pos, heading, actions, params)[0], params.min_separation)
    safe = breaches == 0
    changed = cand != actions[None, :]
    allowed = jnp.all(~changed | avail, -1)
    cost = jnp.sum(changed, -1) * n + jnp.arange(n)  # fewest changed, then the fixed order
    best = jnp.argmin(jnp.where(safe & allowed, cost, n * (params.num_uavs + 2)))
    shielded = (proposed_breaches > 0) & jnp.any(safe & allowed)
    return jnp.where(shielded, cand[best], actions), shielded, proposed_breaches


# --------------------------------------------------------------------------- scan update B
def footprint_masks(pos: jax.Array, params: EnvParams) -> jax.Array:
    """float [U, H, W]: 1 on each UAV's square footprint of Chebyshev radius sensor_radius."""
    rows, cols = _footprint_rows_cols(pos, params)
    return (rows[:, :, None] & cols[:, None, :]).astype(jnp.float32)


def miss_likelihood(pos: jax.Array, params: EnvParams) -> jax.Array:
    """L(c) = prod_u (1 - p 1[c in D_u]): the chance every UAV misses a target sitting in c."""
    return jnp.prod(1.0 - params.p_detect * footprint_masks(pos, params), axis=0)


def _footprint_rows_cols(pos: jax.Array, params: EnvParams):
    """bool [U, H] and [U, W]: the rows and the columns within sensor_radius of each UAV. D_u is
    their outer product, so a full-map mask is computed where it is used and never stored."""
    r = params.sensor_radius
    rows = jnp.abs(jnp.arange(params.height)[None, :] - pos[:, 0:1]) <= r
    cols = jnp.abs(jnp.arange(params.width)[None, :] - pos[:, 1:2]) <= r
    return rows, cols


def _footprint_blocks(gather, pos: jax.Array, params: EnvParams):
    """The F x F block of the map (F = footprint side) around each UAV, its corner clamped into the
    grid so that it holds all of D_u on the grid: blocks [U, F, F] = gather(rows [U, F, 1], cols
    [U, 1, F]). With it, own [U, F, F] (cell (i, j) of block u lies in D_u) and cover [V, U, F, F]
    (it lies in D_v). The per-UAV sums of the scan update only need these few cells: a gather of
    F*F cells per UAV instead of a pass over the map."""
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


def _gather_block(x: jax.Array, corner: jax.Array, side: int) -> jax.Array:
    """x's side x side blocks [U, side, side] with corners [U, 2]: one flat gather with indices known
    to be in range (XLA:CPU computes a gather's index arithmetic and clamping per element, so the
    simplest form is the cheapest)."""
    a = jnp.arange(side)
    flat = (corner[:, 0, None, None] + a[:, None]) * x.shape[1] + corner[:, 1, None, None] + a[None, :]
    return x.reshape(-1).at[flat].get(mode="promise_in_bounds")


def _sum_cells(x: jax.Array) -> jax.Array:
    """Sum over the last two (small) axes, see _sum_small."""
    return _sum_small(x.reshape(x.shape[:-2] + (-1,)))


def scan_update(tpm: jax.Array, off_mass: jax.Array, pos: jax.Array, params: EnvParams):
    """Bayes update B for a no-detection step, UAVs in index order.

    Returns (tpm', off_mass', up [U]). `off_mass` is the probability that the target has walked
    off the grid (absorb borders; 0 under reflect); exact mode keeps it in the normalisation.
    """
    gather = lambda corner, f: _gather_block(tpm, corner, f)  # noqa: E731
    return _scan(tpm, gather, jnp.sum(tpm) + off_mass, off_mass, pos, params)


def diffuse_and_scan(tpm: jax.Array, off_mass: jax.Array, pos: jax.Array, params: EnvParams):
    """`scan_update(*diffuse(tpm), ...)` with the diffused map never written: -> (tpm', off', up).

    Why: the env is bound by memory traffic, and each full-map pass XLA materialises costs a read
    and a write of the map. Here the diffused map is an expression (9 slices of the padded source)
    that XLA fuses into the one pass writing the posterior; the footprint blocks read their cells
    from the padded source (9 taps each), and the mass comes from the input map, since M moves
    mass and never creates or destroys it (absorb: what leaves the grid goes to off_mass)."""
    h, w = tpm.shape
    if params.boundary == "reflect":
        src, scale, off = tpm * jnp.asarray(1.0 / neighbour_count(h, w)), 1.0, off_mass
    elif params.boundary == "absorb":
        leave = (9.0 - jnp.asarray(neighbour_count(h, w))) / 9.0  # share of each cell leaving
        src, scale, off = tpm, 1.0 / 9.0, off_mass + jnp.sum(tpm * leave)
    else:
        raise ValueError(f"EnvParams.boundary: unknown mode {params.boundary!r}")
    padded = jnp.pad(src, 1)
    full = _box3_of_padded(padded, h, w) * scale

    def gather(corner, f):  # block of the diffused map = scale x 3x3 sums of an (F+2)^2 block of `padded`
        return _box3_of_padded(_gather_block(padded, corner, f + 2), f, f) * scale

    return _scan(full, gather, jnp.sum(tpm) + off_mass, off, pos, params)


def _scan(tpm: jax.Array, gather, mass: jax.Array, off_mass: jax.Array, pos: jax.Array, params: EnvParams):
    """The scan update of map `tpm` [H, W] (read through `gather` for the footprint blocks), whose
    mass with the off-grid part is `mass`. Full-map work is one elementwise pass with the
    footprints rebuilt from row and column indicators inside it; the per-UAV sums (up_u) come from
    each UAV's footprint block alone."""
    p = jnp.asarray(params.p_detect, tpm.dtype)
    q = 1.0 - p
    one = jnp.ones((), tpm.dtype)
    rows, cols = _footprint_rows_cols(pos, params)
    inside = [rows[u][:, None] & cols[u][None, :] for u in range(params.num_uavs)]  # fused, not stored
    blocks, own, cover = _footprint_blocks(gather, pos, params)
    if params.bayes == "exact":
        # Joint-likelihood form: TPM' = TPM * L / z with L = prod_u (1 - p 1[c in D_u]) and z the
        # actual sum of TPM * L (+ off-grid mass): normalise by the measured mass, never by 1 - up
        # (which would amplify rounding in the total mass at every step).
        like = jnp.where(inside[0], q, one)
        for m in inside[1:]:
            like = like * jnp.where(m, q, one)
        # UAV u removes p * (its footprint's mass as UAVs 0..u-1 left it), from its block alone.
        n_uav = params.num_uavs
        seen_before = jnp.ones_like(blocks)
        for v in range(n_uav - 1):  # prod over v < u of (1 - p 1[cell in D_v]), all blocks at once
            later = (np.arange(n_uav) > v)[:, None, None]  # blocks u > v
            seen_before = seen_before * jnp.where(cover[v] & later, q, one)
        removed = p * _sum_cells(jnp.where(own, blocks * seen_before, 0.0))  # [U]
        # z, the mass left after every UAV's scan, is the map's measured mass less what the UAVs
        # removed (sum_u removed_u = sum(TPM * (1 - L)) exactly): no pass over TPM * L, so the
        # posterior below is the only full-map write. It is the measured mass, never 1 - up (which
        # would amplify rounding in the total mass at every step); z >= (1 - p) mass, so its
        # relative rounding error is at most ~eps / (1 - p).
        z = mass - _sum_small(removed)
        # The mass before UAV u is z plus what u and the later UAVs removed.
        before = [z + removed[n_uav - 1]]
        for u in reversed(range(n_uav - 1)):
            before.append(before[-1] + removed[u])
        before = jnp.stack(before[::-1])
        # With p = 1 a footprint can cover all the mass (z = 0 up to rounding: detection is
        # certain); the no-detection posterior is then undefined, so keep the unscanned map rather
        # than 0 / 0. "Up to rounding": z below 1e-6 of the mass is what is left of cancellation.
        up = jnp.where(before > 0, removed / jnp.where(before > 0, before, 1.0), 1.0)
        ok = z > 1e-6 * mass
        safe = jnp.where(ok, z, 1.0)
        new = jnp.where(ok, tpm * like / safe, tpm)
        return new, jnp.where(ok, off_mass / safe, off_mass), up
    if params.bayes == "paper":
        # The per-cell formula as printed (paper Eq. 2), applied once per scanning UAV, no
        # renormalisation: an approximation whose error the experiments measure.
        def scanned(t):
            denom = q * t + p * (1 - t)  # 0 only when p = 1 and t = 1
            return t * q / jnp.where(denom > 0, denom, 1.0)

        n_uav = params.num_uavs
        seen = blocks  # block u as UAVs 0..u-1 left it, all blocks at once
        for v in range(n_uav - 1):
            hit = cover[v] & (np.arange(n_uav) > v)[:, None, None]
            seen = jnp.where(hit, scanned(seen), seen)
        up = p * _sum_cells(jnp.where(own, seen, 0.0))
        new = tpm
        for m in inside:
            new = jnp.where(m, scanned(new), new)
        return new, off_mass, up
    raise ValueError(f"EnvParams.bayes: unknown mode {params.bayes!r}")


def team_log_miss(up: jax.Array) -> jax.Array:
    """sum_u ln(1 - up_u), with up guarded below 1 so the log stays finite."""
    return _sum_small(jnp.log1p(-jnp.clip(up, 0.0, 1.0 - LOG_GUARD)))


# --------------------------------------------------------------------------- the hidden target
OFF_GRID = -1  # a target that walked off an absorbing border is (-1, -1) for good


def walk_target(key: jax.Array, target: jax.Array, params: EnvParams) -> jax.Array:
    """One step of the target's own random walk, the same kernel as `diffuse`.

    reflect: uniform over the in-grid cells of the 3x3 neighbourhood, which is a product of an
    in-grid row choice and an in-grid column choice, so rows and columns are drawn independently.
    absorb: uniform over all 9; leaving the grid is final.
    """
    if params.boundary == "reflect":
        return walk_target_uniform(jax.random.uniform(key, (2,)), target, params)
    return _walk_absorb(target, jax.random.randint(key, (2,), -1, 2), params)


def walk_target_uniform(u: jax.Array, target: jax.Array, params: EnvParams) -> jax.Array:
    """`walk_target` driven by two uniforms u [..., 2] in [0, 1) instead of a key, for targets
    [..., 2]: the caller draws the numbers of many walks in one call (on CPU every threefry call
    is a loop of its own)."""
    lim = _limits(params)
    if params.boundary == "reflect":
        lo = jnp.maximum(target - 1, 0)
        hi = jnp.minimum(target + 1, lim)
        step = jnp.floor(u * (hi - lo + 1)).astype(jnp.int32)
        return jnp.minimum(lo + step, hi)
    return _walk_absorb(target, jnp.minimum(jnp.floor(u * 3.0).astype(jnp.int32), 2) - 1, params)


def _walk_absorb(target: jax.Array, d: jax.Array, params: EnvParams) -> jax.Array:
    new = target + d
    gone = jnp.any((new < 0) | (new > _limits(params)), -1, keepdims=True) | jnp.any(target < 0, -1, keepdims=True)
    return jnp.where(gone, OFF_GRID, new)


def target_miss_prob(target: jax.Array, pos: jax.Array, params: EnvParams) -> jax.Array:
    """Chance every UAV misses a target at `target` [2]: prod_u (1 - p 1[target in D_u])."""
    inside = jnp.all(jnp.abs(pos - target[None, :]) <= params.sensor_radius, axis=-1)
    inside = inside & jnp.all(target >= 0)
    return jnp.prod(jnp.where(inside, 1.0 - params.p_detect, 1.0))


def targets_miss_prob(targets: jax.Array, pos: jax.Array, params: EnvParams) -> jax.Array:
    """`target_miss_prob` of many targets [W, 2] at once: [W]. The UAV loop is written out and the
    Chebyshev test done on rows and columns apart, so XLA runs it as one elementwise pass."""
    r = params.sensor_radius
    on = targets[:, 0] >= 0
    miss = jnp.ones(targets.shape[:1], jnp.float32)
    for u in range(pos.shape[0]):
        inside = on & (jnp.abs(targets[:, 0] - pos[u, 0]) <= r) & (jnp.abs(targets[:, 1] - pos[u, 1]) <= r)
        miss = miss * jnp.where(inside, 1.0 - params.p_detect, 1.0)
    return miss

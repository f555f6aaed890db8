"""The search model of docs/model.md as the model states it: target motion M, UAV motion, the scan
update B, in plain jnp.

Every function works on one environment; batching is `jax.vmap`'s job. Grid shapes are static.
A smaller env padded into them (EnvParams' size leaves) keeps its target, belief and UAV moves in
the valid area, rows and columns from 0, with the border rules at that area's border; a masked
UAV is parked, scans nothing and breaks no separation (docs/model.md). Unpadded, none of it is
traced.
The env runs the belief update (M then B) in a fused form that XLA:CPU runs faster
(env/kernels.py); tests/test_kernels.py holds the two equal.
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


# --------------------------------------------------------------------------- padding and masks
def valid_area(params: EnvParams) -> jax.Array | None:
    """int32 [2]: (valid_height, valid_width), the static size where one is unset; None when the
    env is not padded (both unset), which the callers tell apart at trace time."""
    if params.valid_height is None and params.valid_width is None:
        return None
    vh = params.height if params.valid_height is None else params.valid_height
    vw = params.width if params.valid_width is None else params.valid_width
    return jnp.stack([jnp.asarray(vh, jnp.int32), jnp.asarray(vw, jnp.int32)])


def area_mask(params: EnvParams) -> jax.Array:
    """bool [H, W]: the cells of the valid area (every cell when the env is not padded)."""
    area = valid_area(params)
    if area is None:
        return jnp.ones((params.height, params.width), bool)
    return (jnp.arange(params.height)[:, None] < area[0]) & (jnp.arange(params.width)[None, :] < area[1])


def active_mask(params: EnvParams) -> jax.Array:
    """bool [U]: the UAVs that fly (every one unless params.active masks some out)."""
    if params.active is None:
        return jnp.ones((params.num_uavs,), bool)
    return jnp.asarray(params.active).reshape(params.num_uavs).astype(bool)


def episode_length(params: EnvParams):
    """T: params.horizon where a shorter episode is padded into max_steps, else max_steps (an int)."""
    return params.max_steps if params.horizon is None else jnp.asarray(params.horizon, jnp.int32)


# --------------------------------------------------------------------------- target motion M
def neighbour_count(height: int, width: int) -> np.ndarray:
    """In-grid cells of each cell's 3x3 neighbourhood (itself included): 4, 6 or 9."""

    def in_grid(n):  # cells of i-1, i, i+1 inside 0..n-1
        i = np.arange(n)
        return np.minimum(i + 1, n - 1) - np.maximum(i - 1, 0) + 1

    return np.outer(in_grid(height), in_grid(width)).astype(np.float32)


def area_neighbour_count(shape: tuple[int, int], area: jax.Array) -> jax.Array:
    """`neighbour_count` of the valid area [2] (traced) inside a static grid `shape`: the in-area
    cells of each in-area cell's 3x3 neighbourhood; 1 outside the area, where the map is 0."""

    def in_area(n, v):
        i = jnp.arange(n)
        return jnp.where(i < v, jnp.minimum(i + 1, v - 1) - jnp.maximum(i - 1, 0) + 1, 1)

    return (in_area(shape[0], area[0])[:, None] * in_area(shape[1], area[1])[None, :]).astype(jnp.float32)


def box_sum(x: jax.Array) -> jax.Array:
    """The zero-padded 3x3 box sum of a map (its convolution with a 3x3 kernel of ones): each cell
    gets the sum of its 3x3 neighbourhood, written as the sum of the kernel's 9 taps. Not lax.conv:
    XLA:CPU crashes on a conv fused into the vmapped step (docs/performance.md)."""
    h, w = x.shape
    padded = jnp.pad(x, 1)
    return sum(padded[i : i + h, j : j + w] for i in range(3) for j in range(3))


def diffuse(tpm: jax.Array, boundary: str, area: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """One step of the target's random walk applied to the map: returns (tpm', mass that left).

    reflect: each cell's mass is split equally among its in-grid neighbours (mass conserved).
    absorb:  the literal zero-padded 3x3 mean filter; the mass walking off the grid is returned.
    With a valid area (`valid_area(params)`; the map 0 outside it) "the grid" is that area: what the
    box sum spills past its border is cut off.
    """
    if area is None:
        n = jnp.asarray(neighbour_count(*tpm.shape))
        cut = lambda x: x  # noqa: E731
    else:
        n = area_neighbour_count(tpm.shape, area)
        inside = (jnp.arange(tpm.shape[0])[:, None] < area[0]) & (jnp.arange(tpm.shape[1])[None, :] < area[1])
        cut = lambda x: jnp.where(inside, x, 0.0)  # noqa: E731
    if boundary == "reflect":
        return cut(box_sum(tpm * (1.0 / n))), jnp.zeros((), tpm.dtype)
    if boundary == "absorb":  # (9 - n) / 9 of a cell leaves
        return cut(box_sum(tpm) * (1.0 / 9.0)), jnp.sum(tpm * ((9.0 - n) / 9.0))
    raise ValueError(f"EnvParams.boundary: unknown mode {boundary!r}")


# --------------------------------------------------------------------------- UAV motion
def turn(heading: jax.Array, actions: jax.Array, turn_steps: int) -> jax.Array:
    """Action 0 turns left (+turn_steps), 1 keeps the heading, 2 turns right (-turn_steps)."""
    return jnp.mod(heading + turn_steps * (1 - actions), 8)


def heading_delta(heading: jax.Array) -> jax.Array:
    """[..., 2] (d_row, d_col) of headings 0..7: HEADING_DELTAS[heading]."""
    return jnp.asarray(HEADING_DELTAS)[heading]


def _limits(params: EnvParams) -> jax.Array:
    """int32 [2]: the last row and column of the grid (of the valid area, padded)."""
    area = valid_area(params)
    return jnp.array([params.height - 1, params.width - 1], jnp.int32) if area is None else area - 1


def move(pos: jax.Array, heading: jax.Array, actions: jax.Array, params: EnvParams):
    """Turn, then move one cell along the new heading, clipped to the grid. pos [U, 2], heading [U].
    A masked UAV stays parked where it is, whatever its action."""
    new_heading = turn(heading, actions, params.turn_steps)
    new_pos = jnp.clip(pos + heading_delta(new_heading), 0, _limits(params))
    if params.active is None:
        return new_pos, new_heading
    on = active_mask(params)
    return jnp.where(on[:, None], new_pos, pos), jnp.where(on, new_heading, heading)


def available_actions(pos: jax.Array, heading: jax.Array, params: EnvParams) -> jax.Array:
    """bool [U, 3]: actions whose move stays on the grid. A UAV with none (facing out of a
    corner) gets all three, since the clipped move is then the only thing that can happen; so does
    a masked UAV, whose action does nothing."""
    cand = turn(heading[:, None], jnp.arange(NUM_ACTIONS)[None, :], params.turn_steps)  # [U, 3]
    dest = pos[:, None, :] + heading_delta(cand)  # [U, 3, 2]
    ok = jnp.all((dest >= 0) & (dest <= _limits(params)), axis=-1)
    if params.active is not None:
        ok = ok & active_mask(params)[:, None]
    return ok | ~jnp.any(ok, axis=-1, keepdims=True)


def separation_violations(pos: jax.Array, min_separation: int, active: jax.Array | None = None) -> jax.Array:
    """Number of UAV pairs closer than min_separation (Chebyshev); with `active` [U], of pairs of
    active UAVs only (`active_mask(params)`; a masked UAV breaks nothing)."""
    u = pos.shape[0]
    dist = jnp.max(jnp.abs(pos[:, None, :] - pos[None, :, :]), axis=-1)  # [U, U]
    pairs = np.triu(np.ones((u, u), bool), 1)
    if active is not None:
        pairs = pairs & active[:, None] & active[None, :]
    return jnp.sum((dist < min_separation) & pairs).astype(jnp.int32)


def _fleet(params: EnvParams) -> jax.Array | None:
    """The active mask where some UAV may be masked out, else None (nothing traced)."""
    return None if params.active is None else active_mask(params)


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
    fleet = _fleet(params)
    breaches = jax.vmap(lambda p: separation_violations(p, params.min_separation, fleet))(cells)
    return joint, cells, headings, avail, breaches


def shield(pos: jax.Array, heading: jax.Array, actions: jax.Array, params: EnvParams):
    """The separation shield: -> (the joint action flown [U], shielded [], the proposal's breaches []).

    A proposal whose move leaves some pair closer than min_separation is replaced by the nearest
    safe joint action: the fewest UAVs changed, each changed UAV taking one of its available actions
    (the shield never steers a UAV into the border clip); ties go to the first in `joint_actions`
    order. With no such action the proposal is flown (and penalised as under "penalty"). All 3^U
    joint actions are tried at once: 27 for the paper's 3 UAVs, cheap beside the scan update.
    separation "shield-ahead" ranks the safe joint actions first by whether they lead into a dead
    end (`can_escape`), then by whether a changed UAV takes the border clip (its last resort, not
    forbidden), then as above; so it also replaces a safe proposal that leads into a dead end.
    A masked UAV breaks nothing, so changing its action never helps and it keeps its proposal: the
    active UAVs' actions and `shielded` do not depend on what it was given."""
    cand, _, _, avail, breaches = joint_moves(pos, heading, params)
    n, u = cand.shape
    proposed_breaches = separation_violations(move(pos, heading, actions, params)[0], params.min_separation,
                                              _fleet(params))
    safe = breaches == 0
    changed = cand != actions[None, :]
    allowed = jnp.all(~changed | avail, -1)
    if params.separation == "shield-ahead":
        rank, eligible = 2 * ~can_escape(pos, heading, params) + ~allowed, safe  # rank 0 best .. 3 worst
    else:
        rank, eligible = jnp.zeros(n, jnp.int32), safe & allowed
    cost = (rank * (u + 1) + jnp.sum(changed, -1)) * n + jnp.arange(n)  # then fewest changed, then the fixed order
    best = jnp.argmin(jnp.where(eligible, cost, 4 * (u + 1) * n))
    flown = jnp.where(jnp.any(eligible), cand[best], actions)
    return flown, jnp.any(flown != actions), proposed_breaches


def can_escape(pos: jax.Array, heading: jax.Array, params: EnvParams) -> jax.Array:
    """bool [3^U], in `joint_actions` order: whether the state each joint action leads to has a joint
    action that keeps every pair apart, the border clip allowed (a state without one is a dead end).
    A UAV's moves do not depend on the others', so each UAV's 3 x 3 two-step cells are made once and
    each pair is checked over its 81 combinations, not 3^U x 3^U joint states."""
    u = params.num_uavs
    acts = jnp.arange(NUM_ACTIONS, dtype=jnp.int32)

    def each_move(p, h):  # -> every UAV's 3 moves: cells [U, 3, 2], headings [U, 3]
        return jax.vmap(lambda a: move(p, h, jnp.full((u,), a), params), out_axes=1)(acts)

    cells, headings = each_move(pos, heading)
    two_step = jax.vmap(lambda c, h: each_move(c, h)[0], in_axes=1, out_axes=1)(cells, headings)  # [U, a, b, 2]
    fleet = _fleet(params)
    ok = jnp.ones((NUM_ACTIONS,) * (2 * u), bool)  # axes (a_0, b_0, a_1, b_1, ...)
    for i in range(u):
        for j in range(i + 1, u):
            dist = jnp.max(jnp.abs(two_step[i][:, :, None, None] - two_step[j][None, None]), -1)
            pair_ok = dist >= params.min_separation  # [a_i, b_i, a_j, b_j]
            if fleet is not None:
                pair_ok = pair_ok | ~(fleet[i] & fleet[j])
            shape = [1] * (2 * u)
            shape[2 * i] = shape[2 * i + 1] = shape[2 * j] = shape[2 * j + 1] = NUM_ACTIONS
            ok = ok & pair_ok.reshape(shape)
    return jnp.any(ok, axis=tuple(range(1, 2 * u, 2))).reshape(-1)


def shields(params: EnvParams) -> bool:
    """Whether the env replaces joint actions (either shield rule) rather than only charging breaches."""
    return params.separation != "penalty"


# --------------------------------------------------------------------------- scan update B
def footprint_masks(pos: jax.Array, params: EnvParams) -> jax.Array:
    """float [U, H, W]: D_u, 1 on each UAV's square footprint of Chebyshev radius sensor_radius; 0
    for a masked UAV, which scans nothing. (On a padded grid D_u may reach past the valid area,
    where the map is 0.)"""
    r = params.sensor_radius
    rows = jnp.abs(jnp.arange(params.height)[None, :] - pos[:, 0:1]) <= r  # [U, H]
    cols = jnp.abs(jnp.arange(params.width)[None, :] - pos[:, 1:2]) <= r  # [U, W]
    if params.active is not None:
        rows = rows & active_mask(params)[:, None]
    return (rows[:, :, None] & cols[:, None, :]).astype(jnp.float32)


def miss_likelihood(pos: jax.Array, params: EnvParams) -> jax.Array:
    """L(c) = prod_u (1 - p D_u(c)): the chance every UAV misses a target sitting in c."""
    return jnp.prod(1.0 - params.p_detect * footprint_masks(pos, params), axis=0)


def scan_update(tpm: jax.Array, off_mass: jax.Array, pos: jax.Array, params: EnvParams):
    """Bayes update B for a no-detection step, UAVs in index order: -> (tpm', off_mass', up [U]).

    `off_mass` is the probability that the target has walked off the grid (absorb borders; 0 under
    reflect); exact mode keeps it in the normalisation. up_u is the chance UAV u sees the target,
    given that UAVs 0..u-1 did not.
    """
    p = jnp.asarray(params.p_detect, tpm.dtype)
    seen = footprint_masks(pos, params)  # D_u [U, H, W]
    if params.bayes == "exact":
        miss = 1.0 - p * seen  # each UAV's miss likelihood
        # before_u = prod_{v < u} (1 - p D_v): the likelihood of the UAVs scanning before u
        before = jnp.cumprod(jnp.concatenate([jnp.ones_like(miss[:1]), miss[:-1]]), axis=0)
        like = miss_likelihood(pos, params)  # L = prod_u (1 - p D_u)
        mass_before = jnp.sum(tpm * before, axis=(1, 2)) + off_mass  # [U] mass left when u scans
        found = p * jnp.sum(tpm * before * seen, axis=(1, 2))  # [U] what u's scan takes from it
        z = jnp.sum(tpm * like) + off_mass  # Z: normalise by the actual sum, never by 1 - up
        # With p = 1 a footprint can hold all the mass: detection is certain and the no-detection
        # posterior undefined, so up = 1 and the map stays unscanned. "All" is up to cancellation.
        up = jnp.where(mass_before > 0, found / jnp.where(mass_before > 0, mass_before, 1.0), 1.0)
        ok = z > 1e-6 * (jnp.sum(tpm) + off_mass)
        safe = jnp.where(ok, z, 1.0)
        return jnp.where(ok, tpm * like / safe, tpm), jnp.where(ok, off_mass / safe, off_mass), up
    if params.bayes == "paper":
        # The per-cell formula as printed (paper Eq. 2), applied once per scanning UAV, no
        # renormalisation: an approximation whose error the experiments measure.
        q = 1.0 - p
        up = []
        for d_u in seen:
            up.append(p * jnp.sum(tpm * d_u))
            denom = q * tpm + p * (1.0 - tpm)  # 0 only when p = 1 and tpm = 1
            tpm = jnp.where(d_u > 0, tpm * q / jnp.where(denom > 0, denom, 1.0), tpm)
        return tpm, off_mass, jnp.stack(up)
    raise ValueError(f"EnvParams.bayes: unknown mode {params.bayes!r}")


def diffuse_and_scan(tpm: jax.Array, off_mass: jax.Array, pos: jax.Array, params: EnvParams):
    """One step of the belief: M, then B. -> (tpm', off_mass', up [U])."""
    tpm, left = diffuse(tpm, params.boundary, valid_area(params))
    return scan_update(tpm, off_mass + left, pos, params)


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
    if params.active is not None:
        inside = inside & active_mask(params)
    return jnp.prod(jnp.where(inside, 1.0 - params.p_detect, 1.0))


def targets_miss_prob(targets: jax.Array, pos: jax.Array, params: EnvParams) -> jax.Array:
    """`target_miss_prob` of many targets [W, 2] at once: [W]. The UAV loop is written out and the
    Chebyshev test done on rows and columns apart, so XLA runs it as one elementwise pass."""
    r = params.sensor_radius
    on = targets[:, 0] >= 0
    fleet = _fleet(params)
    miss = jnp.ones(targets.shape[:1], jnp.float32)
    for u in range(pos.shape[0]):
        inside = on & (jnp.abs(targets[:, 0] - pos[u, 0]) <= r) & (jnp.abs(targets[:, 1] - pos[u, 1]) <= r)
        if fleet is not None:
            inside = inside & fleet[u]
        miss = miss * jnp.where(inside, 1.0 - params.p_detect, 1.0)
    return miss

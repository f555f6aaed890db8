"""Classic closed-loop search policies with one interface:

    policy(key, state: EnvState, params: EnvParams) -> actions int32 [U]

pure, jittable and vmappable (over keys, states and scenario leaves of params), built by
`get_policy(name, params, **kw)`. Every policy only ever returns actions that
`available_actions(state, params)` allows.

- `random`: uniform over each UAV's available actions.
- `lawnmower`: a boustrophedon sweep of row lanes, decided from (pos, heading) alone (no memory;
  the rule is below, see `lawnmower_desired_heading`).
- `greedy`: receding-horizon, one UAV at a time in index order, exhaustive over the 3^k next-k-step
  sequences (k = 3 by default), executing the first action of the best one.

`run_policy(policy, params, key)` plays a policy from reset for max_steps steps and returns the
executed plan with `rollout(params, plan)`, so any policy's plan is re-scored exactly like a GA plan.

Lawnmower rule
--------------
Rows are cut into bands of `footprint` rows (2r+1); a lane is a band's centre row, lanes r, r+F,
r+2F, ... up to the top row (a final partial band gets no lane of its own unless it is >= 3 rows
from the previous lane, the least a 45-degree U-turn can climb). The lanes are split into U
contiguous strips, one per UAV, bottom to top; UAVs are ranked by row - col of their start cell
(ties: index) and the lowest rank gets the lowest strip, so the UAV that starts furthest right climbs
least and nobody crosses a lower UAV's lane early on. Within its strip a UAV's lane l (strip-local)
is swept east for even l, west for odd l. From (row, col, heading) the UAV derives a desired heading:

  below its first lane      : north; on the row just below it, the diagonal up toward the lane's
                              direction (NE for an east lane), which lands it on the lane.
  on lane l                 : the lane's direction; near the end border (col >= W-2 going east,
                              col <= 1 going west): north, or south on the strip's last lane.
  between lanes l and l+1   : north; on the row just below lane l+1, the diagonal up toward its
                              direction. With 45-degree turns this is the U-turn E, NE, N.., NW, W,
                              climbing exactly one lane spacing (3 rows for a 3x3 footprint).
  heading south (returning) : the last lane's end turns south; a southbound UAV keeps south through
                              lanes and gaps down to lane l* (the lowest lane swept opposite to the
                              last one, so it starts away from the border it came down), whose row
                              above it takes the diagonal down onto it; then the sweep starts over.
  above its last lane       : south.

The action is the one whose new heading is angularly closest to the desired heading, among the
available actions (ties: lowest action index). The geometry is designed for 45-degree turns
(turn_steps = 1) and lanes >= 3 rows apart (sensor_radius >= 1); otherwise it is best effort,
still never leaving the grid. After the first pass the cycle repeats lanes l*..last, so a strip
with an odd number of lanes >= 3 re-sweeps its first lane only on the first pass.

Greedy rule
-----------
UAV u, after UAVs 0..u-1 have fixed their best k-step sequences, scores each of its 3^k sequences
by the probability mass it would scan: starting from the current TPM, per step diffuse, apply the
earlier UAVs' miss likelihood at that step, add p * sum(map * footprint_u), then apply u's own miss
likelihood (the unnormalised map, so the score is P(u detects within k steps and no earlier UAV did)).
Lexicographic preferences by weights: a first move that breaks separation with an earlier UAV's
next cell costs 100 (taken only when every sequence does), each later predicted conflict 1 (more
than any scan gain, which is <= 1), and a tie-break of 1e-3 * expected Chebyshev distance from the
sequence's end cell to the remaining mass, normalised by the grid size, so a UAV far from the mass
heads toward it instead of circling. Unavailable first actions are excluded.
"""

from __future__ import annotations

import functools
import itertools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..env import NUM_ACTIONS, EnvParams, EnvState, available_actions, reset, rollout, step_state
from ..env import dynamics as dyn

Policy = Callable[[jax.Array, EnvState, EnvParams], jax.Array]

E, NE, N, NW, W, SW, S, SE = range(8)
_BIG = 1e4


# --------------------------------------------------------------------------- helpers
def _heading_after(heading: jax.Array, params: EnvParams) -> jax.Array:
    """[U, 3] heading after each action."""
    acts = jnp.arange(NUM_ACTIONS, dtype=jnp.int32)
    return dyn.turn(heading[:, None], acts[None, :], params.turn_steps)


def _angle_dist(a: jax.Array, b: jax.Array) -> jax.Array:
    d = jnp.mod(a - b, 8)
    return jnp.minimum(d, 8 - d)


def steer(desired: jax.Array, state: EnvState, params: EnvParams) -> jax.Array:
    """Available action whose new heading is closest to `desired` [U] (ties: lowest index)."""
    cost = _angle_dist(_heading_after(state.heading, params), desired[:, None]).astype(jnp.float32)
    cost = jnp.where(available_actions(state, params), cost, _BIG + cost)
    return jnp.argmin(cost, axis=-1).astype(jnp.int32)


# --------------------------------------------------------------------------- random
def make_random(params: EnvParams) -> Policy:
    def policy(key, state, params):
        logits = jnp.where(available_actions(state, params), 0.0, -jnp.inf)
        return jax.random.categorical(key, logits, axis=-1).astype(jnp.int32)

    return policy


# --------------------------------------------------------------------------- lawnmower
def lawnmower_lanes(params: EnvParams) -> np.ndarray:
    """Lane rows (band centres), bottom to top; see the module docstring."""
    r, f, h = params.sensor_radius, params.footprint, params.height
    lanes = list(range(r, h, f))
    if lanes and lanes[-1] + r < h - 1 and (h - 1 - r) - lanes[-1] >= 3:
        lanes.append(h - 1 - r)
    return np.asarray(lanes or [h // 2], np.int32)


def lawnmower_strips(params: EnvParams) -> tuple[np.ndarray, np.ndarray]:
    """Per strip rank k: (first lane index, number of lanes) into lawnmower_lanes; contiguous,
    as even as possible, every strip at least one lane (shared if there are fewer lanes than UAVs)."""
    n, u = len(lawnmower_lanes(params)), params.num_uavs
    lo = np.array([(k * n) // u for k in range(u)])
    hi = np.array([((k + 1) * n) // u for k in range(u)])
    lo = np.minimum(lo, n - 1)
    return lo.astype(np.int32), np.maximum(hi - lo, 1).astype(np.int32)


def _strip_rank(params: EnvParams) -> jax.Array:
    """[U] strip rank of each UAV: by row - col of its start cell, ties by index."""
    starts = jnp.asarray(params.uav_starts, jnp.int32).reshape(params.num_uavs, 2)
    key = (starts[:, 0] - starts[:, 1]) * params.num_uavs + jnp.arange(params.num_uavs)
    return jnp.argsort(jnp.argsort(key)).astype(jnp.int32)


def lawnmower_desired_heading(state: EnvState, params: EnvParams) -> jax.Array:
    """[U] desired heading of each UAV under the lawnmower rule."""
    lanes_all = jnp.asarray(lawnmower_lanes(params))
    n_all = lanes_all.shape[0]
    lo_np, cnt_np = lawnmower_strips(params)
    rank = _strip_rank(params)
    lo, cnt = jnp.asarray(lo_np)[rank], jnp.asarray(cnt_np)[rank]  # [U]

    def one(pos, heading, lo, cnt):
        j = jnp.arange(n_all)
        mine = (j >= lo) & (j < lo + cnt)  # this UAV's lanes
        row, col = pos[0], pos[1]
        first = lanes_all[lo]
        last_i = cnt - 1
        last = lanes_all[lo + last_i]
        # strip-local index of the lane at or below `row` (-1 below the first)
        li = jnp.sum(mine & (lanes_all <= row)) - 1
        li_c = jnp.clip(li, 0, last_i)
        y_l = lanes_all[lo + li_c]
        y_next = lanes_all[jnp.minimum(lo + li_c + 1, n_all - 1)]
        east = lambda i: (i % 2) == 0  # noqa: E731
        diag_up = lambda i: jnp.where(east(i), NE, NW)  # noqa: E731
        diag_down = lambda i: jnp.where(east(i), SE, SW)  # noqa: E731
        along = lambda i: jnp.where(east(i), E, W)  # noqa: E731
        near_end = jnp.where(east(li_c), col >= params.width - 2, col <= 1)
        south = (heading >= SW) & (heading <= SE)
        # l*: the lowest lane swept opposite to the last lane (0 if the strip has one lane)
        l_star = jnp.where(cnt == 1, 0, jnp.where(east(last_i), 1, 0))
        y_star = lanes_all[lo + l_star]

        below = jnp.where(row == first - 1, diag_up(0), N)
        on_lane_sweep = jnp.where(near_end, jnp.where(li_c == last_i, S, N), along(li_c))
        on_lane = jnp.where(south & (li_c > l_star), S, on_lane_sweep)
        gap_up = jnp.where(row == y_next - 1, diag_up(li_c + 1), N)
        gap_down = jnp.where(row == y_star + 1, diag_down(l_star), S)
        gap = jnp.where(south & (li_c >= l_star), gap_down, gap_up)
        desired = jnp.where(
            row < first, below, jnp.where(row > last, S, jnp.where(row == y_l, on_lane, gap))
        )
        return desired.astype(jnp.int32)

    return jax.vmap(one)(state.pos, state.heading, lo, cnt)


def make_lawnmower(params: EnvParams) -> Policy:
    def policy(key, state, params):
        return steer(lawnmower_desired_heading(state, params), state, params)

    return policy


# --------------------------------------------------------------------------- greedy
def _sequences(k: int) -> np.ndarray:
    return np.array(list(itertools.product(range(NUM_ACTIONS), repeat=k)), np.int32).reshape(-1, k)


def _seq_positions(pos, heading, seqs, params):
    """pos [2], heading [], seqs [S, k] -> positions [S, k, 2] after each step."""

    def one(seq):
        def body(carry, a):
            p, h = carry
            p2, h2 = dyn.move(p[None], h[None], a[None], params)
            return (p2[0], h2[0]), p2[0]

        _, out = jax.lax.scan(body, (pos, heading), seq)
        return out

    return jax.vmap(one)(seqs)


def make_greedy(params: EnvParams, k: int = 3) -> Policy:
    if not isinstance(k, int) or k < 1:
        raise ValueError(f"greedy: horizon k must be a positive int, got {k!r}")
    seqs = jnp.asarray(_sequences(k))  # [S, k]
    h, w = params.height, params.width
    rows = jnp.arange(h)[:, None]
    cols = jnp.arange(w)[None, :]

    def policy(key, state, params):
        p = jnp.asarray(params.p_detect, jnp.float32)
        avail = available_actions(state, params)  # [U, 3]
        u_n = params.num_uavs
        # planned positions of already-placed UAVs per step [U, k, 2] and their miss likelihood
        planned = jnp.full((u_n, k, 2), -10 * (h + w), jnp.int32)
        like = jnp.ones((k, h, w), jnp.float32)  # prod over placed UAVs of (1 - p m) per step
        acts = []
        for u in range(u_n):
            pos_s = _seq_positions(state.pos[u], state.heading[u], seqs, params)  # [S, k, 2]
            masks = jax.vmap(lambda ps: dyn.footprint_masks(ps, params))(pos_s)  # [S, k, H, W]

            def scan_one(m_seq):
                def body(m, xs):
                    m_u, l_prev = xs
                    m = dyn.diffuse(m, params.boundary)[0] * l_prev
                    gain = p * jnp.sum(m * m_u)
                    return m * (1.0 - p * m_u), gain

                m_end, gains = jax.lax.scan(body, state.tpm, (m_seq, like))
                return m_end, jnp.sum(gains)

            m_end, gain = jax.vmap(scan_one)(masks)  # [S, H, W], [S]
            end = pos_s[:, -1]  # [S, 2]
            dist = jnp.maximum(jnp.abs(rows[None] - end[:, 0, None, None]), jnp.abs(cols[None] - end[:, 1, None, None]))
            exp_dist = jnp.sum(m_end * dist, axis=(1, 2)) / max(h, w)
            if u > 0 and params.min_separation > 0:
                d = jnp.max(jnp.abs(pos_s[:, None, :, :] - planned[None, :u]), axis=-1)  # [S, u, k]
                close = jnp.sum(d < params.min_separation, axis=1)  # [S, k]
                sep_cost = 100.0 * close[:, 0] + 1.0 * jnp.sum(close[:, 1:], axis=-1)
            else:
                sep_cost = 0.0
            score = gain - 1e-3 * exp_dist - sep_cost
            score = jnp.where(avail[u][seqs[:, 0]], score, score - _BIG)
            best = jnp.argmax(score)
            acts.append(seqs[best, 0])
            planned = planned.at[u].set(pos_s[best])
            like = like * (1.0 - p * masks[best])
        return jnp.stack(acts).astype(jnp.int32)

    return policy


# --------------------------------------------------------------------------- registry
POLICIES = {
    "random": make_random,
    "lawnmower": make_lawnmower,
    "greedy": make_greedy,
}


def get_policy(name: str, params: EnvParams, **kw) -> Policy:
    """Build a policy by name ('random', 'lawnmower', 'greedy'); `kw` goes to its builder
    (greedy: k=3)."""
    try:
        builder = POLICIES[name]
    except KeyError:
        raise ValueError(f"unknown policy {name!r}; choose one of {sorted(POLICIES)}") from None
    try:
        return builder(params, **kw)
    except TypeError as e:
        raise ValueError(f"policy {name!r}: {e}") from None


@functools.partial(jax.jit, static_argnums=0)
def _play(policy: Policy, params: EnvParams, key: jax.Array):
    k_reset, k_run = jax.random.split(key)
    _, state = reset(k_reset, params)

    def body(state, k):
        k_act, k_step = jax.random.split(k)
        a = policy(k_act, state, params)
        state, _, _, _, info = step_state(k_step, state, a, params)
        return state, (info["actions"], info["shielded"])  # the actions flown: the shield's where it acted

    _, (actions, shielded) = jax.lax.scan(body, state, jax.random.split(k_run, params.max_steps))
    # the re-scored flown plan needs no shield; say where the play had one
    return actions, rollout(params, actions).replace(shielded=shielded)


def run_policy(policy: Policy, params: EnvParams, key: jax.Array):
    """Play `policy` from reset for params.max_steps steps -> (actions [T, U], Trajectory).
    The actions are those flown (after the separation shield, where params.separation is "shield").

    The trajectory is `rollout(params, actions)`, the executed plan re-scored (the OC reward is
    deterministic given the actions), with `shielded` the steps where the shield replaced the
    policy's joint action. Jitted per policy object; vmappable over keys via
    `jax.vmap(lambda k: run_policy(policy, params, k))`.
    """
    return _play(policy, params, key)

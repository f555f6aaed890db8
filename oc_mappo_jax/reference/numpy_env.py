"""A plain NumPy reference of docs/model.md: loops over cells and UAVs, float64, obviously correct.

Conventions (docs/model.md):
- arrays are [row, col], row 0 at the bottom;
- heading k in 0..7 means k * 45 degrees, 0 = east, counter-clockwise; it moves by
  (d_row, d_col) = (round(sin(k * 45deg)), round(cos(k * 45deg)));
- action 0 = left (k += turn_steps), 1 = straight, 2 = right (k -= turn_steps), mod 8;
- one step: move every UAV (clipped to the grid), diffuse the TPM, then scan-update it for each UAV
  in index order.

`np_*` functions handle one scenario; batch.py steps B of them at once with array ops, for the
benchmarks.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

LOG_GUARD = 1e-6  # up is clipped to [0, 1 - LOG_GUARD] inside the log of the reward
# ... as the float32 env sees it: 1 - 1e-6 rounds to 0.999998987 in float32, and ln(1 - up) at the
# guard differs by 0.013 between the two roundings. In `paper` mode up can exceed 1 (the printed
# update inflates small probabilities when p < 0.5), so the guard is really reached there.
UP_MAX = float(np.float32(1.0 - LOG_GUARD))

# (d_row, d_col) for heading k, straight from the definition.
HEADING_DELTAS = np.array(
    [(round(math.sin(math.radians(45 * k))), round(math.cos(math.radians(45 * k)))) for k in range(8)],
    dtype=np.int64,
)


# ------------------------------------------------------------------------------------------------
# scenario fields as plain Python / NumPy values
# ------------------------------------------------------------------------------------------------
def _scenario(params):
    """The scenario leaves of one (unbatched) EnvParams as plain Python values."""
    u = params.num_uavs
    return dict(
        p=float(np.asarray(params.p_detect)),
        penalty=float(np.asarray(params.separation_penalty)),
        scale=float(np.asarray(params.reward_scale)),
        sigma=float(np.asarray(params.init_sigma)),
        target=tuple(int(x) for x in np.asarray(params.target_start).reshape(2)),
        tsl=int(np.asarray(params.time_since_lost)),
        starts=np.asarray(params.uav_starts, dtype=np.int64).reshape(u, 2).copy(),
        headings=np.asarray(params.uav_headings, dtype=np.int64).reshape(u).copy(),
    )


def _neighbours(r, c, h, w):
    """The in-grid cells of the 3x3 neighbourhood of (r, c), itself included."""
    return [
        (r + dr, c + dc)
        for dr in (-1, 0, 1)
        for dc in (-1, 0, 1)
        if 0 <= r + dr < h and 0 <= c + dc < w
    ]


# ------------------------------------------------------------------------------------------------
# target motion M
# ------------------------------------------------------------------------------------------------
def np_diffuse(tpm: np.ndarray, boundary: str) -> tuple[np.ndarray, float]:
    """One step of the target's random walk. -> (new tpm, mass that left the grid).

    reflect: each cell splits its mass equally among its in-grid 3x3 neighbours (itself included).
    absorb: each cell sends 1/9 of its mass to each of the 9 cells of its 3x3 neighbourhood; what
    lands off the grid is lost (the zero-padded 3x3 mean filter).
    """
    if boundary not in ("reflect", "absorb"):
        raise ValueError(f"boundary: unknown mode {boundary!r}")
    h, w = tpm.shape
    out = np.zeros((h, w), dtype=np.float64)
    for r in range(h):
        for c in range(w):
            m = float(tpm[r, c])
            nb = _neighbours(r, c, h, w)
            share = m / len(nb) if boundary == "reflect" else m / 9.0
            for rr, cc in nb:
                out[rr, cc] += share
    lost = float(np.sum(tpm, dtype=np.float64) - out.sum()) if boundary == "absorb" else 0.0
    return out, lost


def np_initial_tpm(params) -> tuple[np.ndarray, float]:
    """-> (tpm [H, W] float64, off_mass): one-hot (or Gaussian blob) at target_start, diffused
    time_since_lost times. No scan at reset."""
    s = _scenario(params)
    h, w = params.height, params.width
    r0, c0 = s["target"]
    if params.tpm_init == "onehot":
        tpm = np.zeros((h, w), dtype=np.float64)
        tpm[r0, c0] = 1.0
    elif params.tpm_init == "gaussian":
        tpm = np.zeros((h, w), dtype=np.float64)
        for r in range(h):
            for c in range(w):
                d2 = (r - r0) ** 2 + (c - c0) ** 2
                tpm[r, c] = math.exp(-d2 / (2.0 * s["sigma"] ** 2))
        tpm /= tpm.sum()
    else:
        raise ValueError(f"tpm_init: unknown mode {params.tpm_init!r}")
    off = 0.0
    for _ in range(s["tsl"]):
        tpm, lost = np_diffuse(tpm, params.boundary)
        off += lost
    return tpm, off


# ------------------------------------------------------------------------------------------------
# UAVs
# ------------------------------------------------------------------------------------------------
def _turn(k: int, action: int, turn_steps: int) -> int:
    if action == 0:
        return (k + turn_steps) % 8
    if action == 1:
        return k
    if action == 2:
        return (k - turn_steps) % 8
    raise ValueError(f"action must be 0, 1 or 2, got {action}")


def np_move(pos, heading, actions, params):
    """Turn each UAV by its action, then move it one cell along the new heading, clipped to the
    grid. -> (pos [U, 2], heading [U])."""
    new_pos = np.array(pos, dtype=np.int64).copy()
    new_heading = np.array(heading, dtype=np.int64).copy()
    for u in range(params.num_uavs):
        k = _turn(int(heading[u]), int(actions[u]), params.turn_steps)
        dr, dc = HEADING_DELTAS[k]
        new_heading[u] = k
        new_pos[u, 0] = min(max(int(pos[u, 0]) + dr, 0), params.height - 1)
        new_pos[u, 1] = min(max(int(pos[u, 1]) + dc, 0), params.width - 1)
    return new_pos, new_heading


def np_available_actions(pos, heading, params) -> np.ndarray:
    """bool [U, 3]: the actions whose move keeps the UAV on the grid; all three if none does."""
    avail = np.zeros((params.num_uavs, 3), dtype=bool)
    for u in range(params.num_uavs):
        for a in range(3):
            k = _turn(int(heading[u]), a, params.turn_steps)
            r = int(pos[u, 0]) + HEADING_DELTAS[k][0]
            c = int(pos[u, 1]) + HEADING_DELTAS[k][1]
            avail[u, a] = 0 <= r < params.height and 0 <= c < params.width
        if not avail[u].any():
            avail[u, :] = True
    return avail


def np_separation_violations(pos, min_separation: int) -> int:
    """Number of UAV pairs closer than min_separation (Chebyshev distance)."""
    n = 0
    for i in range(len(pos)):
        for j in range(i + 1, len(pos)):
            d = max(abs(int(pos[i, 0]) - int(pos[j, 0])), abs(int(pos[i, 1]) - int(pos[j, 1])))
            n += d < min_separation
    return n


def np_shield(pos, heading, actions, params):
    """The separation shield, by search: -> (actions flown, shielded). A proposal that leaves no
    pair closer than min_separation is flown; otherwise the flown action is, of all joint actions
    that leave none and change only UAVs to actions available to them, one with the fewest UAVs
    changed, the first in itertools.product order; with none, the proposal."""
    actions = [int(a) for a in actions]
    if np_separation_violations(np_move(pos, heading, actions, params)[0], params.min_separation) == 0:
        return np.array(actions), False
    avail = np_available_actions(pos, heading, params)
    best = None
    for cand in itertools.product(range(3), repeat=params.num_uavs):
        changed = [u for u in range(params.num_uavs) if cand[u] != actions[u]]
        if any(not avail[u, cand[u]] for u in changed):
            continue
        if np_separation_violations(np_move(pos, heading, cand, params)[0], params.min_separation):
            continue
        if best is None or len(changed) < best[0]:
            best = (len(changed), cand)
    if best is None:
        return np.array(actions), False
    return np.array(best[1]), True


def np_shield_ahead(pos, heading, actions, params):
    """The "shield-ahead" rule, by search: -> (actions flown, shielded). Of the joint actions that
    leave no pair closer than min_separation, the flown one minimises (leads into a state where every
    joint action leaves one, steers a changed UAV into the border clip, UAVs changed), the first in
    itertools.product order; with none, the proposal."""
    actions = [int(a) for a in actions]
    u = params.num_uavs
    avail = np_available_actions(pos, heading, params)

    def breaks(p, h, cand):
        return np_separation_violations(np_move(p, h, cand, params)[0], params.min_separation) > 0

    best = None
    for cand in itertools.product(range(3), repeat=u):
        if breaks(pos, heading, cand):
            continue
        p1, h1 = np_move(pos, heading, cand, params)
        dead_end = all(breaks(p1, h1, nxt) for nxt in itertools.product(range(3), repeat=u))
        changed = [i for i in range(u) if cand[i] != actions[i]]
        clipped = any(not avail[i, cand[i]] for i in changed)
        key = (dead_end, clipped, len(changed))
        if best is None or key < best[0]:
            best = (key, cand)
    if best is None:
        return np.array(actions), False
    return np.array(best[1]), list(best[1]) != actions


def np_footprint(pos_u, params) -> list[tuple[int, int]]:
    """The in-grid cells within Chebyshev distance sensor_radius of one UAV's cell."""
    r0, c0 = int(pos_u[0]), int(pos_u[1])
    rad = params.sensor_radius
    return [
        (r, c)
        for r in range(r0 - rad, r0 + rad + 1)
        for c in range(c0 - rad, c0 + rad + 1)
        if 0 <= r < params.height and 0 <= c < params.width
    ]


# ------------------------------------------------------------------------------------------------
# sensing B and reward
# ------------------------------------------------------------------------------------------------
def _scan(tpm, off_mass, pos, params, p):
    """Scan-update for each UAV in index order. -> (tpm, off_mass, up [U])."""
    tpm = tpm.copy()
    up = np.zeros(params.num_uavs, dtype=np.float64)
    for u in range(params.num_uavs):
        cells = np_footprint(pos[u], params)
        up[u] = sum(p * tpm[r, c] for r, c in cells)
        if params.bayes == "exact":
            for r, c in cells:
                tpm[r, c] *= 1.0 - p
            z = tpm.sum() + off_mass  # = 1 - up_u when the mass was 1
            tpm /= z
            off_mass /= z
        elif params.bayes == "paper":
            for r, c in cells:
                x = tpm[r, c]
                tpm[r, c] = x * (1.0 - p) / ((1.0 - p) * x + p * (1.0 - x))
        else:
            raise ValueError(f"bayes: unknown mode {params.bayes!r}")
    return tpm, off_mass, up


def np_reset(params) -> dict:
    """-> dict(tpm, off_mass, pos [U, 2], heading [U], t)."""
    s = _scenario(params)
    tpm, off = np_initial_tpm(params)
    return dict(tpm=tpm, off_mass=off, pos=s["starts"], heading=s["headings"], t=0)


def np_step(state: dict, actions, params):
    """One step (OC reward). -> (state, reward, info) with info keys up [U], violations, avail [U, 3],
    actions (flown) and shielded. Under the shield the penalty counts the proposal's breaches."""
    s = _scenario(params)
    proposed = np.asarray(actions)
    charged = np_separation_violations(np_move(state["pos"], state["heading"], proposed, params)[0],
                                       params.min_separation)
    shielded = False
    separation = getattr(params, "separation", "penalty")
    if separation == "shield":
        actions, shielded = np_shield(state["pos"], state["heading"], proposed, params)
    elif separation == "shield-ahead":
        actions, shielded = np_shield_ahead(state["pos"], state["heading"], proposed, params)
    pos, heading = np_move(state["pos"], state["heading"], np.asarray(actions), params)
    tpm, lost = np_diffuse(state["tpm"], params.boundary)
    tpm, off, up = _scan(tpm, state["off_mass"] + lost, pos, params, s["p"])
    violations = np_separation_violations(pos, params.min_separation)
    log_miss = sum(math.log(1.0 - min(max(x, 0.0), UP_MAX)) for x in up)
    reward = -s["scale"] * log_miss - s["penalty"] * charged
    new_state = dict(tpm=tpm, off_mass=off, pos=pos, heading=heading, t=state["t"] + 1)
    info = dict(up=up, violations=violations, avail=np_available_actions(pos, heading, params),
                actions=np.asarray(actions), shielded=shielded)
    return new_state, reward, info


def np_rollout(params, actions) -> dict:
    """Play the plan actions [T, U] from reset. Same arrays as the JAX Trajectory (plus off_mass
    [T+1] and avail [T, U, 3]); `actions` there is the plan as flown."""
    actions = np.asarray(actions)
    state = np_reset(params)
    rec = {k: [state[k]] for k in ("tpm", "pos", "heading", "off_mass")}
    up, reward, violations, avail, flown, shielded = [], [], [], [], [], []
    for a in actions:
        state, r, info = np_step(state, a, params)
        for k in rec:
            rec[k].append(state[k])
        flown.append(info["actions"])
        shielded.append(info["shielded"])
        up.append(info["up"])
        reward.append(r)
        violations.append(info["violations"])
        avail.append(info["avail"])
    u = params.num_uavs
    return dict(
        tpm=np.stack(rec["tpm"]),
        pos=np.stack(rec["pos"]),
        heading=np.stack(rec["heading"]),
        off_mass=np.array(rec["off_mass"]),
        up=np.array(up, dtype=np.float64).reshape(len(actions), u),
        reward=np.array(reward, dtype=np.float64),
        violations=np.array(violations, dtype=np.int64),
        avail=np.array(avail, dtype=bool).reshape(len(actions), u, 3),
        actions=np.array(flown, dtype=np.int64).reshape(len(actions), u),
        shielded=np.array(shielded, dtype=bool),
    )


# ------------------------------------------------------------------------------------------------
# Monte Carlo: simulated target walks against a fixed plan
# ------------------------------------------------------------------------------------------------
_OFF = -1  # row/col of a target that has walked off the grid (absorb)


def np_monte_carlo(params, actions, rng: np.random.Generator, num_walks: int = 1000):
    """-> (p_hat, stderr): the fraction of num_walks simulated targets that the plan detects.

    Each walk starts at a cell drawn from the initial TPM (or off the grid with prob. off_mass); each
    step, after the UAVs move, the target takes one step of the same kernel as np_diffuse, then every
    UAV whose footprint holds it detects it independently with probability p_detect.
    """
    s = _scenario(params)
    h, w = params.height, params.width
    tpm, off = np_initial_tpm(params)
    probs = np.append(tpm.ravel(), off)
    idx = rng.choice(probs.size, size=num_walks, p=probs / probs.sum())
    row = np.where(idx == h * w, _OFF, idx // w)
    col = np.where(idx == h * w, _OFF, idx % w)
    found = np.zeros(num_walks, dtype=bool)
    uav_pos = np_rollout(params, actions)["pos"]
    offsets = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)]
    for t in range(1, uav_pos.shape[0]):
        # target step
        on = row != _OFF
        if params.boundary == "reflect":
            # choose uniformly among the in-grid neighbours: draw among the 9, reject and redraw
            pending = on.copy()
            new_r, new_c = row.copy(), col.copy()
            while pending.any():
                k = rng.integers(0, 9, size=num_walks)
                dr = np.array([offsets[i][0] for i in range(9)])[k]
                dc = np.array([offsets[i][1] for i in range(9)])[k]
                rr, cc = row + dr, col + dc
                ok = pending & (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
                new_r[ok], new_c[ok] = rr[ok], cc[ok]
                pending &= ~ok
            row, col = new_r, new_c
        else:
            k = rng.integers(0, 9, size=num_walks)
            dr = np.array([o[0] for o in offsets])[k]
            dc = np.array([o[1] for o in offsets])[k]
            rr, cc = row + dr, col + dc
            gone = ~on | (rr < 0) | (rr >= h) | (cc < 0) | (cc >= w)
            row, col = np.where(gone, _OFF, rr), np.where(gone, _OFF, cc)
        # detection by each UAV in turn
        on = row != _OFF
        for u in range(params.num_uavs):
            r0, c0 = uav_pos[t, u]
            inside = on & (np.abs(row - r0) <= params.sensor_radius) & (np.abs(col - c0) <= params.sensor_radius)
            found |= inside & (rng.random(num_walks) < s["p"])
    p_hat = float(found.mean())
    return p_hat, math.sqrt(p_hat * (1.0 - p_hat) / num_walks)

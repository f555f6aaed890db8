"""A plain NumPy reference of docs/model.md: loops over cells and UAVs, float64, obviously correct.

Conventions (docs/model.md):
- arrays are [row, col], row 0 at the bottom;
- heading k in 0..7 means k * 45 degrees, 0 = east, counter-clockwise; it moves by
  (d_row, d_col) = (round(sin(k * 45deg)), round(cos(k * 45deg)));
- action 0 = left (k += turn_steps), 1 = straight, 2 = right (k -= turn_steps), mod 8;
- one step: move every UAV (clipped to the grid), diffuse the TPM, then scan-update it for each UAV
  in index order.

`np_*` functions handle one scenario. `NumpyBatchEnv` steps B scenarios at once with array ops
(no Python loop over environments), for benchmarks; tests check it against the `np_*` functions.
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
    if getattr(params, "separation", "penalty") == "shield":
        actions, shielded = np_shield(state["pos"], state["heading"], proposed, params)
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


# ------------------------------------------------------------------------------------------------
# vectorised batch of environments
# ------------------------------------------------------------------------------------------------
class NumpyBatchEnv:
    """B scenarios stepped at once with NumPy array ops (OC reward), the CPU comparator of benchmarks.

    `params`: an EnvParams whose scenario leaves are unbatched (then replicated `batch_size` times) or
    carry a leading batch axis B. Static fields (grid, UAVs, modes) are shared. Everything is
    vectorised over the batch; only the (few) UAVs are looped over, since the update is sequential
    in UAV index. State is a dict of arrays with a leading batch axis: tpm [B, H, W], off_mass [B],
    pos [B, U, 2], heading [B, U], t [B].

    `dtype` is float32 by default, like the JAX env (benchmarks compare like with like); the tests
    use float64 to check it against the reference to 1e-10.

    Two ways to drive it:
    - functional: `reset_state() -> state`, `step_state(state, actions [B, U]) -> (state, reward [B],
      info)`, `rollout(actions [B, T, U])`;
    - gym-style vector env (benchmarks): `reset() -> avail [B, U, 3]`, `step(actions) -> avail`; the
      state, last reward and info live in `self.state`, `self.reward`, `self.info`, and an env that
      reaches max_steps is put back to its reset state (auto-reset).
    """

    def __init__(self, params, batch_size: int | None = None, dtype=np.float32):
        self.params = params
        self.dtype = np.dtype(dtype)
        bshape = np.shape(np.asarray(params.target_start))[:-1]
        if len(bshape) > 1:
            raise ValueError("NumpyBatchEnv: params may carry at most one batch axis")
        b = bshape[0] if bshape else batch_size
        if b is None:
            raise ValueError("NumpyBatchEnv: give batch_size for unbatched params")
        if bshape and batch_size is not None and batch_size != b:
            raise ValueError(f"NumpyBatchEnv: batch_size {batch_size} != params batch {b}")
        self.batch_size = b
        h, w, u = params.height, params.width, params.num_uavs

        def leaf(name, shape, dt):
            a = np.asarray(getattr(params, name), dtype=dt)
            return np.broadcast_to(a, (b, *shape)).copy() if a.shape != (b, *shape) else a.copy()

        self.p = leaf("p_detect", (), self.dtype)
        self.penalty = leaf("separation_penalty", (), self.dtype)
        self.scale = leaf("reward_scale", (), self.dtype)
        self.sigma = leaf("init_sigma", (), self.dtype)
        self.target_start = leaf("target_start", (2,), np.int64)
        self.tsl = leaf("time_since_lost", (), np.int64)
        self.starts = np.asarray(params.uav_starts, np.int64).reshape(-1, u, 2)
        self.starts = np.broadcast_to(self.starts, (b, u, 2)).copy()
        self.headings = np.broadcast_to(np.asarray(params.uav_headings, np.int64).reshape(-1, u), (b, u)).copy()
        # reflect: the number of in-grid 3x3 neighbours of each cell
        ones = np.ones((h, w), self.dtype)
        self._count = self._box(ones[None])[0]
        self._rows = np.arange(h)[None, :, None]
        self._cols = np.arange(w)[None, None, :]

    # -- helpers ---------------------------------------------------------------------------------
    @staticmethod
    def _box(x):
        """Zero-padded 3x3 box sum over the last two axes of x [B, H, W]."""
        h, w = x.shape[-2:]
        pad = np.zeros((x.shape[0], h + 2, w + 2), x.dtype)
        pad[:, 1:-1, 1:-1] = x
        out = np.zeros_like(x)
        for dr in range(3):
            for dc in range(3):
                out += pad[:, dr : dr + h, dc : dc + w]
        return out

    def diffuse(self, tpm):
        """-> (tpm [B, H, W], mass lost [B])."""
        if self.params.boundary == "reflect":
            return self._box(tpm / self._count), np.zeros(tpm.shape[0], self.dtype)
        out = self._box(tpm) / self.dtype.type(9.0)
        return out, tpm.sum((1, 2)) - out.sum((1, 2))

    def _move(self, pos, heading, actions):
        ts = self.params.turn_steps
        turn = np.where(actions == 0, ts, np.where(actions == 2, -ts, 0))
        heading = (heading + turn) % 8
        lim = np.array([self.params.height - 1, self.params.width - 1])
        pos = np.clip(pos + HEADING_DELTAS[heading], 0, lim)
        return pos, heading

    def _avail(self, pos, heading):
        ts = self.params.turn_steps
        ks = (heading[..., None] + np.array([ts, 0, -ts])) % 8  # [B, U, 3]
        nxt = pos[..., None, :] + HEADING_DELTAS[ks]  # [B, U, 3, 2]
        lim = np.array([self.params.height, self.params.width])
        avail = np.all((nxt >= 0) & (nxt < lim), axis=-1)
        return np.where(avail.any(-1, keepdims=True), avail, True)

    # -- API -------------------------------------------------------------------------------------
    def initial_tpm(self):
        b, h, w = self.batch_size, self.params.height, self.params.width
        r0 = self.target_start[:, 0, None, None]
        c0 = self.target_start[:, 1, None, None]
        if self.params.tpm_init == "onehot":
            tpm = ((self._rows == r0) & (self._cols == c0)).astype(self.dtype)
        else:
            d2 = (self._rows - r0) ** 2 + (self._cols - c0) ** 2
            tpm = np.exp(-d2 / (2.0 * self.sigma[:, None, None] ** 2)).astype(self.dtype)
            tpm /= tpm.sum((1, 2), keepdims=True)
        tpm = np.broadcast_to(tpm, (b, h, w)).copy()
        off = np.zeros(b, self.dtype)
        for i in range(int(self.tsl.max(initial=0))):
            new, lost = self.diffuse(tpm)
            go = (i < self.tsl)
            tpm = np.where(go[:, None, None], new, tpm)
            off = off + np.where(go, lost, 0)
        return tpm, off

    def reset_state(self) -> dict:
        tpm, off = self.initial_tpm()
        return dict(
            tpm=tpm,
            off_mass=off,
            pos=self.starts.copy(),
            heading=self.headings.copy(),
            t=np.zeros(self.batch_size, np.int64),
        )

    def step_state(self, state: dict, actions):
        """actions int [B, U] -> (state, reward [B], info) with info up [B, U], violations [B],
        avail [B, U, 3]."""
        prm = self.params
        pos, heading = self._move(state["pos"], state["heading"], np.asarray(actions))
        tpm, lost = self.diffuse(state["tpm"])
        off = state["off_mass"] + lost
        p = self.p[:, None, None]
        rad = prm.sensor_radius
        ups = []
        for u in range(prm.num_uavs):
            inside = (np.abs(self._rows - pos[:, u, 0, None, None]) <= rad) & (
                np.abs(self._cols - pos[:, u, 1, None, None]) <= rad
            )
            ups.append(np.sum(np.where(inside, p * tpm, 0), axis=(1, 2)))
            if prm.bayes == "exact":
                tpm = np.where(inside, tpm * (1 - p), tpm)
                z = tpm.sum((1, 2)) + off
                tpm = tpm / z[:, None, None]
                off = off / z
            else:
                post = tpm * (1 - p) / ((1 - p) * tpm + p * (1 - tpm))
                tpm = np.where(inside, post, tpm)
        up = np.stack(ups, axis=1)
        d = np.abs(pos[:, :, None, :] - pos[:, None, :, :]).max(-1)  # [B, U, U]
        iu = np.triu_indices(prm.num_uavs, 1)
        violations = np.sum(d[:, iu[0], iu[1]] < prm.min_separation, axis=1)
        log_miss = np.sum(np.log1p(-np.clip(up, 0, UP_MAX)), axis=1)
        reward = -self.scale * log_miss - self.penalty * violations
        new_state = dict(tpm=tpm, off_mass=off, pos=pos, heading=heading, t=state["t"] + 1)
        info = dict(up=up, violations=violations, avail=self._avail(pos, heading))
        return new_state, reward, info

    def reset(self) -> np.ndarray:
        """Gym-style: reset every env; -> the available-actions mask [B, U, 3]."""
        self._reset_state = self.reset_state()
        self._reset_avail = self._avail(self._reset_state["pos"], self._reset_state["heading"])
        self.state = {k: v.copy() for k, v in self._reset_state.items()}
        self.reward = np.zeros(self.batch_size, self.dtype)
        self.info = {}
        return self._reset_avail.copy()

    def step(self, actions) -> np.ndarray:
        """Gym-style: step every env, auto-resetting those that reach max_steps; -> the mask for
        the next action [B, U, 3]. The reward and info of this step are in self.reward / self.info."""
        state, self.reward, self.info = self.step_state(self.state, actions)
        done = state["t"] >= self.params.max_steps
        self.info["truncated"] = done
        avail = self.info["avail"]
        if done.any():
            for k, v in state.items():
                shape = (-1,) + (1,) * (v.ndim - 1)
                state[k] = np.where(done.reshape(shape), self._reset_state[k], v)
            avail = np.where(done[:, None, None], self._reset_avail, avail)
        self.state = state
        return avail

    def rollout(self, actions) -> dict:
        """actions [B, T, U] -> dict like np_rollout with a leading batch axis
        (tpm [B, T+1, H, W], pos, heading, off_mass, up [B, T, U], reward, violations, avail)."""
        actions = np.asarray(actions)
        state = self.reset_state()
        rec = {k: [state[k]] for k in ("tpm", "pos", "heading", "off_mass")}
        outs = {k: [] for k in ("up", "reward", "violations", "avail")}
        for t in range(actions.shape[1]):
            state, r, info = self.step_state(state, actions[:, t])
            for k in rec:
                rec[k].append(state[k])
            outs["reward"].append(r)
            for k in ("up", "violations", "avail"):
                outs[k].append(info[k])
        res = {k: np.stack(v, axis=1) for k, v in rec.items()}
        res.update({k: np.stack(v, axis=1) for k, v in outs.items()})
        return res


# ------------------------------------------------------------------------------------------------
# random scenarios for tests
# ------------------------------------------------------------------------------------------------
def random_static(rng: np.random.Generator, **fixed) -> dict:
    """Random static (shape / mode) fields of a small EnvParams; `fixed` overrides any of them."""
    d = dict(
        height=int(rng.integers(5, 13)),
        width=int(rng.integers(5, 13)),
        num_uavs=int(rng.integers(1, 5)),
        sensor_radius=int(rng.integers(0, 3)),
        min_separation=int(rng.integers(0, 3)),
        turn_steps=int(rng.integers(1, 4)),
        bayes=str(rng.choice(["exact", "paper"])),
        boundary=str(rng.choice(["reflect", "absorb"])),
        tpm_init=str(rng.choice(["onehot", "gaussian"], p=[0.75, 0.25])),
    )
    d.update(fixed)
    return d


def random_scenario(rng: np.random.Generator, static: dict, **fixed) -> dict:
    """Random scenario leaves valid for `static` (UAV starts respect min_separation); `fixed`
    overrides any of them. Returns a dict of EnvParams keywords (static ones included)."""
    h, w, u, sep = static["height"], static["width"], static["num_uavs"], static["min_separation"]
    for _ in range(10_000):
        starts = np.stack([rng.integers(0, h, u), rng.integers(0, w, u)], axis=1)
        d = np.abs(starts[:, None] - starts[None]).max(-1)
        if u == 1 or np.all(d[np.triu_indices(u, 1)] >= sep):
            break
    else:  # pragma: no cover
        raise ValueError(f"could not place {u} UAVs {sep} apart on a {h}x{w} grid")
    kw = dict(
        static,
        p_detect=float(rng.uniform(0.05, 0.95)),
        separation_penalty=float(rng.uniform(0.0, 2.0)),
        target_start=(int(rng.integers(0, h)), int(rng.integers(0, w))),
        time_since_lost=int(rng.integers(0, 4)),
        uav_starts=tuple((int(r), int(c)) for r, c in starts),
        uav_headings=tuple(int(k) for k in rng.integers(0, 8, u)),
        reward_scale=float(rng.uniform(1.0, 20.0)),
        init_sigma=float(rng.uniform(0.5, 3.0)),
    )
    kw.update(fixed)
    return kw


def stack_params(params_list, xp=np):
    """One EnvParams whose scenario leaves carry a leading batch axis, from unbatched EnvParams that
    share their static fields. Tuples (target_start, uav_starts, ...) are stacked as whole arrays,
    not element by element. `xp` is numpy or jax.numpy."""
    import jax

    return jax.tree.map(
        lambda *x: xp.stack([xp.asarray(v) for v in x]),
        *params_list,
        is_leaf=lambda x: isinstance(x, tuple),
    )

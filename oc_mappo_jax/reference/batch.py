"""`NumpyBatchEnv`: B scenarios of docs/model.md stepped at once with NumPy array ops, the CPU
comparator of the benchmarks (bench/). tests/test_reference.py checks it against the one-scenario
spec in numpy_env.py."""

from __future__ import annotations

import numpy as np

from .numpy_env import HEADING_DELTAS, UP_MAX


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



"""The search env as a PettingZoo `ParallelEnv`: NumPy in and out, for NumPy and PyTorch stacks.

    from oc_mappo_jax.adapters.pettingzoo import parallel_env
    env = parallel_env("quick")                      # or preset="paper", with EnvParams overrides
    obs, infos = env.reset(seed=0)
    while env.agents:
        actions = {a: env.action_space(a).sample(infos[a]["action_mask"]) for a in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)

- agents `uav_0 .. uav_{U-1}`; observations Box float32 [H, W, C] (`oc_mappo_jax.env.observe`,
  channels last), actions Discrete(3): 0 = turn left, 1 = straight, 2 = turn right;
- the action mask (int8 [3], 1 = the move stays on the grid) is in `infos[agent]["action_mask"]`,
  and with `action_mask_in_obs=True` the observation is `{"observation": ..., "action_mask": ...}`;
- the reward is the team's (the same number for every agent); `terminations` is the target found
  (sparse reward mode only), `truncations` the time limit, after which `agents` is empty. The
  observation holds the time left, so a learner may treat the time limit as a true end;
- `reset(seed=...)` is reproducible; a preset with a training distribution (e.g. "various")
  draws a new target start at every reset; `state()` is the critic's global state;
- `render()` gives an RGB array (render_mode="rgb_array") or draws in a matplotlib window
  (render_mode="human").

Every step runs one jitted call of the native `step` (compiled once per scenario shape and shared
by every instance) and one transfer of its outputs to NumPy.
"""

from __future__ import annotations

import functools
import json

import gymnasium
import jax
import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from ..env import GLOBAL_CHANNELS, NUM_ACTIONS, EnvParams, available_actions, global_state, reset, sample_scenario, step
from . import agent_names, observation_bounds, resolve

__all__ = ["OCSearchParallelEnv", "parallel_env", "env"]


@functools.lru_cache(maxsize=32)
def _compiled(params_json: str, spread: int):
    """Jitted reset and step of one scenario shape, shared by every env built with it."""
    params = EnvParams.from_dict(json.loads(params_json))

    @jax.jit
    def reset_fn(key):
        key, k_scn, k_reset = jax.random.split(key, 3)
        scen = sample_scenario(k_scn, params, spread)
        obs, state = reset(k_reset, scen)
        return key, scen.target_start, obs, state, available_actions(state, scen)

    @jax.jit
    def step_fn(key, target_start, state, actions):
        key, k = jax.random.split(key)
        scen = params.replace(target_start=target_start)
        obs, state, reward, term, trunc, info = step(k, state, actions, scen)
        return key, obs, state, reward, term, trunc, info["avail"], info["up"], info["violations"]

    state_fn = jax.jit(lambda state, target_start: global_state(state, params.replace(target_start=target_start)))
    return reset_fn, step_fn, state_fn


class OCSearchParallelEnv(ParallelEnv):
    """See the module docstring. Built by `parallel_env(preset, **overrides)`."""

    metadata = {"render_modes": ["rgb_array", "human"], "name": "oc_search_v0", "render_fps": 4,
                "is_parallelizable": True}

    def __init__(self, params: EnvParams, target_spread: int = 0, *, action_mask_in_obs: bool = False,
                 render_mode: str | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: {render_mode!r} is not one of {self.metadata['render_modes']}")
        self.params, self.target_spread = params, int(target_spread)
        self.action_mask_in_obs, self.render_mode = bool(action_mask_in_obs), render_mode
        self._reset_fn, self._step_fn, self._state_fn = _compiled(params.to_json(), self.target_spread)
        self.possible_agents = agent_names(params.num_uavs)
        self.agents: list[str] = []
        low, high = observation_bounds(params)
        box = gymnasium.spaces.Box(low, high, dtype=np.float32)
        if self.action_mask_in_obs:
            mask = gymnasium.spaces.Box(0, 1, (NUM_ACTIONS,), np.int8)
            obs_space = lambda: gymnasium.spaces.Dict({"observation": box, "action_mask": mask})  # noqa: E731
        else:
            obs_space = lambda: box  # noqa: E731
        self.observation_spaces = {a: obs_space() for a in self.possible_agents}
        self.action_spaces = {a: gymnasium.spaces.Discrete(NUM_ACTIONS) for a in self.possible_agents}
        s_low, s_high = observation_bounds(params, GLOBAL_CHANNELS)
        self.state_space = gymnasium.spaces.Box(s_low, s_high, dtype=np.float32)
        self._key = None
        self._state = None
        self._figure = None

    # --- PettingZoo API -------------------------------------------------------------------------
    def observation_space(self, agent: str) -> gymnasium.spaces.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Space:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._key = jax.random.PRNGKey(seed)
            for i, a in enumerate(self.possible_agents):
                self.action_spaces[a].seed(seed + i)
        elif self._key is None:
            self._key = jax.random.PRNGKey(np.random.SeedSequence().entropy % (2**32))
        key, target_start, obs, state, avail = jax.device_get(self._reset_fn(self._key))
        self._key, self._target_start, self._state = key, target_start, state
        self._up = np.zeros((self.params.num_uavs,), np.float32)
        self._violations = 0
        self.agents = list(self.possible_agents)
        self._last_obs, self._last_avail = obs, avail
        return self._observations(obs, avail), self._infos(avail, self._up, 0)

    def step(self, actions: dict):
        if not self.agents:
            raise ValueError("step: the episode is over (no live agents); call reset()")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"step: no action for {missing}; give one per live agent {self.agents}")
        acts = np.empty(self.params.num_uavs, np.int32)
        for i, a in enumerate(self.possible_agents):
            v = actions[a]
            if not (np.ndim(v) == 0 and float(v) == int(v) and 0 <= int(v) < NUM_ACTIONS):
                raise ValueError(f"step: action of {a} must be an int in 0..{NUM_ACTIONS - 1}, got {v!r}")
            acts[i] = int(v)
        out = jax.device_get(self._step_fn(self._key, self._target_start, self._state, acts))
        self._key, obs, self._state, reward, term, trunc, avail, up, violations = out
        self._last_obs, self._last_avail = obs, avail
        agents = self.agents
        reward, term, trunc = float(reward), bool(term), bool(trunc)
        observations = self._observations(obs, avail)
        infos = self._infos(avail, up, int(violations))
        rewards = {a: reward for a in agents}
        terminations = {a: term for a in agents}
        truncations = {a: trunc for a in agents}
        if term or trunc:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The global state [H, W, GLOBAL_CHANNELS] a centralised critic reads."""
        if self._state is None:
            raise ValueError("state: call reset() first")
        return np.asarray(self._state_fn(self._state, self._target_start))

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode; make the env with render_mode='rgb_array'")
            return None
        if self._state is None:
            raise ValueError("render: call reset() first")
        frame = self._frame()
        if self.render_mode == "rgb_array":
            return frame
        import matplotlib.pyplot as plt

        if self._figure is None:
            self._figure = plt.figure(figsize=(5, 5))
            self._image = self._figure.add_axes((0, 0, 1, 1)).imshow(frame)
            self._figure.axes[0].set_axis_off()
        else:
            self._image.set_data(frame)
        self._figure.canvas.draw_idle()
        plt.pause(1.0 / self.metadata["render_fps"])
        return None

    def close(self):
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
            self._figure = None

    # --- helpers --------------------------------------------------------------------------------
    def _observations(self, obs: np.ndarray, avail: np.ndarray) -> dict:
        if self.action_mask_in_obs:
            return {a: {"observation": obs[i], "action_mask": avail[i].astype(np.int8)}
                    for i, a in enumerate(self.possible_agents)}
        return {a: obs[i] for i, a in enumerate(self.possible_agents)}

    def _infos(self, avail: np.ndarray, up: np.ndarray, violations: int) -> dict:
        return {a: {"action_mask": avail[i].astype(np.int8), "up": float(up[i]), "violations": violations}
                for i, a in enumerate(self.possible_agents)}

    def _frame(self) -> np.ndarray:
        """uint8 [H*s, W*s, 3]: the TPM (viridis, scaled to its maximum), each UAV's footprint
        outlined and its cell filled in its colour; row 0 at the bottom."""
        from matplotlib import colormaps

        p = self.params
        tpm = np.asarray(self._state.tpm, np.float64)
        img = colormaps["viridis"](tpm / max(tpm.max(), 1e-30))[..., :3]
        s = max(4, 256 // max(p.height, p.width))
        img = np.repeat(np.repeat(img, s, 0), s, 1)
        colours = np.array([[1.0, 0.35, 0.2], [1.0, 1.0, 1.0], [1.0, 0.2, 0.8], [0.2, 0.9, 1.0],
                            [1.0, 0.85, 0.1]])
        r = p.sensor_radius
        for u, (row, col) in enumerate(np.asarray(self._state.pos)):
            c = colours[u % len(colours)]
            r0, r1 = max(row - r, 0) * s, (min(row + r, p.height - 1) + 1) * s
            c0, c1 = max(col - r, 0) * s, (min(col + r, p.width - 1) + 1) * s
            img[r0:r0 + 1, c0:c1] = img[r1 - 1:r1, c0:c1] = c
            img[r0:r1, c0:c0 + 1] = img[r0:r1, c1 - 1:c1] = c
            img[row * s + 1:(row + 1) * s - 1, col * s + 1:(col + 1) * s - 1] = c
        return (np.flipud(img) * 255).astype(np.uint8)


def parallel_env(preset: str = "paper", *, action_mask_in_obs: bool = False, render_mode: str | None = None,
                 max_cycles: int | None = None, **overrides) -> OCSearchParallelEnv:
    """A PettingZoo ParallelEnv of the named preset with EnvParams `overrides` (and
    `target_spread`); `max_cycles` is PettingZoo's name for `max_steps`."""
    if max_cycles is not None:
        overrides["max_steps"] = max_cycles
    params, spread = resolve(preset, overrides)
    return OCSearchParallelEnv(params, spread, action_mask_in_obs=action_mask_in_obs, render_mode=render_mode)


def env(preset: str = "paper", **kwargs):
    """The same env as a PettingZoo AECEnv (agents act in turn; PettingZoo's own conversion)."""
    return parallel_to_aec(parallel_env(preset, **kwargs))

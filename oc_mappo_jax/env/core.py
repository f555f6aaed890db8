"""reset / step / rollout: the search model as pure functions (Gymnax 1.0 conventions).

Order inside one step (docs/model.md, paper Algorithm 1): the shield, move every UAV, diffuse the TPM
with M, then scan-update it with B for each UAV in index order, the reward. The model is
env/dynamics.py; the step runs its belief update as env/kernels.py's fused form, which measures faster.
Reset does not scan: the UAVs first look after their first move. A smaller env padded into the
static shapes (EnvParams' size leaves) runs in the same program: docs/model.md says what the
masks mean.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct

from . import dynamics as dyn
from . import kernels
from .observe import observe
from .params import EnvParams


@struct.dataclass
class EnvState:
    tpm: jax.Array  # [H, W] target probability map, given no detection so far
    off_mass: jax.Array  # [] probability that the target has left the grid (absorb borders)
    pos: jax.Array  # [U, 2] int32 (row, col)
    heading: jax.Array  # [U] int32, 0..7
    t: jax.Array  # [] int32 steps taken
    target: jax.Array  # [2] int32 hidden target (sparse mode and simulation); -1 = off grid


@struct.dataclass
class Trajectory:
    tpm: jax.Array  # [T+1, H, W], index 0 = after reset
    pos: jax.Array  # [T+1, U, 2]
    heading: jax.Array  # [T+1, U]
    up: jax.Array  # [T, U]
    reward: jax.Array  # [T]
    violations: jax.Array  # [T]
    actions: jax.Array  # [T, U] the plan as flown (the shield's joint action where it acted)
    shielded: jax.Array  # [T] bool: the shield replaced the plan's joint action


def initial_tpm(params: EnvParams) -> tuple[jax.Array, jax.Array]:
    """The TPM at reset: a one-hot (or Gaussian blob) at target_start, diffused time_since_lost
    times. Returns (tpm, off_mass). On a padded grid the blob is cut to the valid area."""
    start = jnp.asarray(params.target_start, jnp.int32)
    area = dyn.valid_area(params)
    if params.tpm_init == "onehot":
        tpm = jnp.zeros((params.height, params.width), jnp.float32).at[start[0], start[1]].set(1.0)
    else:
        r = jnp.arange(params.height)[:, None] - start[0]
        c = jnp.arange(params.width)[None, :] - start[1]
        blob = jnp.exp(-(r**2 + c**2) / (2.0 * jnp.asarray(params.init_sigma, jnp.float32) ** 2))
        if area is not None:
            blob = jnp.where(dyn.area_mask(params), blob, 0.0)
        tpm = blob / jnp.sum(blob)

    def body(_, carry):
        tpm, off = carry
        tpm, d_off = dyn.diffuse(tpm, params.boundary, area)
        return tpm, off + d_off

    n = jnp.asarray(params.time_since_lost, jnp.int32)
    return jax.lax.fori_loop(0, n, body, (tpm, jnp.zeros((), jnp.float32)))


def sample_target(key: jax.Array, tpm: jax.Array, off_mass: jax.Array) -> jax.Array:
    """Draw the hidden target's cell from the TPM (or off grid with probability off_mass)."""
    w = tpm.shape[1]
    logits = jnp.log(jnp.concatenate([tpm.ravel(), off_mass[None]]))
    i = jax.random.categorical(key, logits)
    cell = jnp.stack([i // w, i % w]).astype(jnp.int32)
    return jnp.where(i == tpm.size, dyn.OFF_GRID, cell)


def reset(key: jax.Array, params: EnvParams):
    """-> (obs [U, H, W, C], state)."""
    tpm, off = initial_tpm(params)
    state = EnvState(
        tpm=tpm,
        off_mass=off,
        pos=jnp.asarray(params.uav_starts, jnp.int32).reshape(params.num_uavs, 2),
        heading=jnp.asarray(params.uav_headings, jnp.int32).reshape(params.num_uavs),
        t=jnp.zeros((), jnp.int32),
        target=sample_target(key, tpm, off),
    )
    return observe(state, params), state


def check_actions(actions, shape: tuple, where: str) -> jax.Array:
    """The actions as int32, after chex's shape and dtype checks (made while tracing, so they
    cost nothing at run time under jit / vmap). A wrong shape or a non-integer dtype raises a
    one-line ValueError that says what was expected."""
    a = jnp.asarray(actions)
    want = "[" + ", ".join("T" if d is None else f"num_uavs={d}" for d in shape) + "]"
    try:
        chex.assert_shape(a, shape)
        chex.assert_type(a, int)
    except AssertionError as e:
        raise ValueError(f"{where}: actions must be integers (0 = left, 1 = straight, 2 = right) of shape "
                         f"{want}; {e}") from None
    return a.astype(jnp.int32)


def step_state(key: jax.Array, state: EnvState, actions: jax.Array, params: EnvParams):
    """One step without building the observation: -> (state, reward, terminated, truncated, info).

    The trainer uses this directly and builds observations only where it needs them.
    """
    actions = check_actions(actions, (params.num_uavs,), "step")

    # shield: the joint action flown, and the pairs the proposal breaks, which the reward charges
    # (under the shield too: the learner is told what it would have broken)
    # (a masked UAV breaks no pair: it is neither shielded nor charged)
    fleet = None if params.active is None else dyn.active_mask(params)
    if dyn.shields(params):
        flown, shielded, charged = dyn.shield(state.pos, state.heading, actions, params)
    else:
        flown, shielded = actions, jnp.zeros((), bool)
        charged = dyn.separation_violations(dyn.move(state.pos, state.heading, actions, params)[0],
                                            params.min_separation, fleet)

    # move
    pos, heading = dyn.move(state.pos, state.heading, flown, params)
    violations = dyn.separation_violations(pos, params.min_separation, fleet)

    # belief: the target's walk M, then the scan update B of every UAV
    tpm, off, up = kernels.diffuse_and_scan(state.tpm, state.off_mass, pos, params)

    # reward, shared by the team, less the separation penalty
    log_miss = dyn.team_log_miss(up)
    penalty = jnp.asarray(params.separation_penalty, jnp.float32) * charged
    if params.reward_mode == "sparse":  # the hidden target walks; 1 when a scanning UAV sees it
        k_walk, k_detect = jax.random.split(key)
        target = dyn.walk_target(k_walk, state.target, params)
        detected = jax.random.uniform(k_detect) >= dyn.target_miss_prob(target, pos, params)
        reward = detected.astype(jnp.float32) - penalty
    else:  # the OC reward; the target walks on the key itself (on CPU every threefry call is a loop)
        target = dyn.walk_target(key, state.target, params)
        detected = jnp.zeros((), bool)
        reward = -jnp.asarray(params.reward_scale, jnp.float32) * log_miss - penalty

    # termination: detection (sparse mode); the horizon is a truncation (Gymnax 1.0)
    t = state.t + 1
    terminated = detected
    truncated = (t >= dyn.episode_length(params)) & ~terminated

    new_state = EnvState(tpm=tpm, off_mass=off, pos=pos, heading=heading, t=t, target=target)
    info = {
        "avail": dyn.available_actions(pos, heading, params),
        "up": up,
        "violations": violations,
        "log_miss": log_miss,
        "actions": flown,  # the joint action flown (the shield's, where it acted)
        "shielded": shielded,
    }
    return new_state, reward, terminated, truncated, info


def step(key: jax.Array, state: EnvState, actions: jax.Array, params: EnvParams):
    """-> (obs, state, reward, terminated, truncated, info). No auto-reset: the caller decides."""
    state, reward, terminated, truncated, info = step_state(key, state, actions, params)
    return observe(state, params), state, reward, terminated, truncated, info


def available_actions(state: EnvState, params: EnvParams) -> jax.Array:
    """bool [U, 3] mask for the next action (also returned by `step` as info["avail"])."""
    return dyn.available_actions(state.pos, state.heading, params)


def rollout(params: EnvParams, actions: jax.Array, key: jax.Array | None = None) -> Trajectory:
    """Play a fixed plan `actions` int32 [T, U] from reset and record the trajectory.

    The reward is always the OC objective (deterministic), whatever params.reward_mode says: a plan
    is scored by what it predicts, and this is the GA's fitness. Monte Carlo is
    `monte_carlo_detection`'s job.
    """
    if params.reward_mode != "oc":
        params = params.replace(reward_mode="oc")
    actions = check_actions(actions, (None, params.num_uavs), "rollout")
    key = jax.random.PRNGKey(0) if key is None else key
    _, state0 = reset(key, params)

    def body(state, a):
        state, reward, _, _, info = step_state(key, state, a, params)
        out = (state.tpm, state.pos, state.heading, info["up"], reward, info["violations"], info["actions"],
               info["shielded"])
        return state, out

    _, (tpm, pos, heading, up, reward, violations, flown, shielded) = jax.lax.scan(body, state0, actions)
    cat = lambda first, rest: jnp.concatenate([first[None], rest])  # noqa: E731
    return Trajectory(
        tpm=cat(state0.tpm, tpm),
        pos=cat(state0.pos, pos),
        heading=cat(state0.heading, heading),
        up=up,
        reward=reward,
        violations=violations,
        actions=flown,
        shielded=shielded,
    )

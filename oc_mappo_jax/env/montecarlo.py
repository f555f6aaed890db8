"""Detection probability of a fixed plan: predicted from the OC return, and simulated.

The simulation is the ground truth the Bayes update is judged against: draw the target's start from
the initial TPM, walk it with the same kernel as `diffuse`, and let every UAV whose footprint holds
it detect it with probability p, step by step along the plan's UAV tracks.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import dynamics as dyn
from .core import initial_tpm, rollout
from .params import EnvParams


def predicted_detection(reward_sum, reward_scale=10.0):
    """P = 1 - exp(-R / reward_scale) for an undiscounted OC return R.

    Valid only for the OC reward without penalties: separation penalties (or the sparse reward)
    make R something else. `detection_probability(traj)` is right in every case."""
    return 1.0 - jnp.exp(-jnp.asarray(reward_sum) / reward_scale)


def detection_probability(traj) -> jax.Array:
    """1 - prod_t prod_u (1 - up_u): the predicted probability that the trajectory finds the target.

    `traj` is a Trajectory (or its `up` array [..., T, U]); leading axes are kept, so a batch of
    trajectories gives one probability each. Penalties do not enter: this reads the per-UAV scan
    probabilities, not the reward. (up is clipped into [0, 1]: the paper's Bayes mode, an
    approximation, can put a footprint's scanned mass a rounding error above 1.)"""
    up = traj.up if hasattr(traj, "up") else jnp.asarray(traj)
    return 1.0 - jnp.prod(1.0 - jnp.clip(up, 0.0, 1.0), axis=(-2, -1))


def predicted_detection_of_plan(params: EnvParams, actions: jax.Array) -> jax.Array:
    """The plan's predicted detection probability: `detection_probability(rollout(params, actions))`."""
    return detection_probability(rollout(params, actions))


def detect_walks(key: jax.Array, params: EnvParams, uav_pos: jax.Array, num_walks: int) -> jax.Array:
    """bool [num_walks]: whether each simulated target is detected by UAV tracks uav_pos [T+1, U, 2]
    (index 0 = start, not scanned).

    Cost: the walks are vectorised arrays, not vmapped scalars, and the random numbers come in one
    draw per step for all walks (3 uniforms each: the walk's row and column, the detection), since
    each threefry call on CPU is a loop of its own. The start cell is the inverse CDF of the
    initial TPM at one uniform per walk (a categorical draw would take H x W + 1 per walk)."""
    k_start, k_walk = jax.random.split(key)
    tpm, off = initial_tpm(params)
    h, w = tpm.shape
    cdf = jnp.cumsum(jnp.concatenate([tpm.ravel(), off[None]]))
    i = jnp.searchsorted(cdf, jax.random.uniform(k_start, (num_walks,)) * cdf[-1], side="right")
    i = jnp.minimum(i, h * w)  # u * total < total, so only rounding reaches past the end
    starts = jnp.where((i == h * w)[:, None], dyn.OFF_GRID, jnp.stack([i // w, i % w], -1).astype(jnp.int32))

    def body(carry, xs):
        target, found = carry
        pos, k = xs
        u = jax.random.uniform(k, (num_walks, 3))
        target = dyn.walk_target_uniform(u[:, :2], target, params)
        found = found | (u[:, 2] >= dyn.targets_miss_prob(target, pos, params))
        return (target, found), None

    t = uav_pos.shape[0] - 1
    xs = (uav_pos[1:], jax.random.split(k_walk, t))
    (_, found), _ = jax.lax.scan(body, (starts, jnp.zeros(num_walks, bool)), xs)
    return found


def monte_carlo_detection(params: EnvParams, actions: jax.Array, key: jax.Array, num_walks: int = 1000):
    """-> (p_hat, stderr) over num_walks simulated target walks against the fixed plan."""
    found = detect_walks(key, params, rollout(params, actions).pos, num_walks).astype(jnp.float32)
    p_hat = jnp.mean(found)
    return p_hat, jnp.sqrt(p_hat * (1.0 - p_hat) / num_walks)

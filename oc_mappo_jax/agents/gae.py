"""Generalised advantage estimation on the shared team reward (paper 5.2, [36]).

Both ways an episode ends are true ends here: `terminated` (target found, sparse mode) and
`truncated` (the time limit). The observation carries the time left, so the horizon is part of the
problem and the value after the last step is 0 by definition; bootstrapping V there would ask the
critic about states it never trains on, and its error would feed on itself. The only bootstrap is
where the rollout is cut mid-episode (`last_value`), a cut the agent cannot observe. The advantage
recursion stops at every episode boundary, since the next stored step belongs to a fresh episode.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gae(reward, value, last_value, done, gamma, lam):
    """reward, value, done [T, N]; last_value [N]: V of the state after the last step (used only
    where that step did not end the episode). -> (advantages [T, N], returns = advantages + value)."""
    keep = 1.0 - done.astype(jnp.float32)
    following = jnp.concatenate([value[1:], last_value[None]], axis=0)
    delta = reward + gamma * following * keep - value

    def back(acc, x):
        d, k = x
        acc = d + gamma * lam * k * acc
        return acc, acc

    _, adv = jax.lax.scan(back, jnp.zeros_like(last_value), (delta, keep), reverse=True)
    return adv, adv + value

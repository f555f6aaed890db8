"""Generalised advantage estimation on the shared team reward (paper 5.2, [36]).

Episodes end two ways and are treated differently (Gymnax 1.0): `terminated` (target found,
sparse mode) has no future, so nothing is bootstrapped; `truncated` (time limit) bootstraps the
value of the pre-reset final state, `next_value`, unless bootstrap_truncation is off. Either way
the advantage recursion stops at the episode boundary, since the next stored step belongs to a
fresh episode.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gae(reward, value, next_value, last_value, terminated, truncated, gamma, lam, bootstrap_truncation=True):
    """All inputs [T, N] (last_value [N]: V of the state after the last step).
    -> (advantages [T, N], returns = advantages + value)."""
    term = terminated.astype(jnp.float32)
    trunc = truncated.astype(jnp.float32)
    # value of s_{t+1}: the next stored value, except at a boundary where the env was reset
    following = jnp.concatenate([value[1:], last_value[None]], axis=0)
    v_next = jnp.where(truncated, next_value, following)
    keep_value = 1.0 - term if bootstrap_truncation else 1.0 - jnp.maximum(term, trunc)
    delta = reward + gamma * v_next * keep_value - value
    carry_on = 1.0 - jnp.maximum(term, trunc)

    def back(acc, x):
        d, c = x
        acc = d + gamma * lam * c * acc
        return acc, acc

    _, adv = jax.lax.scan(back, jnp.zeros_like(last_value), (delta, carry_on), reverse=True)
    return adv, adv + value

"""GAE against a plain NumPy reference, with time-limit truncation and termination."""

import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.agents.gae import gae


def gae_reference(reward, value, next_value, last_value, term, trunc, gamma, lam, bootstrap=True):
    """Written from the definition, one environment and one step at a time."""
    t_len, n = reward.shape
    adv = np.zeros((t_len, n))
    for e in range(n):
        acc = 0.0
        for t in reversed(range(t_len)):
            if term[t, e]:
                v_next, acc = 0.0, 0.0  # found: no future
            elif trunc[t, e]:
                v_next, acc = (next_value[t, e] if bootstrap else 0.0), 0.0  # time limit: bootstrap
            else:
                v_next = value[t + 1, e] if t + 1 < t_len else last_value[e]
            delta = reward[t, e] + gamma * v_next - value[t, e]
            acc = delta + gamma * lam * acc
            adv[t, e] = acc
    return adv, adv + value


@pytest.mark.parametrize("bootstrap", [True, False])
def test_gae_matches_reference(bootstrap):
    rng = np.random.default_rng(0)
    t_len, n = 13, 5
    reward = rng.normal(size=(t_len, n)).astype(np.float32)
    value = rng.normal(size=(t_len, n)).astype(np.float32)
    next_value = rng.normal(size=(t_len, n)).astype(np.float32)
    last_value = rng.normal(size=n).astype(np.float32)
    term = rng.random((t_len, n)) < 0.15
    trunc = (rng.random((t_len, n)) < 0.15) & ~term
    assert term.any() and trunc.any()
    adv, ret = gae(jnp.asarray(reward), jnp.asarray(value), jnp.asarray(next_value), jnp.asarray(last_value),
                   jnp.asarray(term), jnp.asarray(trunc), 0.99, 0.95, bootstrap)
    adv_ref, ret_ref = gae_reference(reward, value, next_value, last_value, term, trunc, 0.99, 0.95, bootstrap)
    np.testing.assert_allclose(np.asarray(adv), adv_ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(ret), ret_ref, rtol=1e-5, atol=1e-5)


def test_truncation_bootstraps_and_termination_does_not():
    # one step each: the only difference is the flag
    r, v, nv, lv = (jnp.ones((1, 1)), jnp.zeros((1, 1)), jnp.full((1, 1), 5.0), jnp.zeros(1))
    adv_trunc, _ = gae(r, v, nv, lv, jnp.zeros((1, 1), bool), jnp.ones((1, 1), bool), 0.5, 1.0)
    adv_term, _ = gae(r, v, nv, lv, jnp.ones((1, 1), bool), jnp.zeros((1, 1), bool), 0.5, 1.0)
    assert float(adv_trunc[0, 0]) == pytest.approx(1.0 + 0.5 * 5.0)
    assert float(adv_term[0, 0]) == pytest.approx(1.0)

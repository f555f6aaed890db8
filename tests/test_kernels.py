"""env/kernels.py's fused belief update against env/dynamics.py's plain model, on random states:
equal to float32 rounding (a few ulps of a map whose mass is at most 1). Also padded: a random
valid area inside the grid and random masked UAVs per state, traced under vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.env import EnvParams
from oc_mappo_jax.env import dynamics as dyn
from oc_mappo_jax.env import kernels

BATCH = 64
EPS = float(np.finfo(np.float32).eps)

# (height, width, num_uavs, sensor_radius, bayes, boundary): from a single UAV on a thin grid to
# four UAVs with wide footprints, every mode at least once
CASES = [
    (5, 7, 1, 1, "exact", "reflect"),
    (8, 8, 3, 1, "exact", "absorb"),
    (9, 6, 4, 2, "exact", "reflect"),
    (8, 8, 3, 0, "paper", "reflect"),
    (7, 10, 2, 1, "paper", "absorb"),
]


def random_states(key, params: EnvParams, n: int):
    """n random (tpm, off_mass, pos): maps of spread-out and of peaked mass (a share off the grid
    under absorb), UAVs anywhere, borders and overlapping footprints included."""
    h, w, u = params.height, params.width, params.num_uavs
    k = jax.random.split(key, 5)
    logits = jax.random.normal(k[0], (n, h, w)) * jax.random.uniform(k[1], (n, 1, 1), maxval=6.0)
    mass = jax.nn.softmax(logits.reshape(n, -1), axis=-1).reshape(n, h, w)
    off = jax.random.uniform(k[2], (n,), maxval=0.3) if params.boundary == "absorb" else jnp.zeros(n)
    pos = jnp.stack([jax.random.randint(k[3], (n, u), 0, h), jax.random.randint(k[4], (n, u), 0, w)], -1)
    return mass * (1.0 - off)[:, None, None], off, pos.astype(jnp.int32)


@pytest.mark.parametrize("case", CASES, ids=lambda c: "x".join(map(str, c[:4])) + f"-{c[4]}-{c[5]}")
def test_fused_belief_update_equals_the_model(case):
    h, w, u, r, bayes, boundary = case
    params = EnvParams(height=h, width=w, num_uavs=u, sensor_radius=r, min_separation=0, bayes=bayes,
                       boundary=boundary, p_detect=0.8, target_start=(h // 2, w // 2),
                       uav_starts=((0, 0),) * u, uav_headings=(1,) * u)
    tpm, off, pos = jax.jit(lambda key: random_states(key, params, BATCH))(jax.random.PRNGKey(sum(case[:4])))
    both = jax.jit(jax.vmap(lambda *s: (dyn.diffuse_and_scan(*s, params), kernels.diffuse_and_scan(*s, params))))
    model, fused = both(tpm, off, pos)
    # float32 reordering of sums of a few hundred terms, and a normaliser Z whose relative rounding
    # is ~eps / (1 - p): the two forms measure a few eps apart
    for name, got, want in zip(("tpm", "off_mass", "up"), fused, model):
        np.testing.assert_allclose(got, want, rtol=32 * EPS, atol=8 * EPS, err_msg=name)
    # the comparison sees real work: the scans found mass, and the posterior moved from the prior
    assert float(jnp.max(model[2])) > 0.01
    assert float(jnp.max(jnp.abs(model[0] - jax.jit(jax.vmap(lambda t: dyn.diffuse(t, boundary)[0]))(tpm)))) > 0.01


# (height, width, num_uavs, sensor_radius, bayes, boundary) of the padded cases: both modes, both borders
PADDED_CASES = [
    (8, 8, 3, 1, "exact", "absorb"),
    (7, 9, 4, 1, "paper", "reflect"),
]


def padded_states(key, params: EnvParams, n: int):
    """n random padded states: (tpm, off_mass, pos, valid_height, valid_width, active) with the mass
    in a random valid area (from the footprint's side to the grid's), each UAV active with chance
    0.6 (UAV 0 where none is), active UAVs in the area and masked ones anywhere on the grid."""
    h, w, u, f = params.height, params.width, params.num_uavs, params.footprint
    k = jax.random.split(key, 8)
    vh, vw = jax.random.randint(k[0], (n,), f, h + 1), jax.random.randint(k[1], (n,), f, w + 1)
    area = (jnp.arange(h)[None, :, None] < vh[:, None, None]) & (jnp.arange(w)[None, None, :] < vw[:, None, None])
    logits = jax.random.normal(k[2], (n, h, w)) * jax.random.uniform(k[3], (n, 1, 1), maxval=6.0)
    mass = jax.nn.softmax(jnp.where(area, logits, -jnp.inf).reshape(n, -1), axis=-1).reshape(n, h, w)
    off = jax.random.uniform(k[4], (n,), maxval=0.3) if params.boundary == "absorb" else jnp.zeros(n)
    active = jax.random.uniform(k[5], (n, u)) < 0.6
    active = active.at[:, 0].set(active[:, 0] | ~jnp.any(active, -1))
    lim = jnp.stack([jnp.where(active, vh[:, None], h), jnp.where(active, vw[:, None], w)], -1)  # [n, U, 2]
    pos = jnp.floor(jax.random.uniform(k[6], (n, u, 2)) * lim).astype(jnp.int32)
    return mass * (1.0 - off)[:, None, None], off, pos, vh, vw, active


@pytest.mark.parametrize("case", PADDED_CASES, ids=lambda c: "x".join(map(str, c[:4])) + f"-{c[4]}-{c[5]}")
def test_fused_belief_update_equals_the_model_padded(case):
    h, w, u, r, bayes, boundary = case
    params = EnvParams(height=h, width=w, num_uavs=u, sensor_radius=r, min_separation=0, bayes=bayes,
                       boundary=boundary, p_detect=0.8, target_start=(0, 0),
                       uav_starts=((0, 0),) * u, uav_headings=(1,) * u)
    key = jax.random.PRNGKey(sum(case[:4]))
    tpm, off, pos, vh, vw, active = jax.jit(lambda key: padded_states(key, params, BATCH))(key)

    def both(tpm, off, pos, vh, vw, active):
        padded = params.replace(valid_height=vh, valid_width=vw, active=active)
        return dyn.diffuse_and_scan(tpm, off, pos, padded), kernels.diffuse_and_scan(tpm, off, pos, padded)

    model, fused = jax.jit(jax.vmap(both))(tpm, off, pos, vh, vw, active)
    for name, got, want in zip(("tpm", "off_mass", "up"), fused, model):
        np.testing.assert_allclose(got, want, rtol=32 * EPS, atol=8 * EPS, err_msg=name)
    # the model keeps the mass in the valid area and a masked UAV scans nothing
    area = (np.arange(h)[None, :, None] < vh[:, None, None]) & (np.arange(w)[None, None, :] < vw[:, None, None])
    assert np.all(np.asarray(model[0])[~area] == 0.0) and np.all(np.asarray(fused[0])[~area] == 0.0)
    assert np.all(np.asarray(model[2])[~np.asarray(active)] == 0.0)
    # real work: padding and masks drawn, scans that found mass
    assert np.any(vh < h) and np.any(vw < w) and not np.all(active)
    assert float(jnp.max(model[2])) > 0.01

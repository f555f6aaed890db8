"""env/kernels.py's fast forms against env/dynamics.py's plain model, on random states: equal for
the integer parts, to float32 rounding for the maps (a few ulps of a map's largest cell)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.env import EnvParams
from oc_mappo_jax.env import dynamics as dyn
from oc_mappo_jax.env import kernels

BATCH = 64
EPS = float(np.finfo(np.float32).eps)

# (height, width, num_uavs, sensor_radius, min_separation, bayes, boundary): sizes from a single
# UAV on a thin grid to four UAVs with wide footprints, every mode at least once
CASES = [
    (5, 7, 1, 1, 0, "exact", "reflect"),
    (8, 8, 3, 1, 2, "exact", "absorb"),
    (9, 6, 4, 2, 3, "exact", "reflect"),
    (8, 8, 3, 0, 1, "paper", "reflect"),
    (7, 10, 2, 1, 2, "paper", "absorb"),
]


def random_states(key, params: EnvParams, n: int):
    """n random (tpm, off_mass, pos, heading, actions, up): maps of spread-out and of peaked mass,
    UAVs anywhere (borders and overlapping footprints included)."""
    h, w, u = params.height, params.width, params.num_uavs
    k = jax.random.split(key, 7)
    logits = jax.random.normal(k[0], (n, h, w)) * jax.random.uniform(k[1], (n, 1, 1), maxval=6.0)
    mass = jax.nn.softmax(logits.reshape(n, -1), axis=-1).reshape(n, h, w)
    off = jax.random.uniform(k[2], (n,), maxval=0.3) if params.boundary == "absorb" else jnp.zeros(n)
    tpm = mass * (1.0 - off)[:, None, None]
    rows = jax.random.randint(k[3], (n, u), 0, h)
    cols = jax.random.randint(k[4], (n, u), 0, w)
    heading = jax.random.randint(k[5], (n, u), 0, 8)
    actions = jax.random.randint(k[6], (n, u), 0, 3)
    up = jax.random.uniform(key, (n, u), minval=-0.1, maxval=1.1)  # past both ends of the log's guard
    return tpm, off, jnp.stack([rows, cols], -1).astype(jnp.int32), heading, actions, up


@pytest.mark.parametrize("case", CASES, ids=lambda c: "x".join(map(str, c[:4])) + f"-{c[5]}-{c[6]}")
def test_kernels_equal_the_model(case):
    h, w, u, r, sep, bayes, boundary = case
    params = EnvParams(height=h, width=w, num_uavs=u, sensor_radius=r, min_separation=sep, bayes=bayes,
                       boundary=boundary, p_detect=0.8, target_start=(h // 2, w // 2),
                       uav_starts=((0, 0), (0, sep), (sep, 0), (sep, sep))[:u], uav_headings=(1,) * u)
    tpm, off, pos, heading, actions, up = random_states(jax.random.PRNGKey(sum(case[:5])), params, BATCH)

    def run(tpm, off, pos, heading, actions, up):
        out = {}
        for name, model in (("model", dyn), ("fast", kernels)):
            new_pos, new_heading = model.move(pos, heading, actions, params)
            out[name] = dict(
                belief=model.diffuse_and_scan(tpm, off, new_pos, params),
                pos=new_pos, heading=new_heading,
                avail=model.available_actions(pos, heading, params),
                breaches=model.separation_violations(new_pos, sep),
                log_miss=model.team_log_miss(up),
                delta=model.heading_delta(heading),
            )
        return out

    out = jax.jit(jax.vmap(run))(tpm, off, pos, heading, actions, up)
    model, fast = out["model"], out["fast"]
    for k in ("pos", "heading", "avail", "breaches", "delta"):
        np.testing.assert_array_equal(fast[k], model[k], err_msg=k)
    # maps (mass <= 1): float32 reordering of sums of a few hundred terms and a normaliser Z whose
    # relative rounding is ~eps / (1 - p); the two forms measure a few eps apart
    rtol, atol = 32 * EPS, 8 * EPS
    for name, got, want in zip(("tpm", "off_mass", "up"), fast["belief"], model["belief"]):
        np.testing.assert_allclose(got, want, rtol=rtol, atol=atol, err_msg=name)
    np.testing.assert_allclose(fast["log_miss"], model["log_miss"], rtol=rtol, atol=atol)
    # the comparison sees real work: the scan moved mass, and some UAVs found themselves too close
    assert float(jnp.max(model["belief"][2])) > 0.01
    if sep > 0 and u > 1:
        assert int(jnp.sum(model["breaches"])) > 0

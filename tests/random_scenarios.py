"""Random small scenarios for the tests that compare the JAX env with the NumPy reference, or a
vmapped batch of scenarios with its members one by one."""

import jax
import numpy as np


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
    return jax.tree.map(
        lambda *x: xp.stack([xp.asarray(v) for v in x]),
        *params_list,
        is_leaf=lambda x: isinstance(x, tuple),
    )

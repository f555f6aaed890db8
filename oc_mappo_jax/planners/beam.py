"""Beam search over joint actions on the exact belief: the best-known-plan yardstick.

    plan, p = beam_search(params, width=64)        # plan int32 [T, U], p = its predicted P

One scenario per call, jitted, vmappable over the scenario leaves of EnvParams like every planner.

Per step, every kept entry (a plan prefix, its map and its surviving mass S = P(no detection so
far)) is expanded by all 3^U joint actions. A child is unsafe if a UAV's action is unavailable or
the new cells break min_separation; unsafe children rank after every safe one (so the search never
stalls, and a plan breaks separation only where every continuation of every kept entry does). With
`merge`, of the children that end in the same UAV cells and headings (in UAV order) only the best
ranked is kept: the heuristic of the issue (two prefixes ending alike can still hold different
maps). The W best children become the next beam.

Ranking
-------
Lexicographic, with nothing to tune: first the child's surviving mass S' = S * prod_u (1 - up_u)
(the least first), computed from the parent's diffused map on the footprint blocks alone (the full
posterior is built only for the W children kept); then, among exact ties, the expected Chebyshev
distance from the (diffused) target to its nearest UAV (the least first). Ties are common, not
rare: every child ties before the first contact with the mass (outside its support the map is
exactly 0), and so do
the children that differ only in a UAV that sees no mass. Why the nearest UAV and not each UAV's
own distance: the mean of per-UAV distances pulls every UAV to the map's centre, the nearest
UAV's distance rewards covering the map between them. A float `pull` instead ranks by
S' + pull * distance (the issue's weighted form, kept to measure against; its best weight depends
on the scenario). docs/planners.md has the measurements.

Exactness: the kept children are stepped with the env's own move and diffuse_and_scan, so the plan
re-scored by `rollout` gives the same up values, and the reported P = 1 - prod(1 - up) equals
`detection_probability(rollout(params, plan))` up to the order of the float products.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..env import NUM_ACTIONS, EnvParams, initial_tpm
from ..env import dynamics as dyn
from ..env import kernels
from ..env.dynamics import joint_actions

_UNSAFE = 1e3  # per unsafe step, added to a child's rank: more than any safe rank (<= 1 + pull * grid size)
_DEAD = jnp.inf  # rank of a child of an empty beam slot


def check_width(width) -> int:
    if isinstance(width, bool) or not isinstance(width, (int, np.integer)) or width < 1:
        raise ValueError(f"beam: width must be a positive int, got {width!r}")
    return int(width)


def _cheb_to_cells(pos: jax.Array, h: int, w: int) -> jax.Array:
    """[..., H, W] Chebyshev distance from pos [..., 2] to every cell."""
    r = jnp.abs(jnp.arange(h)[:, None] - pos[..., 0, None, None])
    c = jnp.abs(jnp.arange(w)[None, :] - pos[..., 1, None, None])
    return jnp.maximum(r, c).astype(jnp.float32)


def _expand(tpm, off, pos, heading, params: EnvParams, joint):
    """One entry's children: up [J, U], new pos [J, U, 2], headings [J, U], safe [J] and the expected
    Chebyshev distance from the target (on the diffused map) to its nearest UAV [J]. The diffused
    map is shared by the J children, and only `up` of each child's scan is read, so the compiled
    program builds no child's posterior."""
    u_n = params.num_uavs
    _, cpos, chead, avail, breaches = dyn.joint_moves(pos, heading, params)  # [J, U, ...]
    safe = jnp.all(avail, axis=-1) & (breaches == 0)
    acts = jnp.arange(NUM_ACTIONS, dtype=jnp.int32)
    new_pos, _ = jax.vmap(lambda a: dyn.move(pos, heading, jnp.full((u_n,), a), params), out_axes=1)(acts)
    up = jax.vmap(lambda p: kernels.diffuse_and_scan(tpm, off, p, params)[2])(cpos)  # [J, U]
    # nearest-UAV distance: the 3U one-UAV distance fields, their mins by broadcasting over the
    # product of the UAVs' actions (joint_actions' order, UAV 0 the slowest), one mat-vec with the map
    diffused, _ = dyn.diffuse(tpm, params.boundary)
    fields = _cheb_to_cells(new_pos, params.height, params.width)  # [U, 3, H, W]
    nearest = fields[0]
    for u in range(1, u_n):
        nearest = jnp.minimum(nearest[:, None], fields[u][None]).reshape((-1,) + fields.shape[2:])
    dist = nearest.reshape(nearest.shape[0], -1) @ diffused.reshape(-1) / jnp.maximum(jnp.sum(diffused), 1e-30)
    return up, cpos, chead, safe, dist


def _dedup(rank, codes):
    """rank [N] with +inf on every child whose codes [N, K] equal a better-ranked child's."""
    n = rank.shape[0]
    order = jnp.lexsort((rank,) + tuple(codes[:, k] for k in reversed(range(codes.shape[1]))))
    sc = codes[order]
    same = jnp.concatenate([jnp.zeros(1, bool), jnp.all(sc[1:] == sc[:-1], axis=-1)])
    dup = jnp.zeros(n, bool).at[order].set(same)
    return jnp.where(dup, jnp.inf, rank)


@functools.partial(jax.jit, static_argnames=("width", "merge", "pull"))
def beam_search(params: EnvParams, width: int = 64, merge: bool = True, pull: float | None = None):
    """-> (plan int32 [T, U], predicted P []) of the best entry after T steps (module docstring).
    merge: one entry per set of UAV cells and headings; pull: None ranks lexicographically (surviving
    mass, then the nearest-UAV distance), a float by surviving mass + pull * distance."""
    width = check_width(width)
    u_n, t_n = params.num_uavs, params.max_steps
    joint = jnp.asarray(joint_actions(u_n))  # [J, U]
    j_n = joint.shape[0]
    tpm0, off0 = initial_tpm(params)
    pos0 = jnp.asarray(params.uav_starts, jnp.int32).reshape(u_n, 2)
    head0 = jnp.asarray(params.uav_headings, jnp.int32).reshape(u_n)
    rep = lambda x: jnp.broadcast_to(x, (width,) + x.shape)  # noqa: E731
    beam = {"tpm": rep(tpm0), "off": rep(off0), "pos": rep(pos0), "heading": rep(head0),
            "surv": jnp.ones(width, jnp.float32), "alive": jnp.arange(width) == 0,
            "unsafe": jnp.zeros(width, jnp.int32), "plan": jnp.zeros((width, t_n, u_n), jnp.int32)}

    def step(beam, t):
        up, cpos, chead, safe, dist = jax.vmap(lambda a, b, c, d: _expand(a, b, c, d, params, joint))(
            beam["tpm"], beam["off"], beam["pos"], beam["heading"])  # [W, J, ...]
        surv = beam["surv"][:, None] * jnp.prod(1.0 - jnp.clip(up, 0.0, 1.0), axis=-1)  # [W, J]
        rank = surv if pull is None else surv + pull * dist
        bad = beam["unsafe"][:, None] + (~safe).astype(jnp.int32)  # [W, J] unsafe steps of the child's plan
        rank = rank + _UNSAFE * bad
        rank = jnp.where(beam["alive"][:, None], rank, _DEAD).reshape(-1)
        if merge:
            cells = cpos[..., 0] * params.width + cpos[..., 1]
            rank = _dedup(rank, (cells * 8 + chead).reshape(width * j_n, u_n))
        if pull is None:  # lexicographic: least surviving mass, then the nearer mass
            idx = jnp.lexsort((dist.reshape(-1), rank))[:width]
            neg = -rank[idx]
        else:
            neg, idx = jax.lax.top_k(-rank, width)
        parent, a = idx // j_n, joint[idx % j_n]
        pos, heading = cpos.reshape(-1, u_n, 2)[idx], chead.reshape(-1, u_n)[idx]
        tpm, off, up_kept = jax.vmap(lambda m, o, p: kernels.diffuse_and_scan(m, o, p, params))(
            beam["tpm"][parent], beam["off"][parent], pos)
        new = {"tpm": tpm, "off": off, "pos": pos, "heading": heading,
               "surv": beam["surv"][parent] * jnp.prod(1.0 - jnp.clip(up_kept, 0.0, 1.0), axis=-1),
               "alive": jnp.isfinite(neg), "unsafe": bad.reshape(-1)[idx],
               "plan": beam["plan"][parent].at[:, t].set(a)}
        return new, None

    beam, _ = jax.lax.scan(step, beam, jnp.arange(t_n))
    # the fewest unsafe steps first (0 wherever a safe plan was kept), then the least surviving mass
    best = jnp.argmin(jnp.where(beam["alive"], beam["surv"] + _UNSAFE * beam["unsafe"], jnp.inf))
    return beam["plan"][best], 1.0 - beam["surv"][best]


@functools.partial(jax.jit, static_argnames=("width", "merge", "pull", "batch_size"))
def beam_search_batch(params: EnvParams, width: int = 64, merge: bool = True, pull: float | None = None,
                      batch_size: int = 8):
    """`beam_search` of every scenario of params [S] (scenario leaves with a leading axis) -> plans
    [S, T, U], P [S]: vmapped `batch_size` scenarios at a time (lax.map), since a vmap of all S
    would hold S times every step's children at once."""
    return jax.lax.map(lambda p: beam_search(p, width, merge, pull), params, batch_size=batch_size)

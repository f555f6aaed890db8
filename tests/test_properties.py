"""Invariants of the JAX env, by hypothesis. Static shapes are fixed per test (one compile each);
hypothesis draws the scenario leaves and the plans, which the jitted functions take as arguments."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from oc_mappo_jax.env import EnvParams, move, reset, separation_violations, step_state
from oc_mappo_jax.reference import np_available_actions, np_move, np_separation_violations

H, W, U, T = 8, 9, 3, 15
SETTINGS = settings(max_examples=25, deadline=None)


def static(**kw):
    d = dict(height=H, width=W, num_uavs=U, sensor_radius=1, min_separation=1, max_steps=T)
    d.update(kw)
    return d


@st.composite
def scenarios(draw, **static_kw):
    """EnvParams with the given static fields and random, valid scenario leaves."""
    s = static(**static_kw)
    h, w, u = s["height"], s["width"], s["num_uavs"]
    cell = st.tuples(st.integers(0, h - 1), st.integers(0, w - 1))
    starts = draw(st.lists(cell, min_size=u, max_size=u, unique=True))
    sep = s["min_separation"]
    assume(all(max(abs(a[0] - b[0]), abs(a[1] - b[1])) >= sep for a, b in itertools.combinations(starts, 2)))
    return EnvParams(
        **s,
        target_start=draw(cell),
        time_since_lost=draw(st.integers(0, 3)),
        uav_starts=tuple(starts),
        uav_headings=tuple(draw(st.lists(st.integers(0, 7), min_size=u, max_size=u))),
        p_detect=draw(st.floats(0.05, 0.99)),
    )


def plans(u=U, t=T):
    return st.lists(st.lists(st.integers(0, 2), min_size=u, max_size=u), min_size=t, max_size=t).map(
        lambda a: jnp.asarray(a, jnp.int32)
    )


@jax.jit
def episode(params, actions):
    """Reset + scan of step_state: per step tpm [T+1, H, W], off_mass [T+1], pos [T+1, U, 2]."""
    key = jax.random.PRNGKey(0)
    _, s0 = reset(key, params)

    def body(s, a):
        s, *_ = step_state(key, s, a, params)
        return s, (s.tpm, s.off_mass, s.pos)

    _, (tpm, off, pos) = jax.lax.scan(body, s0, actions)
    cat = lambda a, b: jnp.concatenate([a[None], b])  # noqa: E731
    return cat(s0.tpm, tpm), cat(s0.off_mass, off), cat(s0.pos, pos)


@SETTINGS
@given(scenarios(boundary="reflect", bayes="exact"), plans())
def test_mass_conserved_reflect_exact(params, actions):
    tpm, off, _ = episode(params, actions)
    np.testing.assert_allclose(tpm.sum((1, 2)), 1.0, atol=1e-5)
    np.testing.assert_array_equal(off, 0.0)
    assert float(tpm.min()) >= 0.0


@SETTINGS
@given(scenarios(boundary="absorb", bayes="exact"), plans())
def test_mass_plus_off_grid_is_one_absorb_exact(params, actions):
    tpm, off, _ = episode(params, actions)
    np.testing.assert_allclose(tpm.sum((1, 2)) + off, 1.0, atol=1e-5)
    assert float(off.min()) >= 0.0 and float(tpm.min()) >= 0.0


@SETTINGS
@given(st.sampled_from(["reflect", "absorb"]).flatmap(lambda b: scenarios(boundary=b, bayes="paper")), plans())
def test_tpm_never_negative_and_uavs_on_grid(params, actions):
    tpm, _, pos = episode(params, actions)
    assert bool(jnp.all(jnp.isfinite(tpm))) and float(tpm.min()) >= 0.0
    assert np.all((pos[..., 0] >= 0) & (pos[..., 0] < H) & (pos[..., 1] >= 0) & (pos[..., 1] < W))
    # one move is at most one cell along each axis
    assert int(jnp.abs(jnp.diff(pos, axis=0)).max()) <= 1


# ------------------------------------------------------------------------------------ headings
HEAD_PARAMS = {ts: EnvParams(height=20, width=20, num_uavs=1, sensor_radius=0, turn_steps=ts,
                             target_start=(5, 5), uav_starts=((10, 10),), uav_headings=(0,))
               for ts in (1, 2, 3)}
move_j = jax.jit(move)


@SETTINGS
@given(st.integers(0, 7), st.sampled_from([1, 2, 3]))
def test_left_then_right_is_identity(k, ts):
    params = HEAD_PARAMS[ts]
    pos, head = jnp.array([[10, 10]]), jnp.array([k])
    pos1, head1 = move_j(pos, head, jnp.array([0]), params)
    assert int(head1[0]) == (k + ts) % 8  # left adds turn_steps
    _, head2 = move_j(pos1, head1, jnp.array([2]), params)
    assert int(head2[0]) == k
    _, head_r = move_j(pos, head, jnp.array([2]), params)
    assert int(head_r[0]) == (k - ts) % 8  # right subtracts it
    _, head_s = move_j(pos, head, jnp.array([1]), params)
    assert int(head_s[0]) == k


@pytest.mark.parametrize("k", range(8))
def test_eight_lefts_is_identity(k):
    """turn_steps 1: eight left turns go once round the compass and trace a closed octagon."""
    params = HEAD_PARAMS[1]
    pos, head = jnp.array([[10, 10]]), jnp.array([k])
    for _ in range(8):
        pos, head = move_j(pos, head, jnp.array([0]), params)
    assert int(head[0]) == k
    np.testing.assert_array_equal(pos, [[10, 10]])


def test_heading_deltas():
    """k = 0 east (0, +1), 1 north-east (+1, +1), 2 north (+1, 0), ... counter-clockwise, row up."""
    params = HEAD_PARAMS[1]
    want = [(0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)]
    for k, d in enumerate(want):
        pos, head = move_j(jnp.array([[10, 10]]), jnp.array([k]), jnp.array([1]), params)
        assert int(head[0]) == k
        assert tuple(np.asarray(pos[0]) - 10) == d, k


# ---------------------------------------------------------------------------------- separation
sep_j = jax.jit(separation_violations, static_argnums=1)


@SETTINGS
@given(st.lists(st.tuples(st.integers(0, 9), st.integers(0, 9)), min_size=1, max_size=6), st.integers(0, 4))
def test_separation_counts_brute_force(pos, min_sep):
    want = sum(
        max(abs(a[0] - b[0]), abs(a[1] - b[1])) < min_sep for a, b in itertools.combinations(pos, 2)
    )
    assert int(sep_j(jnp.asarray(pos, jnp.int32), min_sep)) == want


# ---------------------------------------------------------------------------------- edge case
def test_certain_detection_stays_finite():
    """p_detect=1 with the whole mass under a footprint: detection is certain (up = 1), and the
    undefined no-detection posterior keeps the unscanned map instead of 0 / 0."""
    params = EnvParams(height=5, width=5, num_uavs=1, sensor_radius=1, min_separation=0, p_detect=1.0,
                       target_start=(2, 2), uav_starts=((2, 1),), uav_headings=(0,))
    tpm, _, _ = episode(params, jnp.ones((3, 1), jnp.int32))
    assert bool(jnp.all(jnp.isfinite(tpm)))


# ---------------------------------------------------------------------------------- the shield
SHIELD = static(min_separation=2, separation="shield")


@jax.jit
def _shielded_step(params, state_pos, state_heading, a):
    _, s0 = reset(jax.random.PRNGKey(0), params)
    s0 = s0.replace(pos=state_pos, heading=state_heading)
    s1, _, _, _, info = step_state(jax.random.PRNGKey(0), s0, a, params)
    return s1.pos, info["violations"], info["shielded"], info["actions"]


@SETTINGS
@given(scenarios(**SHIELD), st.lists(st.tuples(st.integers(0, H - 1), st.integers(0, W - 1)), min_size=U, max_size=U),
       st.lists(st.integers(0, 7), min_size=U, max_size=U), st.lists(st.integers(0, 2), min_size=U, max_size=U))
def test_shielded_step_never_breaks_separation_when_it_can_be_kept(params, pos, heads, a):
    """From any UAV state (crowded ones included), a shielded step breaks separation only when every
    joint action whose changed UAVs take available actions would (checked by brute force), and it
    changes the proposal only where the proposal breaks it."""
    pos, heads, a = (np.asarray(x) for x in (pos, heads, a))
    _, violations, shielded, flown = _shielded_step(params, *(jnp.asarray(x, jnp.int32) for x in (pos, heads, a)))
    avail = np_available_actions(pos, heads, params)
    breaks = lambda b: np_separation_violations(np_move(pos, heads, b, params)[0], 2)  # noqa: E731
    possible = any(breaks(b) == 0 for b in itertools.product(range(3), repeat=U)
                   if all(b[u] == a[u] or avail[u, b[u]] for u in range(U)))
    if possible:
        assert int(violations) == 0
    assert bool(shielded) == (breaks(a) > 0 and possible)
    if not bool(shielded):
        np.testing.assert_array_equal(flown, a)
    else:  # the nearest: no safe allowed joint action changes fewer UAVs
        n_changed = int(np.sum(np.asarray(flown) != a))
        assert n_changed == min(int(np.sum(np.asarray(b) != a)) for b in itertools.product(range(3), repeat=U)
                                if breaks(b) == 0 and all(b[u] == a[u] or avail[u, b[u]] for u in range(U)))


AHEAD = static(min_separation=2, separation="shield-ahead")


@SETTINGS
@given(scenarios(**AHEAD), st.lists(st.tuples(st.integers(0, H - 1), st.integers(0, W - 1)), min_size=U, max_size=U),
       st.lists(st.integers(0, 7), min_size=U, max_size=U), st.lists(st.integers(0, 2), min_size=U, max_size=U))
def test_shield_ahead_breaks_separation_only_when_nothing_is_safe(params, pos, heads, a):
    """"shield-ahead", from any UAV state: a step breaks separation only when every joint action
    would, the border clip included; it flies into a dead end (a state where every joint action
    breaks it) only when every safe one leads into one; and it keeps the proposal where that is safe
    and no dead end (brute force over the 3^U joint actions and their 3^U successors)."""
    pos, heads, a = (np.asarray(x) for x in (pos, heads, a))
    _, violations, shielded, flown = _shielded_step(params, *(jnp.asarray(x, jnp.int32) for x in (pos, heads, a)))
    joint = list(itertools.product(range(3), repeat=U))

    def breaks(p, h, b):
        return np_separation_violations(np_move(p, h, b, params)[0], 2) > 0

    def dead_end(b):
        p1, h1 = np_move(pos, heads, b, params)
        return all(breaks(p1, h1, c) for c in joint)

    safe = [b for b in joint if not breaks(pos, heads, b)]
    assert (int(violations) > 0) == (not safe)
    if safe and any(not dead_end(b) for b in safe):
        assert not dead_end(tuple(int(x) for x in flown))
    if not breaks(pos, heads, a) and not dead_end(tuple(a)):
        assert not bool(shielded)
        np.testing.assert_array_equal(flown, a)
    assert bool(shielded) == bool(np.any(np.asarray(flown) != a))

"""The lookahead over a critic: K = 0 is the policy's argmax; K = 1 over every joint action is the
best reward + gamma * V, computed here by brute force; it never flies an unsafe joint action where a
safe one exists, even when its policy and critic prefer the unsafe one. (The CLI's plumbing of a
run's networks, `oc-mappo eval --run --lookahead`, is measured by experiments/planning.py.)"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from oc_mappo_jax.env import EnvParams, EnvState, rollout, step_state
from oc_mappo_jax.env import dynamics as dyn
from oc_mappo_jax.evaluate import actor_policy
from oc_mappo_jax.env.dynamics import joint_actions
from oc_mappo_jax.planners.lookahead import lookahead_policy

ENV = EnvParams(height=8, width=8, num_uavs=2, max_steps=8, target_start=(5, 4), uav_starts=((3, 2), (3, 5)),
                uav_headings=(0, 0))
GAMMA = 0.9


# Small stand-ins for the trained networks, with parameters (the lookahead takes any such
# functions; their compiles cost a fraction of the conv networks'): masked logits that vary with
# the state, and a value that depends on the map and the UAV cells.
def LOGITS(w, state):
    raw = jnp.sin(w[0] * state.pos[:, :1] + w[1] * state.pos[:, 1:] + w[2] * state.heading[:, None] + jnp.arange(3))
    return jnp.where(dyn.available_actions(state.pos, state.heading, ENV), raw, -jnp.inf)


def VALUE(c, state):
    rows = jnp.arange(ENV.height)[:, None, None]
    cols = jnp.arange(ENV.width)[None, :, None]
    d = jnp.maximum(jnp.abs(rows - state.pos[:, 0]), jnp.abs(cols - state.pos[:, 1])).min(-1)  # [H, W]
    return c[0] * jnp.sum(state.tpm * jnp.exp(-d / c[1])) + c[2] * state.t


ARGS = (jnp.array([1.3, -0.7, 2.1]), jnp.array([20.0, 2.0, 0.1]), jnp.float32(GAMMA))


def _states():
    """The states along a fixed plan, both UAVs circling left through the mass (a rollout: no network)."""
    plan = jnp.zeros((ENV.max_steps, 2), jnp.int32)
    traj = rollout(ENV, plan)
    n = ENV.max_steps
    return EnvState(tpm=traj.tpm[:-1], off_mass=jnp.zeros(n), pos=traj.pos[:-1], heading=traj.heading[:-1],
                    t=jnp.arange(n), target=jnp.zeros((n, 2), jnp.int32))


def test_k0_is_the_argmax_and_k1_is_the_brute_force_best():
    joint = jnp.asarray(joint_actions(2))
    key = jax.random.PRNGKey(0)

    def brute(state):
        """argmax over safe joint actions of r + gamma * V(next), ties to the likelier."""
        logp = jax.nn.log_softmax(LOGITS(ARGS[0], state), -1)

        def one(a):
            nxt, r, _, _, _ = step_state(key, state, a, ENV)
            v = jnp.where(nxt.t < ENV.max_steps, VALUE(ARGS[1], nxt), 0.0)
            ok = jnp.all(dyn.available_actions(state.pos, state.heading, ENV)[jnp.arange(2), a])
            ok = ok & (dyn.separation_violations(nxt.pos, ENV.min_separation) == 0)
            return jnp.where(ok, r + GAMMA * v, -jnp.inf), logp[0, a[0]] + logp[1, a[1]]

        score, lp = jax.vmap(one)(joint)
        return joint[jnp.argmax(jnp.where(score == jnp.max(score), lp, -jnp.inf))], jnp.isfinite(jnp.max(score))

    def decide(state):
        k0 = lookahead_policy(LOGITS, VALUE, ARGS, k=0)(key, state, ENV)
        k1 = lookahead_policy(LOGITS, VALUE, ARGS, k=1, candidates=0)(key, state, ENV)
        return k0, actor_policy(LOGITS, ARGS[0], True)(key, state, ENV), k1, *brute(state)

    k0, argmax, k1, want, any_safe = (np.asarray(x) for x in jax.jit(jax.vmap(decide))(_states()))
    assert any_safe.all()
    np.testing.assert_array_equal(k0, argmax)
    np.testing.assert_array_equal(k1, want)
    assert not np.array_equal(k1, argmax)  # the lookahead changed some decision


def test_never_unsafe_where_a_safe_joint_action_exists():
    # UAVs 3 cells apart flying at each other: straight-straight closes them to 1 < min_separation 2,
    # and both the (hand-written) policy and critic prefer it
    state = EnvState(tpm=jnp.full((8, 8), 1 / 64), off_mass=jnp.zeros(()), pos=jnp.array([[4, 2], [4, 5]]),
                     heading=jnp.array([0, 4]), t=jnp.zeros((), jnp.int32), target=jnp.zeros(2, jnp.int32))

    def logits(_, s):
        return jnp.array([[0.0, 3.0, 0.0]] * 2)

    def value(_, s):
        return -100.0 * jnp.max(jnp.abs(s.pos[0] - s.pos[1])).astype(jnp.float32)

    def unsafe(a):
        pos, _ = dyn.move(state.pos, state.heading, a, ENV)
        return int(dyn.separation_violations(pos, ENV.min_separation)) > 0

    assert unsafe(jnp.array([1, 1]))  # the policy's argmax and the critic's favourite
    picks = jax.jit(lambda s: [lookahead_policy(logits, value, (None, None, GAMMA), k=k, candidates=m)(
        jax.random.PRNGKey(0), s, ENV) for k, m in ((1, 1), (1, 0))])(state)
    for a in picks:
        assert not unsafe(a), picks


def test_a_proposed_joint_action_is_one_more_candidate_flown_only_where_it_scores_higher():
    key = jax.random.PRNGKey(0)

    def proposer(_, s, params):  # any policy will do: a joint action that changes along the states
        return jnp.stack([s.t % 3, (s.t + 1) % 3]).astype(jnp.int32)

    def score(state, a):
        nxt, r, _, _, _ = step_state(key, state, a, ENV)
        v = jnp.where(nxt.t < ENV.max_steps, VALUE(ARGS[1], nxt), 0.0)
        ok = jnp.all(dyn.available_actions(state.pos, state.heading, ENV)[jnp.arange(2), a])
        ok = ok & (dyn.separation_violations(nxt.pos, ENV.min_separation) == 0)
        return jnp.where(ok, r + GAMMA * v, -jnp.inf)

    def decide(state):
        own = lookahead_policy(LOGITS, VALUE, ARGS, k=1, candidates=1)(key, state, ENV)  # its one candidate
        both = lookahead_policy(LOGITS, VALUE, ARGS, k=1, candidates=1, propose=proposer)(key, state, ENV)
        b = proposer(key, state, ENV)
        return own, both, b, score(state, own), score(state, b)

    own, both, b, s_own, s_b = (np.asarray(x) for x in jax.jit(jax.vmap(decide))(_states()))
    want = np.where((s_b > s_own)[:, None], b, own)  # ties: the policy's
    np.testing.assert_array_equal(both, want)
    assert (s_b > s_own).any() and (s_b <= s_own).any()  # both kinds of decision happen here

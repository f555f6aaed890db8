"""The lookahead over a critic: K = 0 is the policy's argmax; K = 1 over every joint action is the
best reward + gamma * V, computed here by brute force; it never flies an unsafe joint action where a
safe one exists, even when its critic prefers the unsafe one."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from oc_mappo_jax.agents.config import TrainConfig
from oc_mappo_jax.agents.mappo import make_policy_fns, network_inputs
from oc_mappo_jax.env import EnvParams, EnvState, reset, rollout, step_state
from oc_mappo_jax.env import dynamics as dyn
from oc_mappo_jax.evaluate import actor_policy
from oc_mappo_jax.planners.beam import joint_actions
from oc_mappo_jax.planners.lookahead import lookahead_policy

ENV = EnvParams(height=8, width=8, num_uavs=2, max_steps=8, target_start=(5, 4), uav_starts=((3, 2), (3, 5)),
                uav_headings=(0, 0))
CONFIG = TrainConfig(env=ENV, conv_features=(8, 8), conv_patches=(2, 2), hidden=16)
ACTOR, CRITIC, LOGITS, VALUE = make_policy_fns(CONFIG)
GAMMA = 0.9


def _args(seed: int):
    k_a, k_c = jax.random.split(jax.random.PRNGKey(seed))
    actor_in, critic_in = network_inputs(CONFIG)
    _, s0 = reset(k_a, ENV)
    return ACTOR.init(k_a, *actor_in(s0)), CRITIC.init(k_c, critic_in(s0)), jnp.float32(GAMMA)


ARGS = _args(1)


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
        jax.random.PRNGKey(0), s, ENV) for k, m in ((1, 1), (1, 0), (2, 3))])(state)
    for a in picks:
        assert not unsafe(a), picks

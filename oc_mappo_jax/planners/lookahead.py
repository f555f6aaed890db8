"""A trained policy sharpened at decision time by a lookahead over its own critic.

    policy = lookahead_policy(logits_fn, value_fn, (actor_params, critic_params, gamma), k=2, candidates=9)

`policy(key, state, params) -> actions [U]`, the planners' interface (pure, jittable, vmappable).
`logits_fn(actor_params, state) -> masked logits [U, 3]` and `value_fn(critic_params, state) -> V`
are the trained networks' functions on one environment (agents/mappo.make_policy_fns); they come in
as arguments, so this module depends on the env alone.

At each step, with K = k >= 1:
- the candidates: the M = `candidates` likeliest joint actions under the policy (the per-UAV
  logits are independent, so a joint action's log-probability is the sum of its UAVs'), all 3^U
  with M = 0. Safe joint actions (every UAV's action available, the new cells keep min_separation)
  come before unsafe ones, so the candidates hold a safe one whenever one exists; with `propose`,
  another policy (e.g. the greedy planner), its joint action joins them as candidate M + 1;
- each candidate is rolled on the exact model for K steps: the candidate first, then the policy's
  argmax, and scored by its OC rewards (separation penalties included) discounted by gamma, plus
  gamma^K times the critic's value of the state reached (0 once the episode's last step is done:
  the value after the end is 0, as the trainer's GAE has it);
- the best safe candidate is flown (ties: the likelier; an unsafe one only if none is safe).
K = 0 is the policy's argmax itself, unchanged (no lookahead).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..env import NUM_ACTIONS, step_state
from ..env import dynamics as dyn

_UNSAFE = 1e6  # taken off an unsafe candidate's score: more than any return


def check_lookahead(k, candidates, num_uavs: int) -> tuple[int, int]:
    """-> (k, M) with M = 0 read as every joint action. One-line ValueError naming the flag."""
    if isinstance(k, bool) or not isinstance(k, int) or k < 0:
        raise ValueError(f"--lookahead: must be an int >= 0 (steps rolled per candidate), got {k!r}")
    j = NUM_ACTIONS**num_uavs
    if isinstance(candidates, bool) or not isinstance(candidates, int) or not 0 <= candidates <= j:
        raise ValueError(f"--candidates: must be 0 (all {j} joint actions) .. {j}, got {candidates!r}")
    return k, candidates or j


def lookahead_policy(logits_fn, value_fn, args, *, k: int, candidates: int = 0, propose=None):
    """The policy of the module docstring; args = (actor_params, critic_params, gamma); `propose`:
    a policy(key, state, params) -> actions [U] whose joint action is one more candidate."""
    actor_params, critic_params, gamma = args
    check_lookahead(k, 0, 1)

    def argmax(state):
        return jnp.argmax(logits_fn(actor_params, state), -1).astype(jnp.int32)

    if k == 0:
        return lambda key, state, params: argmax(state)

    def policy(key, state, params):
        u_n = params.num_uavs
        _, m = check_lookahead(k, candidates, u_n)
        joint, _, _, avail, breaches = dyn.joint_moves(state.pos, state.heading, params)  # [J, U], ...
        oc = params.replace(reward_mode="oc") if params.reward_mode != "oc" else params
        logp = jax.nn.log_softmax(logits_fn(actor_params, state), -1)  # [U, 3], -inf where masked
        uix = jnp.arange(u_n)
        jl = jnp.sum(logp[uix, joint], -1)  # [J]
        safe = jnp.all(avail, -1) & (breaches == 0)
        idx = jnp.lexsort((-jl, ~safe))[:m]  # safe first, then the likeliest (stable: ties keep index order)
        if propose is not None:
            proposed = propose(key, state, params)
            idx = jnp.append(idx, jnp.argmax(jnp.all(joint == proposed, -1)))  # last: ties go to the policy's
        cand = joint[idx]

        def score(first):
            s1, r1, _, _, _ = step_state(key, state, first, oc)  # the policy is asked only while t < T

            def body(carry, i):
                s, total, live = carry
                s2, r, _, _, _ = step_state(key, s, argmax(s), oc)
                total = total + jnp.where(live, gamma**i * r, 0.0)
                return (s2, total, live & (s2.t < params.max_steps)), None

            (s_k, total, live), _ = jax.lax.scan(body, (s1, r1, s1.t < params.max_steps), jnp.arange(1, k))
            return total + jnp.where(live, gamma**k * value_fn(critic_params, s_k), 0.0)

        value = jax.vmap(score)(cand) + jnp.where(safe[idx], 0.0, -_UNSAFE)
        return cand[jnp.argmax(value)]

    return policy

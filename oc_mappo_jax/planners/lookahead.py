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

K = "end" is the rollout algorithm: each candidate is rolled to the episode's end and scored by the
objective itself, undiscounted and with no critic: the OC rewards' sum -scale * log(1 - P) of the
steps left, less the penalties of the breaches flown (not of the proposals the shield turned away).
Over every joint action (M = 0), the policy it makes never scores below its own argmax on any
scenario: the argmax's next joint action is one of the candidates, and its score is exact, since
the model and the policy are deterministic. It costs 3^U times the steps left per decision.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..env import NUM_ACTIONS, step_state
from ..env import dynamics as dyn

_UNSAFE = 1e6  # taken off an unsafe candidate's score: more than any return


def check_lookahead(k, candidates, num_uavs: int) -> tuple[int | str, int]:
    """-> (k, M) with M = 0 read as every joint action. One-line ValueError naming the flag."""
    if k != "end" and (isinstance(k, bool) or not isinstance(k, int) or k < 0):
        raise ValueError(f"--lookahead: must be an int >= 0 (steps rolled per candidate) or 'end', got {k!r}")
    j = NUM_ACTIONS**num_uavs
    if isinstance(candidates, bool) or not isinstance(candidates, int) or not 0 <= candidates <= j:
        raise ValueError(f"--candidates: must be 0 (all {j} joint actions) .. {j}, got {candidates!r}")
    return k, candidates or j


def lookahead_policy(logits_fn, value_fn, args, *, k: int | str, candidates: int = 0, propose=None):
    """The policy of the module docstring; args = (actor_params, critic_params, gamma) (k = "end"
    reads neither the critic nor gamma); `propose`: a policy(key, state, params) -> actions [U]
    whose joint action is one more candidate."""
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

        to_end = k == "end"
        steps, g = (params.max_steps, 1.0) if to_end else (k, gamma)

        def gain(r, info):  # what one step adds to a candidate's score
            if not to_end:
                return r
            return -oc.reward_scale * info["log_miss"] - oc.separation_penalty * info["violations"]

        def score(first):
            s1, r1, _, _, info1 = step_state(key, state, first, oc)  # the policy is asked only while t < T

            def body(carry):
                s, total, live, i = carry
                s2, r, _, _, info = step_state(key, s, argmax(s), oc)
                total = total + jnp.where(live, g**i * gain(r, info), 0.0)
                return s2, total, live & (s2.t < params.max_steps), i + 1

            # stops at the episode's end: a rollout to the end costs the steps left, not K
            s_k, total, live, _ = jax.lax.while_loop(lambda c: c[2] & (c[3] < steps), body,
                                                     (s1, gain(r1, info1), s1.t < params.max_steps, jnp.int32(1)))
            if to_end:
                return total
            return total + jnp.where(live, g**k * value_fn(critic_params, s_k), 0.0)

        value = jax.vmap(score)(cand) + jnp.where(safe[idx], 0.0, -_UNSAFE)
        return cand[jnp.argmax(value)]

    return policy

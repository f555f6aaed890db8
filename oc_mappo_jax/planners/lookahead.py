"""A trained policy sharpened at decision time by a lookahead over its own critic.

    policy = lookahead_policy(logits_fn, value_fn, (actor_params, critic_params, gamma), k=2, candidates=9)

`policy(key, state, params) -> actions [U]`, the planners' interface (pure, jittable, vmappable).
`logits_fn(actor_params, state, params) -> masked logits [U, 3]` and `value_fn(critic_params, state,
params) -> V` are the trained networks' functions on one environment (agents/mappo.make_policy_fns),
told the env they fly (a fleet policy flies any size); they come in as arguments, so this module
depends on the env alone.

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

K = "end-by-agent" is the rollout algorithm agent by agent (Bertsekas, "Multiagent reinforcement
learning: rollout and policy iteration", IEEE/CAA JAS 2021): the UAVs choose in turn, UAV u trying
its 3 actions with UAVs 0..u-1 on their choices and u+1.. on the policy's argmax, each candidate
rolled to the end and scored as above (an unsafe one last); it keeps the policy's action on a tie.
The joint action it starts from, the argmax, is UAV 0's candidate for its own action, and each
UAV's winner is the next UAV's candidate for its action, so the scores only rise from UAV to UAV
and each stage rolls the 2 other actions: 2 + 2U rollouts per decision (8 for 3 UAVs, against
27). One more candidate is the argmax's joint action as the shield flies it: under a shield
the argmax's own proposal may be unsafe, scored last, while the shield flies a safe one, and
only with that one among the candidates is the policy it makes never below its argmax (the same
argument as above). The chosen joint action is the better of the last stage's and that one (ties:
the last stage's); `propose` adds its joint action there too. With `with_values`, the policy
also returns each UAV's stage scores [U, 3] in action order (UAV u's 3 actions with UAVs 0..u-1 on
their choices and u+1.. on the argmax, an unsafe one less _UNSAFE): the values a student can learn
softly (training/improve.py).

What `--lookahead end` flies (`resolve_end`): the rollout over every joint action up to
JOINT_UP_TO = 3 UAVs (27 rollouts a decision for the paper's fleet), agent by agent above (10 for
4 UAVs against 81, 12 for 5 against 243), unless --candidates picks joint actions; "end-joint" is
every joint action whatever the fleet.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..env import NUM_ACTIONS, step_state
from ..env import dynamics as dyn

_UNSAFE = 1e6  # taken off an unsafe candidate's score: more than any return
BY_AGENT = "end-by-agent"  # k: the rollout to the end, agent by agent
JOINT = "end-joint"  # --lookahead: the rollout to the end over every joint action, whatever the fleet
JOINT_UP_TO = 3  # --lookahead end: over every joint action up to this many UAVs, agent by agent above


def resolve_end(k, candidates, num_uavs: int):
    """--lookahead's value as lookahead_policy takes it: "end" is the rollout over every joint action
    up to JOINT_UP_TO UAVs and agent by agent above (where --candidates is 0: picked joint actions
    are rolled as given); "end-joint" is "end" over every joint action; anything else unchanged."""
    if k == JOINT:
        return "end"
    if k == "end" and num_uavs > JOINT_UP_TO and candidates == 0:
        return BY_AGENT
    return k


def check_lookahead(k, candidates, num_uavs: int) -> tuple[int | str, int]:
    """-> (k, M) with M = 0 read as every joint action (for "end-by-agent", M is its 2 + 2U joint
    actions rolled per decision). One-line ValueError naming the flag."""
    if k == BY_AGENT:
        rolled = 2 + 2 * num_uavs
        if candidates not in (0, rolled) or isinstance(candidates, bool):  # its own count reads back unchanged
            raise ValueError(f"--candidates: {BY_AGENT} chooses its own candidates (3 actions per UAV in turn); "
                             f"give 0, got {candidates!r}")
        return k, rolled
    if k != "end" and (isinstance(k, bool) or not isinstance(k, int) or k < 0):
        raise ValueError(f"--lookahead: must be an int >= 0 (steps rolled per candidate), 'end' or '{BY_AGENT}', "
                         f"got {k!r}")
    j = NUM_ACTIONS**num_uavs
    if isinstance(candidates, bool) or not isinstance(candidates, int) or not 0 <= candidates <= j:
        raise ValueError(f"--candidates: must be 0 (all {j} joint actions) .. {j}, got {candidates!r}")
    return k, candidates or j


def lookahead_policy(logits_fn, value_fn, args, *, k: int | str, candidates: int = 0, propose=None,
                     with_values: bool = False):
    """The policy of the module docstring; args = (actor_params, critic_params, gamma) (k = "end"
    reads neither the critic nor gamma, nor does "end-by-agent"); `propose`: a policy(key, state,
    params) -> actions [U] whose joint action is one more candidate. with_values ("end-by-agent"
    only): the policy returns (actions [U], the UAVs' stage scores [U, 3])."""
    actor_params, critic_params, gamma = args
    check_lookahead(k, 0, 1)
    if with_values and k != BY_AGENT:
        raise ValueError(f"with_values: the per-UAV scores are {BY_AGENT}'s stages, not --lookahead {k!r}'s")

    def argmax(state, params):
        return jnp.argmax(logits_fn(actor_params, state, params), -1).astype(jnp.int32)

    if k == 0:
        return lambda key, state, params: argmax(state, params)

    def policy(key, state, params):
        u_n = params.num_uavs
        _, m = check_lookahead(k, candidates, u_n)
        oc = params.replace(reward_mode="oc") if params.reward_mode != "oc" else params
        to_end = k in ("end", BY_AGENT)
        horizon = dyn.episode_length(params)  # max_steps, or a padded env's own horizon
        steps, g = (horizon, 1.0) if to_end else (k, gamma)

        def gain(r, info):  # what one step adds to a candidate's score
            if not to_end:
                return r
            return -oc.reward_scale * info["log_miss"] - oc.separation_penalty * info["violations"]

        def score(first):
            s1, r1, _, _, info1 = step_state(key, state, first, oc)  # the policy is asked only while t < T

            def body(carry):
                s, total, live, i = carry
                s2, r, _, _, info = step_state(key, s, argmax(s, params), oc)
                total = total + jnp.where(live, g**i * gain(r, info), 0.0)
                return s2, total, live & (s2.t < horizon), i + 1

            # stops at the episode's end: a rollout to the end costs the steps left, not K
            s_k, total, live, _ = jax.lax.while_loop(lambda c: c[2] & (c[3] < steps), body,
                                                     (s1, gain(r1, info1), s1.t < horizon, jnp.int32(1)))
            if to_end:
                return total
            return total + jnp.where(live, g**k * value_fn(critic_params, s_k, params), 0.0)

        if k == BY_AGENT:
            proposed = None if propose is None else propose(key, state, params)
            action, values = _by_agent(score, argmax(state, params), state, params, proposed)
            return (action, values) if with_values else action

        joint, _, _, avail, breaches = dyn.joint_moves(state.pos, state.heading, params)  # [J, U], ...
        logp = jax.nn.log_softmax(logits_fn(actor_params, state, params), -1)  # [U, 3], -inf where masked
        jl = jnp.sum(logp[jnp.arange(u_n), joint], -1)  # [J]
        safe = jnp.all(avail, -1) & (breaches == 0)
        idx = jnp.lexsort((-jl, ~safe))[:m]  # safe first, then the likeliest (stable: ties keep index order)
        if propose is not None:
            proposed = propose(key, state, params)
            idx = jnp.append(idx, jnp.argmax(jnp.all(joint == proposed, -1)))  # last: ties go to the policy's
        cand = joint[idx]
        value = jax.vmap(score)(cand) + jnp.where(safe[idx], 0.0, -_UNSAFE)
        return cand[jnp.argmax(value)]

    return policy


def _by_agent(score, base, state, params, proposed=None):
    """The agent-by-agent choice of the module docstring: `score(joint action) -> its rollout's
    objective`, `base` the policy's argmax [U]. -> (the joint action [U], each UAV's stage scores
    [U, 3] in action order)."""
    avail = dyn.available_actions(state.pos, state.heading, params)  # [U, 3]
    uix = jnp.arange(params.num_uavs)

    def value(a):  # the rollout's score, an unsafe proposal scored last
        pos, _ = dyn.move(state.pos, state.heading, a, params)
        fleet = None if params.active is None else dyn.active_mask(params)  # the default program unchanged
        safe = jnp.all(avail[uix, a]) & (dyn.separation_violations(pos, params.min_separation, fleet) == 0)
        return score(a) + jnp.where(safe, 0.0, -_UNSAFE)

    flown = dyn.shield(state.pos, state.heading, base, params)[0] if dyn.shields(params) else base
    ends = [flown] if proposed is None else [flown, proposed.astype(jnp.int32)]

    def others(cur, u):  # UAV u's 2 other actions, the rest of cur kept
        return jnp.stack([cur.at[u].set((cur[u] + d) % NUM_ACTIONS) for d in (1, 2)])

    def settle(u, cur, v, alts, values):  # v: the scores of cur, then of alts; u keeps the best (ties: cur)
        best = jnp.argmax(v)
        values = values.at[u, (cur[u] + jnp.arange(NUM_ACTIONS)) % NUM_ACTIONS].set(v)
        return jnp.where(best == 0, cur, alts[jnp.maximum(best - 1, 0)]), v[best], values

    def stage(u, carry):  # UAV u tries its 2 other actions
        cur, cur_v, values = carry
        alts = others(cur, u)
        return settle(u, cur, jnp.concatenate([cur_v[None], jax.vmap(value)(alts)]), alts, values)

    # the argmax, the end candidates and UAV 0's stage in one batch of rollouts: U batches one after
    # another, not U + 1, with the same scores
    alts0 = others(base, 0)
    first = jax.vmap(value)(jnp.stack([base, *ends, *alts0]))
    n_end = len(ends)
    values = jnp.zeros((params.num_uavs, NUM_ACTIONS), first.dtype)
    carry = settle(0, base, jnp.concatenate([first[:1], first[1 + n_end:]]), alts0, values)
    cur, cur_v, values = jax.lax.fori_loop(1, params.num_uavs, stage, carry)
    cand = jnp.stack([cur, *ends])
    return cand[jnp.argmax(jnp.concatenate([cur_v[None], first[1:1 + n_end]]))], values

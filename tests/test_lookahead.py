"""The lookahead over a critic: K = 0 is the policy's argmax; K = 1 over every joint action is the
best reward + gamma * V, computed here by brute force; it never flies an unsafe joint action where a
safe one exists, even when its policy and critic prefer the unsafe one. K = "end", the rollout
algorithm, never scores below its policy's argmax, nor below any first joint action followed by
it. (The CLI's plumbing of a run's networks, `oc-mappo eval --run --lookahead`, is measured by
experiments/planning.py.)"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from oc_mappo_jax.env import EnvParams, EnvState, detection_probability, reset, rollout, step_state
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
def LOGITS(w, state, env=None):
    raw = jnp.sin(w[0] * state.pos[:, :1] + w[1] * state.pos[:, 1:] + w[2] * state.heading[:, None] + jnp.arange(3))
    return jnp.where(dyn.available_actions(state.pos, state.heading, ENV), raw, -jnp.inf)


def VALUE(c, state, env=None):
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

    def logits(_, s, env=None):
        return jnp.array([[0.0, 3.0, 0.0]] * 2)

    def value(_, s, env=None):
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


def _episode_objective(policy, params, first=None):
    """(the objective the rollout maximises, -scale * log(1 - P) less the breaches' penalties; the
    breaches) of one closed-loop episode of `policy`, its first joint action replaced by `first`,
    re-scored from the joint actions flown."""
    key = jax.random.PRNGKey(0)
    _, state = reset(key, params)

    def body(s, _):
        a = policy(key, s, params)
        if first is not None:
            a = jnp.where(s.t == 0, first, a)
        s2, _, _, _, info = step_state(key, s, a, params)
        return s2, info["actions"]

    _, flown = jax.lax.scan(body, state, None, params.max_steps)
    traj = rollout(params, flown)
    breaches = jnp.sum(traj.violations)
    objective = -params.reward_scale * jnp.log1p(-detection_probability(traj)) - params.separation_penalty * breaches
    return objective, breaches


def _sequential_choice(v, base, flown):
    """The agent-by-agent rule worked out from v [9], every first joint action's score (unsafe ones
    already last): UAV 0 then UAV 1 choose, each keeping its action on a tie, then the better of
    that and the argmax as flown; None where two options are within rounding of each other. -> (the
    choice, each UAV's stage scores [2, 3]), or (None, None)."""
    order = [tuple(a) for a in np.asarray(joint_actions(2))]
    cur, stages = list(base), []
    for u in range(2):
        vals = np.array([v[order.index(tuple(cur[:u] + [a] + cur[u + 1:]))] for a in range(3)])
        stages.append(vals)
        top = np.sort(vals)
        if top[-1] - top[-2] < 1e-3:
            return None, None
        cur[u] = int(np.argmax(vals))
    fv, cv = v[order.index(tuple(flown))], v[order.index(tuple(cur))]
    if abs(fv - cv) < 1e-3:
        return None, None
    return (list(flown) if fv > cv else cur), np.stack(stages)


def test_the_rollouts_to_the_end_never_score_below_their_policy():
    # against the policy's own episodes that keep separation throughout: the lookahead flies a
    # breaking joint action only where none is safe, so a continuation through a breach is not its
    # to take. The full rollout also never scores below any first joint action followed by the
    # policy; the agent-by-agent one ("end-by-agent") makes its first decision by the sequential
    # rule worked out from those first actions' scores, and the per-UAV scores it returns with
    # with_values (what improve's soft targets read) are those of that rule's stages.
    joint = jnp.asarray(joint_actions(2))
    argmax = lookahead_policy(LOGITS, VALUE, ARGS, k=0)
    ahead = lookahead_policy(LOGITS, None, ARGS, k="end", candidates=0)
    by_agent = lookahead_policy(LOGITS, None, ARGS, k="end-by-agent")
    by_agent_values = lookahead_policy(LOGITS, None, ARGS, k="end-by-agent", with_values=True)
    key = jax.random.PRNGKey(0)

    def one(target, separation):
        params = ENV.replace(target_start=target, separation=separation)
        base = _episode_objective(argmax, params)
        firsts = jax.vmap(lambda a: _episode_objective(argmax, params, a))(joint)  # every first move, then the argmax
        _, s0 = reset(key, params)
        _, _, _, avail, breaches = dyn.joint_moves(s0.pos, s0.heading, params)
        b = argmax(key, s0, params)
        flown = dyn.shield(s0.pos, s0.heading, b, params)[0] if dyn.shields(params) else b
        decision = (jnp.all(avail, -1) & (breaches == 0), b, flown, by_agent(key, s0, params),
                    by_agent_values(key, s0, params))
        return _episode_objective(ahead, params), _episode_objective(by_agent, params), base, firsts, decision

    compared, decided = 0, 0
    for separation in ("penalty", "shield", "shield-ahead"):
        targets = jnp.array([[5, 4], [2, 6], [6, 1], [4, 4], [1, 1], [7, 7]])
        (got, got_br), (seq, seq_br), base, firsts, (safe, b, flown, first, (first_v, values)) = jax.tree.map(
            np.asarray, jax.jit(jax.vmap(lambda t: one(t, separation)))(targets))
        assert (got_br == 0).all() and (seq_br == 0).all()
        others = np.concatenate([base[0][:, None], firsts[0]], 1)  # [scenario, episode]
        kept = np.concatenate([base[1][:, None], firsts[1]], 1) == 0
        assert (got[:, None] >= others - 1e-5 * np.abs(others))[kept].all(), (separation, got, others)
        assert (got > base[0] + 0.1).any(), separation  # and it does improve on the policy somewhere
        compared += kept.sum()
        assert (seq >= base[0] - 1e-5 * np.abs(base[0]))[kept[:, 0]].all(), (separation, seq, base[0])
        assert (seq > base[0] + 0.1).any(), separation
        for i in range(len(targets)):
            want, stages = _sequential_choice(firsts[0][i] - 1e6 * ~safe[i], list(b[i]), list(flown[i]))
            np.testing.assert_array_equal(first_v[i], first[i])  # with_values changes only what it returns
            if want is not None:
                np.testing.assert_array_equal(first[i], want, err_msg=f"{separation}, target {targets[i]}")
                np.testing.assert_allclose(values[i], stages, rtol=1e-5, atol=1e-3)
                decided += 1
    assert compared >= 60  # most of the 120 episodes keep separation
    assert decided >= 6  # most first decisions here are clear of rounding

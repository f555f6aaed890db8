"""Scoring one scenario list with every kind of method, in this process, on the predicted P of the
exact belief (with exact Bayes, the trajectory's true detection probability: no walk noise, so
methods can be compared scenario by scenario): a trained run's members, the classic planners and
the beam search. Shared by generalist.py and fig11_12_offsets_heatmap.py.

Each scorer returns {"p", "breaches", "shielded"}: per scenario, P, separation breaches and
shielded steps of the episode.
"""

from __future__ import annotations

import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from oc_mappo_jax.env import EnvParams, detection_probability, rollout
from oc_mappo_jax.evaluate import evaluate_policy
from oc_mappo_jax.scenarios import stack
from oc_mappo_jax.planners import get_policy
from oc_mappo_jax.planners.beam import beam_search_batch

BEAM_WIDTH = 64


def score_policy(make, args, scenarios: list[EnvParams]) -> dict:
    """`make(args, argmax)`'s argmax policy, one episode per scenario."""
    ev = evaluate_policy(scenarios, make, args, num_episodes=1, num_walks=1, key=jax.random.PRNGKey(0),
                         with_mc=False)
    return {"p": ev.predicted.tolist(), "breaches": ev.violations.tolist(), "shielded": ev.shielded.tolist()}


def score_planner(name: str, scenarios: list[EnvParams]) -> dict:
    """A classic planner by name ('greedy', 'lawnmower'), closed loop."""
    return score_policy(lambda a, argmax: get_policy(name, scenarios[0]), None, scenarios)


def score_beam(scenarios: list[EnvParams], width: int = BEAM_WIDTH, merge: bool = True) -> dict:
    """The beam search's plan per scenario, flown and scored."""
    batch = stack(scenarios)
    plans, _ = beam_search_batch(batch, width, merge)
    return _flown(batch, plans)


def score_plans(scenarios: list[EnvParams], plans) -> dict:
    """Fixed plans [S, T, U], one per scenario (e.g. the GA's), flown open loop."""
    return _flown(stack(scenarios), jnp.asarray(plans, jnp.int32))


def _flown(batch: EnvParams, plans: jax.Array) -> dict:
    traj = jax.vmap(rollout)(batch, plans)
    p = jax.vmap(detection_probability)(traj)
    return {"p": np.asarray(p).tolist(), "breaches": np.asarray(jnp.sum(traj.violations, -1)).tolist(),
            "shielded": np.asarray(jnp.sum(traj.shielded, -1)).tolist()}


def learned(run: Path, lookahead: tuple[int, int] = (0, 0), propose: str | None = None, to_end: bool = False):
    """-> (config, [(label, make, params)] of every member of a run directory: its argmax policy and,
    with lookahead = (K, M), K >= 1, also that policy flown with a lookahead of K steps over M
    candidates and its own critic (planners/lookahead.py), last checkpoint; with `propose`, a
    classic planner by name, also that lookahead with the planner's joint action as one more
    candidate; with `to_end`, also the rollout algorithm: the lookahead to the episode's end over
    every joint action)."""
    from oc_mappo_jax.agents.mappo import make_policy_fns
    from oc_mappo_jax.training.loop import load_run
    from oc_mappo_jax.training.report import lookahead_args, take_member

    config, algo, (state, _), meta = load_run(run)
    params, n = algo.policy_params(state), len(meta["labels"])
    out = [(f"{run.name}[{i}]", algo.make_policy, take_member(params, i)) for i in range(n)]
    k, m = lookahead
    specs = []  # (label's tail, K, M, proposing planner's name or None)
    if k:
        specs.append((f" + lookahead K={k} M={m}", k, m, None))
        if propose:
            specs.append((f" + lookahead K={k} M={m} + {propose}", k, m, propose))
    if to_end:
        specs.append((" + rollout to the end", "end", 0, None))
    if specs:
        _, _, logits_fn, value_fn = make_policy_fns(config)
    for tag, k_, m_, name in specs:
        proposer = get_policy(name, config.env) if name else None
        make = functools.partial(_lookahead_make, logits_fn, value_fn, k_, m_, proposer)
        out += [(f"{run.name}[{i}]{tag}", make, lookahead_args(state, i)) for i in range(n)]
    return config, out


def _lookahead_make(logits_fn, value_fn, k, m, proposer, args, argmax):
    """make(args, argmax) of a lookahead member (argmax is moot: the lookahead is deterministic)."""
    from oc_mappo_jax.planners.lookahead import lookahead_policy

    return lookahead_policy(logits_fn, value_fn, args, k=k, candidates=m, propose=proposer)

"""Evaluation of any policy `policy(key, state, params) -> actions [U]` over a batch of scenarios.

Figures (per scenario, then averaged): predicted detection probability 1 - prod(1 - up), Monte
Carlo detection probability against the executed plan (simulated target walks), the predicted
mean time to detection given detection, and separation violations per episode.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .env import EnvParams, detect_walks, sample_scenario
from .env.dynamics import LOG_GUARD
from .planners.classic import run_policy


def actor_policy(logits_fn, actor_params, deterministic: bool):
    """A trained actor as a policy: argmax (deterministic) or a sample of the masked softmax."""

    def policy(key, state, params):
        lg = logits_fn(actor_params, state)
        return jnp.argmax(lg, -1) if deterministic else jax.random.categorical(key, lg)

    return policy


def eval_scenarios(key: jax.Array, params: EnvParams, target_spread: int, num: int) -> EnvParams:
    """num scenarios: the nominal one first, then draws from the training distribution."""
    batch = jax.vmap(lambda k: sample_scenario(k, params, target_spread))(jax.random.split(key, num))
    nominal = jnp.asarray(params.target_start, jnp.int32)
    ts = batch.target_start.at[0].set(nominal)
    return jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (num,) + jnp.shape(x)), params).replace(
        target_start=ts
    )


def episode_figures(up: jax.Array) -> dict:
    """From up [T, U] of one episode: predicted P and the mean time to detection given detection."""
    miss_t = jnp.exp(jnp.cumsum(jnp.sum(jnp.log1p(-jnp.clip(up, 0, 1 - LOG_GUARD)), -1)))  # S_1..S_T
    prev = jnp.concatenate([jnp.ones(1), miss_t[:-1]])
    p = 1.0 - miss_t[-1]
    t = jnp.arange(1, up.shape[0] + 1, dtype=jnp.float32)
    ttd = jnp.sum(t * (prev - miss_t)) / jnp.maximum(p, 1e-12)
    return {"p": p, "ttd": ttd}


def make_evaluator(params: EnvParams, num_scenarios: int, num_walks: int, target_spread: int):
    """-> evaluate(policy, key) -> dict of figures (jitted per policy)."""

    def evaluate(policy, key, with_mc: bool = True):
        k_scn, k_play, k_mc = jax.random.split(key, 3)
        scen = eval_scenarios(k_scn, params, target_spread, num_scenarios)
        keys = jax.random.split(k_play, num_scenarios)
        actions, traj = jax.vmap(lambda p, k: run_policy(policy, p, k))(scen, keys)
        fig = jax.vmap(episode_figures)(traj.up)
        out = {
            "detection_prob_predicted": jnp.mean(fig["p"]),
            "mean_time_to_detection": jnp.mean(fig["ttd"]),
            "separation_violations": jnp.mean(jnp.sum(traj.violations, -1)),
            "per_scenario_predicted": fig["p"],
        }
        if with_mc:
            found = jax.vmap(lambda p, k, pos: detect_walks(k, p, pos, num_walks))(
                scen, jax.random.split(k_mc, num_scenarios), traj.pos
            )
            p_s = jnp.mean(found.astype(jnp.float32), -1)
            out["detection_prob_monte_carlo"] = jnp.mean(p_s)
            out["stderr"] = jnp.sqrt(jnp.sum(p_s * (1 - p_s) / num_walks)) / num_scenarios
            out["per_scenario_monte_carlo"] = p_s
        return out, actions[0], jax.tree.map(lambda x: x[0], traj), jax.tree.map(lambda x: x[0], scen)

    return evaluate


def to_host(figures: dict) -> dict:
    """Scalars to floats, per-scenario arrays to lists."""
    out = {}
    for k, v in figures.items():
        a = np.asarray(v)
        out[k] = float(a) if a.ndim == 0 else a.tolist()
    return out


def evaluate_to_dir(out, params: EnvParams, target_spread: int, make_policy, policy_args=None, *,
                    stochastic: bool = False, num_scenarios: int, num_walks: int, key: jax.Array, title: str,
                    write_files: bool = True) -> dict:
    """Evaluate `make_policy(policy_args, deterministic=True)` (and, with stochastic=True, its
    sampling twin) and write plan.json and tracks.png for the first (nominal) scenario into `out`.
    policy_args (e.g. network params) are jit arguments, not baked-in constants, so one compile
    serves every seed. -> summary figures (deterministic at top level, sampled under "stochastic")."""
    from pathlib import Path

    from . import runs
    from .plotting import plot_tracks

    evaluator = make_evaluator(params, num_scenarios, num_walks, target_spread)
    run = jax.jit(lambda a, k, det: evaluator(make_policy(a, det), k), static_argnums=2)
    det, actions, traj, scen = run(policy_args, key, True)
    det = to_host(det)
    summary = {k: v for k, v in det.items() if not k.startswith("per_scenario")}
    summary["num_scenarios"], summary["num_walks"] = num_scenarios, num_walks
    if stochastic:
        sto = to_host(run(policy_args, key, False)[0])
        summary["stochastic"] = {k: v for k, v in sto.items() if not k.startswith("per_scenario")}
    if write_files:
        p0 = float(det["per_scenario_predicted"][0])
        host = jax.tree.map(lambda x: np.asarray(x).tolist() if np.ndim(x) else np.asarray(x).item(), scen)
        runs.write_plan(out, host, np.asarray(actions), p0)
        plot_tracks(Path(out) / "tracks.png", host, traj, f"{title}, predicted P = {p0:.3f}")
    return summary

"""Evaluation of any policy `policy(key, state, params) -> actions [U]` (or of fixed plans) over a
list of scenarios, as one vmapped, compiled batch.

The scenario list (which scenarios every method is judged on) is oc_mappo_jax/scenarios.py's.

Episodes and walks (`num_episodes`, TrainConfig.eval_envs; `num_walks`, TrainConfig.eval_walks)
----------------------------------------------------------------------------------------------
`num_episodes` is the evaluation's episode budget, at least one per scenario: each of the S
scenarios is played R = ceil(num_episodes / S) times. A stochastic policy (a sampled actor, the
random planner) really plays R episodes of each scenario, each scored by `num_walks` simulated
target walks. A deterministic policy (argmax actor, greedy, lawnmower; in OC mode its plan does not
depend on the key) would play the same plan R times, so it plays it once and scores it with
R x num_walks walks: the same figures, at 1/R of the cost. So on a fixed scenario (spread 0, S = 1)
eval_envs = 64 still means 64 sampled episodes and 64 x eval_walks walks for the argmax plan, and on
`various` (S = 169) every start is played once.

Figures: per played episode the predicted P of its plan (exact), the Monte Carlo estimate from
its walks, the mean time to detection and separation violations; the summary holds their means
over episodes, `stderr_walks` (walk noise alone, for exactly these scenarios) and `stderr`
(`mean_stderr`: scenarios and members counted as random draws too). docs/evaluation.md derives them.

Compiled once: the evaluation is a `jax.jit` whose static arguments are the episode and walk
counts; the scenario batch and the network params are arguments, so jit's own cache keys it by the
scenario statics and count. A trained actor's `ActorMaker` owns its jit, so evaluating every
member's last and best policy (training.loop.report) compiles one program per policy kind, and the
programs are freed with the maker; planners share one module-level jit keyed by their maker.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .env import EnvParams, detect_walks, detection_probability, rollout
from .env.dynamics import LOG_GUARD
from .planners.classic import run_policy
from .scenarios import default_scenarios, stack


def actor_policy(logits_fn, actor_params, deterministic: bool):
    """A trained actor as a policy: argmax (deterministic) or a sample of the masked softmax. The
    actor reads the env it flies (`params`), so a fleet policy flies any size."""

    def policy(key, state, params):
        lg = logits_fn(actor_params, state, params)
        return jnp.argmax(lg, -1) if deterministic else jax.random.categorical(key, lg)

    return policy


class ActorMaker:
    """`make(actor_params, argmax) -> policy` for one logits_fn, with a compiled evaluator of its
    own (`.evaluate`). Whoever keeps the maker keeps its programs, found again for every member,
    checkpoint and call; when it goes (experiment keeps the makers of its latest configs) its
    programs go with it, instead of piling up, one per trained network, in a module-level jit."""

    def __init__(self, logits_fn):
        self.logits_fn = logits_fn

        # a closure, not functools.partial(make_policy=self): jax's weak-keyed trace cache keeps the
        # function's signature, and a default holding the maker would keep the maker alive for ever
        def evaluate(policy_args, scen, key, *, argmax, episodes, walks, with_mc):
            return _episodes(self(policy_args, argmax), scen, key, episodes, walks, with_mc)

        self.evaluate = jax.jit(evaluate, static_argnames=("argmax", "episodes", "walks", "with_mc"))

    def __call__(self, actor_params, argmax: bool):
        return actor_policy(self.logits_fn, actor_params, argmax)


# --------------------------------------------------------------------------- traced core
def episode_figures(up: jax.Array) -> dict:
    """From up [T, U] of one episode: predicted P (detection_probability) and the mean time to
    detection given detection."""
    miss_t = jnp.exp(jnp.cumsum(jnp.sum(jnp.log1p(-jnp.clip(up, 0, 1 - LOG_GUARD)), -1)))  # S_1..S_T
    prev = jnp.concatenate([jnp.ones(1), miss_t[:-1]])
    p = detection_probability(up)
    t = jnp.arange(1, up.shape[0] + 1, dtype=jnp.float32)
    ttd = jnp.sum(t * (prev - miss_t)) / jnp.maximum(1.0 - miss_t[-1], 1e-12)
    return {"p": p, "ttd": ttd}


def _score(ep: EnvParams, actions: jax.Array, key: jax.Array, walks: int, with_mc: bool, traj=None) -> dict:
    """Plans actions [n, T, U] on scenarios ep [n] -> per-episode figures (the actions as flown, after
    any shield: what plans.jsonl records, so that `rollout` of it gives its P back) and the first
    trajectory. traj: the plans' rollouts where the caller has them (run_policy's), else made here."""
    traj = jax.vmap(rollout)(ep, actions) if traj is None else traj
    if ep.horizon is not None:  # padded episodes (scenarios of several sizes in one batch) end at their horizon
        if with_mc:
            raise ValueError("evaluate: Monte Carlo walks of padded episodes are not counted to their horizon; "
                             "evaluate them cell by cell")
        live = jnp.arange(actions.shape[1])[None, :] < jnp.asarray(ep.horizon)[:, None]  # [n, T]
        traj = traj.replace(up=jnp.where(live[..., None], traj.up, 0.0), violations=jnp.where(live, traj.violations, 0))
    fig = jax.vmap(episode_figures)(traj.up)
    out = {"actions": traj.actions, "p": fig["p"], "ttd": fig["ttd"], "violations": jnp.sum(traj.violations, -1),
           "shielded": jnp.sum(traj.shielded, -1),
           "traj0": jax.tree.map(lambda x: x[0], traj)}
    if with_mc:
        n = actions.shape[0]
        found = jax.vmap(lambda p, k, pos: detect_walks(k, p, pos, walks))(ep, jax.random.split(key, n), traj.pos)
        out["mc"] = jnp.mean(found.astype(jnp.float32), -1)
    return out


def _episodes(policy, scen: EnvParams, key: jax.Array, episodes: int, walks: int, with_mc: bool) -> dict:
    """Play `episodes` episodes of each scenario of scen [S] (scenario-major) and score them."""
    ep = jax.tree.map(lambda x: jnp.repeat(x, episodes, axis=0), scen) if episodes > 1 else scen
    n = ep.target_start.shape[0]
    k_play, k_mc = jax.random.split(key)
    # run_policy's trajectory is the flown plan's rollout, with the play's shielded steps
    actions, traj = jax.vmap(lambda p, k: run_policy(policy, p, k))(ep, jax.random.split(k_play, n))
    return _score(ep, actions, k_mc, walks, with_mc, traj)


# for planners and other module-level policy makers: one jit, keyed by the maker (a static argument)
@functools.partial(jax.jit, static_argnames=("make_policy", "argmax", "episodes", "walks", "with_mc"))
def _evaluate(policy_args, scen, key, *, make_policy, argmax, episodes, walks, with_mc):
    return _episodes(make_policy(policy_args, argmax), scen, key, episodes, walks, with_mc)


_score_plans = jax.jit(_score, static_argnames=("walks", "with_mc"))


# --------------------------------------------------------------------------- host side
def mean_stderr(x, v=None) -> float:
    """Standard error of the grand mean of x [K, n] (K members x n episodes, the same episodes for
    every member), members and scenarios both counted as random draws, plus walk noise v [K, n].

    Crossed random effects x_ks = mu + a_k + b_s + c_ks (c: interaction and walk noise):
    Var(mean) = s_a^2/K + s_b^2/n + s_c^2/(K n). With A = variance of the member means, B = variance
    of the episode means and R = the residual mean square, E[A] = s_a^2 + s_c^2/n,
    E[B] = s_b^2 + s_c^2/K, E[R] = s_c^2, so A/K + B/n - R/(K n) is unbiased. A term whose factor has
    one level is 0; the result is never below the walk noise alone, sqrt(sum v) / (K n). With K = 1
    this is the one-member stderr of docs/evaluation.md."""
    x = np.asarray(x, np.float64)
    k, n = x.shape
    a = x.mean(1).var(ddof=1) if k > 1 else 0.0
    b = x.mean(0).var(ddof=1) if n > 1 else 0.0
    if k > 1 and n > 1:
        resid = x - x.mean(1, keepdims=True) - x.mean(0, keepdims=True) + x.mean()
        r = np.sum(resid**2) / ((k - 1) * (n - 1))
    else:
        r = 0.0
    var = a / k + b / n - r / (k * n)
    walk = float(np.sum(v)) / (k * n) ** 2 if v is not None else 0.0
    return float(math.sqrt(max(var, walk, 0.0)))


@dataclasses.dataclass
class Evaluation:
    """Per played episode (scenario-major: episode e plays scenarios[e // episodes])."""

    scenarios: list[EnvParams]
    episodes: int  # per scenario
    walks: int  # Monte Carlo walks per episode
    actions: np.ndarray  # [n, T, U]
    predicted: np.ndarray  # [n]
    ttd: np.ndarray  # [n]
    violations: np.ndarray  # [n]
    shielded: np.ndarray  # [n] steps whose joint action the separation shield replaced
    monte_carlo: np.ndarray | None  # [n]
    traj0: object  # the first episode's Trajectory

    @classmethod
    def from_device(cls, scenarios, episodes, walks, out: dict) -> "Evaluation":
        host = {k: np.asarray(v) for k, v in out.items() if k != "traj0"}
        return cls(scenarios, episodes, walks, host["actions"], host["p"].astype(np.float64), host["ttd"],
                   host["violations"], host["shielded"], host["mc"].astype(np.float64) if "mc" in host else None,
                   out["traj0"])

    def walk_var(self) -> np.ndarray:
        m = self.monte_carlo
        return m * (1.0 - m) / self.walks

    def figures(self) -> dict:
        """Summary figures (module docstring), and the per-episode values under "per_episode"
        (strip them with `public` before writing; members' spreads need them)."""
        n = len(self.predicted)
        out = {
            "detection_prob_predicted": float(self.predicted.mean()),
            "detection_prob_predicted_stderr": mean_stderr(self.predicted[None]),
            "mean_time_to_detection": float(self.ttd.mean()),
            "separation_violations": float(self.violations.mean()),
            "shielded_steps": float(self.shielded.mean()),
        }
        per = {"predicted": self.predicted.tolist()}
        if self.monte_carlo is not None:
            v = self.walk_var()
            out["detection_prob_monte_carlo"] = float(self.monte_carlo.mean())
            out["stderr"] = mean_stderr(self.monte_carlo[None], v[None])
            out["stderr_walks"] = float(math.sqrt(v.sum()) / n)
            per["monte_carlo"], per["walk_var"] = self.monte_carlo.tolist(), v.tolist()
        out.update(num_scenarios=len(self.scenarios), episodes_per_scenario=self.episodes,
                   walks_per_episode=self.walks, per_episode=per)
        return out

    def plan_lines(self) -> list[dict]:
        """plans.jsonl: per scenario, in order, its (first) episode's plan and figures."""
        lines = []
        for s, scen in enumerate(self.scenarios):
            e = s * self.episodes
            line = {"scenario": scen.to_dict(), "actions": self.actions[e].astype(int).tolist(),
                    "detection_prob_predicted": float(self.predicted[e])}
            if self.monte_carlo is not None:
                line["detection_prob_monte_carlo"] = float(self.monte_carlo[e])
            lines.append(line)
        return lines


def counts(num_scenarios: int, num_episodes: int, num_walks: int, deterministic: bool) -> tuple[int, int]:
    """-> (episodes per scenario, walks per episode); see the module docstring."""
    if num_episodes < 1 or num_walks < 1:
        raise ValueError(f"episodes / walks per evaluation: must be >= 1, got {num_episodes} / {num_walks}")
    reps = -(-num_episodes // num_scenarios)
    return (1, reps * num_walks) if deterministic else (reps, num_walks)


def evaluate_policy(scenarios: list[EnvParams], make_policy, policy_args=None, *, argmax: bool = True,
                    deterministic: bool | None = None, num_episodes: int, num_walks: int, key: jax.Array,
                    with_mc: bool = True) -> Evaluation:
    """Play `make_policy(policy_args, argmax)` on every scenario (one compiled, vmapped batch).
    deterministic (default: argmax): whether the policy's plan is a function of the scenario alone."""
    deterministic = argmax if deterministic is None else deterministic
    episodes, walks = counts(len(scenarios), num_episodes, num_walks, deterministic)
    statics = dict(argmax=argmax, episodes=episodes, walks=walks, with_mc=with_mc)
    if isinstance(make_policy, ActorMaker):
        out = make_policy.evaluate(policy_args, stack(scenarios), key, **statics)
    else:
        out = _evaluate(policy_args, stack(scenarios), key, make_policy=make_policy, **statics)
    return Evaluation.from_device(scenarios, episodes, walks, out)


def score_plans(scenarios: list[EnvParams], actions, key: jax.Array, num_walks: int) -> Evaluation:
    """Evaluate fixed plans actions [S, T, U], one per scenario (e.g. the GA's), like a policy's."""
    out = _score_plans(stack(scenarios), jnp.asarray(actions, jnp.int32), key, walks=num_walks, with_mc=True)
    return Evaluation.from_device(scenarios, 1, num_walks, out)


def make_quick_eval(make: ActorMaker, scenarios: list[EnvParams]):
    """-> jitted (actor params [M], keys [M]) -> predicted P [M] of each member's argmax policy,
    averaged over `scenarios` (one episode each, no Monte Carlo): the figure the training loop keeps
    the best policy by (on scenarios.selection_scenarios); on the same scenarios it equals the
    final report's detection_prob_predicted."""
    scen = stack(scenarios)
    return jax.jit(jax.vmap(lambda ap, k: jnp.mean(_episodes(make(ap, True), scen, k, 1, 1, False)["p"])))


def make_evaluator(params: EnvParams, num_episodes: int, num_walks: int, target_spread: int, space: str = "spread"):
    """-> evaluate(policy, key, with_mc=True) -> (figures, actions, trajectory, scenario) of the first
    episode, traceable (for use inside the caller's jit), over the default scenario set; every
    scenario is played ceil(num_episodes / S) times, as for a stochastic policy."""
    scenarios = default_scenarios(params, target_spread, space)
    scen = stack(scenarios)
    episodes, walks = counts(len(scenarios), num_episodes, num_walks, False)

    def evaluate(policy, key, with_mc: bool = True):
        ep = _episodes(policy, scen, key, episodes, walks, with_mc)
        out = {"detection_prob_predicted": jnp.mean(ep["p"]), "mean_time_to_detection": jnp.mean(ep["ttd"]),
               "separation_violations": jnp.mean(ep["violations"]), "shielded_steps": jnp.mean(ep["shielded"]),
               "per_episode_predicted": ep["p"]}
        if with_mc:
            out["detection_prob_monte_carlo"] = jnp.mean(ep["mc"])
            out["per_episode_monte_carlo"] = ep["mc"]
        return out, ep["actions"][0], ep["traj0"], jax.tree.map(lambda x: x[0], scen)

    return evaluate


def public(summary: dict) -> dict:
    """The summary without the per-episode values (at any depth), as summary.json holds it."""
    if isinstance(summary, list):
        return [public(v) for v in summary]
    if not isinstance(summary, dict):
        return summary
    return {k: public(v) for k, v in summary.items() if k != "per_episode"}


def write_evaluation(out, ev: Evaluation, title: str) -> None:
    """plans.jsonl (every scenario), plan.json (its first line) and tracks.png (the first episode)."""
    from . import files
    from .viz.tracks import plot_tracks

    lines = ev.plan_lines()
    files.write_plans(out, lines)
    p0 = lines[0]["detection_prob_predicted"]
    plot_tracks(Path(out) / "tracks.png", ev.scenarios[0], ev.traj0, f"{title}, predicted P = {p0:.3f}")


def evaluate_to_dir(out, scenarios: list[EnvParams], make_policy, policy_args=None, *, deterministic: bool = True,
                    stochastic: bool = False, num_episodes: int, num_walks: int, key: jax.Array, title: str,
                    write_files: bool = True) -> dict:
    """Evaluate `make_policy(policy_args, True)` (and, with stochastic=True, its sampling twin
    `make_policy(policy_args, False)`) on `scenarios`; with write_files, plans.jsonl, plan.json and
    tracks.png into `out`. deterministic: whether the first policy's plan depends on the scenario
    alone (False for the random planner). policy_args (e.g. network params) are jit arguments, so
    one compile serves every seed and checkpoint.
    -> summary figures (the first policy at top level, the sampled one under "stochastic"), with
    per-episode values under "per_episode" (see `public`)."""
    ev = evaluate_policy(scenarios, make_policy, policy_args, argmax=True, deterministic=deterministic,
                         num_episodes=num_episodes, num_walks=num_walks, key=key)
    summary = ev.figures()
    if stochastic:
        sto = evaluate_policy(scenarios, make_policy, policy_args, argmax=False, deterministic=False,
                              num_episodes=num_episodes, num_walks=num_walks, key=key)
        summary["stochastic"] = sto.figures()
    if write_files:
        write_evaluation(out, ev, title)
    return summary

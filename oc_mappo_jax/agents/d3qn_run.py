"""Experiment mode for the D3QN baseline: the same run-directory format as experiment.train_run.

Blocks of `log_every` jitted updates (vmapped over `num_seeds`), metrics.jsonl per update,
a progress line, an orbax checkpoint of the whole D3QNState (replay buffer included) after every
block, then the greedy Q policy evaluated (make_evaluator: predicted and Monte Carlo detection),
plan.json and tracks.png for seed 0, summary.json last. Resume is not implemented for D3QN.
"""

from __future__ import annotations

import time
from pathlib import Path

import jax
import numpy as np

from .. import runs
from ..checkpoint import Checkpoints
from ..evaluate import actor_policy, make_evaluator, to_host
from ..experiment import Progress
from .config import TrainConfig
from .d3qn import D3QNConfig, make_d3qn


def _seed_keys(seed: int, num_seeds: int) -> jax.Array:
    return jax.random.split(jax.random.PRNGKey(seed), num_seeds)


def _take_seed(tree, i: int):
    return jax.tree.map(lambda x: x[i], tree)


def _host_params(p):
    """EnvParams with host (numpy) leaves, for JSON and plotting."""
    return jax.tree.map(lambda x: np.asarray(x).tolist() if np.ndim(x) else np.asarray(x).item(), p)


def train_run(config: TrainConfig, out: str | Path, seed: int = 0, progress: bool = True,
              d3qn_config: D3QNConfig | None = None) -> dict:
    """Train D3QN with `config` (sizes: num_envs, rollout_steps, num_updates, log_every, num_seeds;
    torso: conv_*, hidden, activation) and `d3qn_config` (default: Table 2) into the new run
    directory `out`. -> the summary dict (also in summary.json)."""
    dq = D3QNConfig() if d3qn_config is None else d3qn_config
    out = Path(out)
    runs.prepare_out_dir(out)
    runs.write_json(out / "config.json", {"train": config.to_dict(), "d3qn": dq.to_dict(), "seed": seed})

    agent = make_d3qn(config, dq)
    evaluator = make_evaluator(config.env, config.eval_envs, config.eval_walks, config.target_spread)
    quick_eval = jax.jit(jax.vmap(
        lambda p, k: evaluator(actor_policy(agent.logits_fn, p, True), k, with_mc=False)[0]
        ["detection_prob_predicted"]))
    blocks: dict[int, object] = {}
    compile_s = 0.0

    def block(n: int, ds):
        nonlocal compile_s
        if n not in blocks:
            t = time.perf_counter()
            fn = jax.jit(jax.vmap(lambda d: jax.lax.scan(lambda d, _: agent.update(d), d, None, length=n)))
            blocks[n] = fn.lower(ds).compile()
            compile_s += time.perf_counter() - t
        return blocks[n]

    ds = agent.init_seeds(_seed_keys(seed, config.num_seeds))
    ckpt = Checkpoints(out / "checkpoints")
    log = runs.MetricsLog(out / "metrics.jsonl")
    done = 0
    bar = Progress(config.num_updates, progress)
    t_start = time.perf_counter()
    eval_key = jax.random.PRNGKey(seed + 1)
    try:
        while done < config.num_updates:
            n = min(config.log_every, config.num_updates - done)
            fn = block(n, ds)
            t0 = time.perf_counter()
            ds, m = fn(ds)
            m = jax.device_get(m)
            dt = time.perf_counter() - t0
            evals = np.asarray(quick_eval(ds.params, jax.random.split(eval_key, config.num_seeds)))
            steps_per_s = n * config.batch_size * config.num_seeds / dt
            for j in range(n):
                rec = {"update": done + j, "env_steps": (done + j + 1) * config.batch_size,
                       "wall_s": time.perf_counter() - t_start, "env_steps_per_s": steps_per_s}
                rec.update({k: np.asarray(v)[:, j].tolist() for k, v in m.items()})
                if j == n - 1:
                    rec["eval_detection_prob_predicted"] = evals.tolist()
                log.write(rec)
            done += n
            ckpt.save(done, ds, {"update": done, "wall_s": time.perf_counter() - t_start})
            p_train = float(np.mean(m["detection_prob_predicted"][:, -1]))
            eps = float(np.mean(m["epsilon"][:, -1]))
            bar.show(done, f"P(train, eps {eps:.3f}) {p_train:.3f}  P(eval, greedy) {float(evals.mean()):.3f}  "
                           f"{steps_per_s:,.0f} env-steps/s")
    finally:
        bar.close()
        ckpt.close()
    wall = time.perf_counter() - t_start
    summary = report(config, agent, ds, out, seed)
    env_steps = config.num_updates * config.batch_size * config.num_seeds
    summary.update(wall_s=wall, compile_s=compile_s, env_steps=env_steps, env_steps_per_s=env_steps / wall,
                   updates=config.num_updates, num_seeds=config.num_seeds)
    runs.write_json(out / "summary.json", summary)
    return summary


def report(config: TrainConfig, agent, ds, out: Path, seed: int) -> dict:
    """Evaluate every seed's greedy Q policy; plan.json and tracks.png for seed 0."""
    from ..plotting import plot_tracks

    evaluator = make_evaluator(config.env, config.eval_envs, config.eval_walks, config.target_spread)
    key = jax.random.PRNGKey(seed + 2)
    per_seed = []
    for i in range(config.num_seeds):
        p = _take_seed(ds.params, i)
        det, actions, traj, scen = jax.jit(lambda k: evaluator(actor_policy(agent.logits_fn, p, True), k))(key)
        host = to_host(det)
        per_seed.append({k: v for k, v in host.items() if not k.startswith("per_scenario")})
        if i == 0:
            p0 = float(host["per_scenario_predicted"][0])
            runs.write_plan(out, _host_params(scen), np.asarray(actions), p0)
            plot_tracks(out / "tracks.png", _host_params(scen), traj, f"D3QN (greedy), predicted P = {p0:.3f}")
    summary = dict(per_seed[0])
    summary["per_seed"] = per_seed
    summary["policy"] = "d3qn"
    return summary

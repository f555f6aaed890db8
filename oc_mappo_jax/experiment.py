"""Experiment mode: the jitted trainer cut into blocks of updates, with the host work in between
(metrics.jsonl, progress, evaluation, orbax checkpoints) and a run directory at the end.

Resuming replays nothing: the checkpoint holds the whole RunnerState (RNG included) at a block
boundary, and the blocks after it are the same compiled computations, so a resumed run ends
exactly where an uninterrupted one does.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Callable, NamedTuple

import jax
import numpy as np

from . import runs
from .agents.config import TrainConfig
from .agents.mappo import make_trainer
from .checkpoint import Checkpoints
from .evaluate import actor_policy, evaluate_to_dir, make_evaluator


class Progress:
    """One status line on stderr, rewritten in place (plain lines when stderr is not a terminal)."""

    def __init__(self, total: int, enabled: bool = True):
        self.total, self.enabled, self.tty = total, enabled, sys.stderr.isatty()

    def show(self, done: int, text: str) -> None:
        if not self.enabled:
            return
        width = 24
        bar = "#" * int(width * done / self.total) + "-" * (width - int(width * done / self.total))
        line = f"[{bar}] {done}/{self.total} {text}"
        print(("\r" + line) if self.tty else line, end="" if self.tty else "\n", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled and self.tty:
            print(file=sys.stderr)


class Algorithm(NamedTuple):
    """What the experiment loop needs of a trainer, whichever algorithm it is."""

    init_seeds: Callable  # keys [K] -> state [K]
    update: Callable  # state -> (state, metrics): one update, one seed
    logits_fn: Callable  # (policy params, env state) -> masked logits / Q-values [U, 3]
    policy_params: Callable  # state -> the params logits_fn reads
    sampled_eval: bool  # also evaluate the sampled (softmax) policy
    extra: dict  # algorithm-specific config, stored in config.json


def build_algorithm(config: TrainConfig, extra: dict | None = None) -> Algorithm:
    """MAPPO or D3QN for `config.algo`; `extra` is config.json's algorithm-specific part."""
    if config.algo == "mappo":
        tr = make_trainer(config)
        return Algorithm(tr.init_seeds, tr.update, tr.logits_fn, lambda s: s.actor_params, True, {})
    from .agents.d3qn import D3QNConfig, make_d3qn

    extra = extra or {}
    dq = D3QNConfig.from_dict(extra["d3qn"]) if "d3qn" in extra else D3QNConfig()
    agent = make_d3qn(config, dq)
    return Algorithm(agent.init_seeds, agent.update, agent.logits_fn, lambda s: s.params, False,
                     {"d3qn": dq.to_dict()})


def load_run(run_dir: str | Path):
    """A training run directory's config, algorithm, last checkpointed state and its metadata."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").is_file():
        raise ValueError(f"--run {run_dir}: no config.json; not a training run directory")
    saved = runs.read_json(run_dir / "config.json")
    config = TrainConfig.from_dict(saved["train"])
    algo = build_algorithm(config, saved)
    like = algo.init_seeds(_seed_keys(saved["seed"], config.num_seeds))
    ckpt = Checkpoints(run_dir / "checkpoints")
    try:
        state, meta = ckpt.restore(like)
    finally:
        ckpt.close()
    return config, algo, state, meta


def _seed_keys(seed: int, num_seeds: int) -> jax.Array:
    return jax.random.split(jax.random.PRNGKey(seed), num_seeds)


def _take_seed(tree, i: int):
    return jax.tree.map(lambda x: x[i], tree)


def train_run(config: TrainConfig | None, out: str | Path, seed: int = 0, resume: bool = False,
              progress: bool = True, stop_after: int | None = None, extra: dict | None = None) -> dict:
    """Train `config` (MAPPO or D3QN, by config.algo) into the run directory `out`, or continue it
    with resume=True. extra: algorithm-specific settings (e.g. {"d3qn": D3QNConfig().to_dict()}).
    stop_after: leave after that many updates, as a crash would (for tests and budgets).
    Returns the summary dict (also in summary.json), or {} when stopped early."""
    out = Path(out)
    if resume:
        if not (out / "config.json").is_file():
            raise ValueError(f"--resume {out}: no config.json there; not a training run directory")
        saved = runs.read_json(out / "config.json")
        stored = TrainConfig.from_dict(saved["train"])
        if config is not None and config != stored:
            raise ValueError(f"--resume {out}: the given options differ from the run's config.json")
        config, seed, extra = stored, saved["seed"], saved
        if runs.is_complete(out):
            raise ValueError(f"--resume {out}: the run is complete (summary.json exists)")
    else:
        runs.prepare_out_dir(out)
    algo = build_algorithm(config, extra)
    if not resume:
        runs.write_json(out / "config.json", {"train": config.to_dict(), "seed": seed, **algo.extra})
    evaluator = make_evaluator(config.env, config.eval_envs, config.eval_walks, config.target_spread)
    quick_eval = jax.jit(jax.vmap(
        lambda ap, k: evaluator(actor_policy(algo.logits_fn, ap, True), k, with_mc=False)[0]
        ["detection_prob_predicted"]))
    blocks: dict[int, object] = {}
    compile_s = 0.0

    def block(n: int, rs):
        """The compiled block of n updates (compiled ahead of time, so compile time is apart)."""
        nonlocal compile_s
        if n not in blocks:
            t = time.perf_counter()
            fn = jax.jit(jax.vmap(lambda r: jax.lax.scan(lambda r, _: algo.update(r), r, None, length=n)))
            blocks[n] = fn.lower(rs).compile()
            compile_s += time.perf_counter() - t
        return blocks[n]

    rs = algo.init_seeds(_seed_keys(seed, config.num_seeds))
    ckpt = Checkpoints(out / "checkpoints")
    log = runs.MetricsLog(out / "metrics.jsonl")
    done, wall_before = 0, 0.0
    if resume:
        rs, meta = ckpt.restore(rs)
        done, wall_before = int(meta["update"]), float(meta["wall_s"])
        log.truncate_after(done - 1)

    bar = Progress(config.num_updates, progress)
    t_start = time.perf_counter() - wall_before
    eval_key = jax.random.PRNGKey(seed + 1)
    try:
        while done < config.num_updates:
            n = min(config.log_every, config.num_updates - done)
            if stop_after is not None:
                n = min(n, stop_after - done)
                if n <= 0:
                    return {}
            fn = block(n, rs)
            t0 = time.perf_counter()
            rs, m = fn(rs)
            m = jax.device_get(m)
            dt = time.perf_counter() - t0
            evals = np.asarray(quick_eval(algo.policy_params(rs), jax.random.split(eval_key, config.num_seeds)))
            steps_per_s = n * config.batch_size * config.num_seeds / dt
            for j in range(n):
                rec = {"update": done + j, "env_steps": (done + j + 1) * config.batch_size,
                       "wall_s": time.perf_counter() - t_start, "env_steps_per_s": steps_per_s}
                rec.update({k: np.asarray(v)[:, j].tolist() for k, v in m.items()})
                if j == n - 1:
                    rec["eval_detection_prob_predicted"] = evals.tolist()
                log.write(rec)
            done += n
            ckpt.save(done, rs, {"update": done, "wall_s": time.perf_counter() - t_start})
            p_train = float(np.mean(m["detection_prob_predicted"][:, -1]))
            eps = f", eps {float(np.mean(m['epsilon'][:, -1])):.3f}" if "epsilon" in m else ""
            bar.show(done, f"P(train{eps}) {p_train:.3f}  P(eval, argmax) {float(evals.mean()):.3f}  "
                           f"{steps_per_s:,.0f} env-steps/s")
    finally:
        bar.close()
        ckpt.close()
    wall = time.perf_counter() - t_start
    summary = report(config, algo, rs, out, seed)
    env_steps = config.num_updates * config.batch_size * config.num_seeds
    summary.update(wall_s=wall, compile_s=compile_s, env_steps=env_steps, env_steps_per_s=env_steps / wall,
                   updates=config.num_updates, num_seeds=config.num_seeds)
    runs.write_json(out / "summary.json", summary)
    return summary


def report(config: TrainConfig, algo: Algorithm, state, out: Path, seed: int) -> dict:
    """Evaluate every seed's policy (argmax, and sampled where the algorithm has one); plan.json
    and tracks.png for seed 0. -> summary figures (seed 0 at top level, all under per_seed)."""
    per_seed = []
    for i in range(config.num_seeds):
        per_seed.append(evaluate_to_dir(
            out, config.env, config.target_spread, lambda a, det: actor_policy(algo.logits_fn, a, det),
            _take_seed(algo.policy_params(state), i), stochastic=algo.sampled_eval,
            num_scenarios=config.eval_envs, num_walks=config.eval_walks, key=jax.random.PRNGKey(seed + 2),
            title=f"{config.algo.upper()} ({config.preset}, argmax)", write_files=(i == 0)))
    summary = dict(per_seed[0])
    summary["per_seed"] = per_seed
    summary["policy"] = config.algo
    return summary

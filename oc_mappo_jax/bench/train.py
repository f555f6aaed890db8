"""`oc-mappo bench train`: what one PPO update costs, and how much of it is the networks.

What is measured, per batch size N (rollout length R; N x R env-steps per update), in one run:
- update: `jax.jit(trainer.update)` compiled ahead of time (lower + compile: compile time apart),
  one warm-up call, then `--updates` timed calls chained on the runner state; the best is kept
  -> training env-steps/s = N x R / best update time.
- collect / learn: the same two halves jitted separately (rollout + GAE; PPO epochs x minibatches),
  each compiled apart and timed the same way (learn always on the data of one collect).
- network only: one jitted function doing the network work of one update without the env,
  on the states of one collect: rollout forwards (actor on N x R env-steps, critic twice: V(s)
  and V(s') on the next states), then update_epochs x num_minibatches steps of actor and critic
  forward + backward on minibatches (same sizes and gathers as `learn`; a plain SGD step instead
  of Adam, so every step depends on the one before and nothing is hoisted out of the loop).
- FLOPs per sample, from XLA's cost_analysis() of small loop-free functions (see `_flops`),
  combined by hand into FLOPs per env-step of training:
      rollout: actor_fwd + critic_fwd (+ critic_fwd / R: the bootstrap value of the last state)
      learn:   update_epochs x (actor_fwd_bwd + critic_fwd_bwd)
  and per agent-step (/ num_uavs). Achieved FLOP/s = training FLOPs of an update / its time.
- matmul: the best of `--matmul-repeats` jitted f32 `--matmul-size`^2 matmuls (2 n^3 FLOPs),
  the machine's dense FLOP/s in this same run, as the yardstick for achieved FLOP/s.

The persistent XLA compilation cache is off during the bench (compile times are real compiles),
unless `--compile-cache` is given.

`--time-to P` (off by default; many minutes): trains the preset with its default training
config in a subprocess (`oc-mappo train ... --log-every 5`), polls its metrics.jsonl and stops it
when the evaluated detection probability (`eval_detection_prob_predicted`, once per block of 5
updates) reaches P or `--budget-s` runs out. The scenario overrides of this bench do not apply to
it: it is the preset as `oc-mappo train --preset NAME` runs it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

from ..cli.common import positive_ints
from ..runs import write_results

_DEFAULT_NUM_ENVS = (10, 768)
# Rollout length per N when --rollout-steps is not given: the paper's 10 envs x 819 steps
# (~8192 samples per update), and one 60-step round (an episode) for the large batches.
_DEFAULT_ROLLOUT = {10: 819}
_DEFAULT_ROLLOUT_OTHER = 60


def add_args(p: argparse.ArgumentParser) -> None:
    from ..cli.common import add_common_args

    add_common_args(p, out_required=False)
    p.set_defaults(preset="paper")
    g = p.add_argument_group("benchmark")
    g.add_argument("--num-envs", type=positive_ints, default=_DEFAULT_NUM_ENVS,
                   help="batch sizes N, comma-separated (default 10,768)")
    g.add_argument("--rollout-steps", type=positive_ints, default=None,
                   help="rollout steps R: one value for every N, or one per N (default: 819 for N=10, "
                        "the paper's 10 x 819; 60 otherwise, one episode)")
    g.add_argument("--num-minibatches", type=int, default=None,
                   help="PPO minibatches (default: the config's, lowered to the largest divisor of N x R)")
    g.add_argument("--updates", type=int, default=2, help="timed updates per measurement; the best is kept")
    g.add_argument("--matmul-size", type=int, default=2048, help="n of the n x n f32 matmul yardstick")
    g.add_argument("--matmul-repeats", type=int, default=5, help="timed matmuls; the best is kept")
    g.add_argument("--compile-cache", action="store_true",
                   help="keep the persistent XLA cache on (compile times then may be cache hits)")
    g.add_argument("--time-to", type=float, default=None, metavar="P",
                   help="also train the preset until the eval detection probability reaches P (off)")
    g.add_argument("--budget-s", type=float, default=1800.0, help="wall-time budget of --time-to (s)")
    g.add_argument("--json", default="results/bench_train.json", help="where to write the results")


# ------------------------------------------------------------------------------------ helpers
def _timed(fn, x, repeats: int, chain: bool):
    """Warm-up call, then `repeats` timed calls; chain=True feeds each output's first element
    back as the next input (the runner state). -> (best wall s, best CPU s, all wall s, last out)."""
    import jax

    out = jax.block_until_ready(fn(*x))
    walls, cpus = [], []
    for _ in range(repeats):
        if chain:
            x = (out[0],) + tuple(x[1:])
        t0, c0 = time.perf_counter(), time.process_time()
        out = jax.block_until_ready(fn(*x))
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus), walls, out


def _compile(fn, *args):
    import jax

    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - t0


def _flops(fn, *args) -> float:
    """XLA's FLOP count of fn(*args), compiled. Only for functions WITHOUT loops: XLA's
    cost_analysis() counts the body of a while loop (what lax.scan lowers to) once, not once per
    iteration, so on the update (a scan over rollout steps, epochs and minibatches) it would be
    off by a factor of about the trip count. Hence FLOPs are taken per sample from loop-free
    pieces and multiplied out by hand."""
    import jax

    ca = jax.jit(fn).lower(*args).compile().cost_analysis()
    if isinstance(ca, (list, tuple)):  # older JAX: one dict per computation
        ca = ca[0] if ca else {}
    f = (ca or {}).get("flops")
    if f is None or f <= 0:
        raise RuntimeError("XLA cost_analysis() reports no FLOPs on this backend")
    return float(f)


def _measure_matmul(n: int, repeats: int):
    import jax
    import jax.numpy as jnp

    ka, kb = jax.random.split(jax.random.PRNGKey(0))
    a = jax.random.normal(ka, (n, n), jnp.float32)
    b = jax.random.normal(kb, (n, n), jnp.float32)
    f = jax.jit(lambda a, b: a @ b)
    best, best_cpu, walls, _ = _timed(f, (a, b), repeats, chain=False)
    flops = 2.0 * n**3
    return {"n": n, "best_s": best, "flop_per_s": flops / best, "cpu_flop_per_s": flops / best_cpu,
            "repeats": repeats}


def _pick_minibatches(config_default: int, batch: int, asked: int | None) -> int:
    if asked is not None:
        if asked < 1 or batch % asked:
            raise ValueError(f"--num-minibatches: {asked} must be >= 1 and divide N x R = {batch}")
        return asked
    return max(m for m in range(1, config_default + 1) if batch % m == 0)


# ------------------------------------------------------------------------------ network work
def _network_fns(config, trainer):
    """-> (network_only(actor_params, critic_params, flat_traj, adv, ret, key) -> scalar,
    and the loop-free per-minibatch pieces used for FLOPs)."""
    import jax
    import jax.numpy as jnp

    from ..agents.mappo import _state_of

    logits_fn, value_fn = trainer.logits_fn, trainer.value_fn
    n, t_roll = config.num_envs, config.rollout_steps
    mb = config.batch_size // config.num_minibatches
    lr = 1e-6  # plain SGD: keeps a dependency chain between steps, changes nothing measurable

    def actor_fwd(ap, tr):
        return jax.vmap(logits_fn, (None, 0))(ap, _state_of(tr))  # [B, U, 3]

    def critic_fwd(cp, tr):
        return jax.vmap(value_fn, (None, 0))(cp, _state_of(tr))  # [B]

    from ..agents.config import HParams

    hp = HParams.from_config(config)

    def actor_fwd_bwd(ap, tr, adv):  # the trainer's own losses, so the bench times what training runs
        return jax.value_and_grad(lambda *a: trainer.loss_actor(*a, hp)[0])(ap, tr, adv)

    def critic_fwd_bwd(cp, tr, ret):
        return jax.value_and_grad(lambda *a: trainer.loss_critic(*a, hp))(cp, tr, ret)

    def sgd(p, g):
        return jax.tree.map(lambda a, b: a - lr * b, p, g)

    def network_only(ap, cp, tr, adv, ret, key):
        # rollout forwards: per step, the actor and the critic on N states
        steps = jax.tree.map(lambda x: x.reshape((t_roll, n) + x.shape[1:]), tr)

        def roll_step(acc, t):
            s = jax.tree.map(lambda x: x[t], steps)
            lg = actor_fwd(ap, s)
            acc = acc + jnp.sum(jax.nn.logsumexp(lg, -1)) + jnp.sum(critic_fwd(cp, s))
            return acc, None

        acc, _ = jax.lax.scan(roll_step, jnp.zeros(()), jnp.arange(t_roll))
        # learning: epochs x minibatches of forward + backward of both networks
        def epoch(carry, k):
            def minibatch(carry, idx):
                ap, cp = carry
                b, a, r = jax.tree.map(lambda x: x[idx], (tr, adv, ret))
                a = (a - a.mean()) / (a.std() + 1e-8)
                la, ga = actor_fwd_bwd(ap, b, a)
                lc, gc = critic_fwd_bwd(cp, b, r)
                return (sgd(ap, ga), sgd(cp, gc)), la + lc

            perm = jax.random.permutation(k, config.batch_size).reshape(config.num_minibatches, mb)
            return jax.lax.scan(minibatch, carry, perm)

        (ap, cp), losses = jax.lax.scan(epoch, (ap, cp), jax.random.split(key, config.update_epochs))
        leaves = jax.tree.leaves((ap, cp))
        return acc + jnp.sum(losses) + sum(jnp.sum(x) for x in leaves)

    return network_only, dict(actor_fwd=actor_fwd, critic_fwd=critic_fwd, actor_fwd_bwd=actor_fwd_bwd,
                              critic_fwd_bwd=critic_fwd_bwd, mb=mb)


# ------------------------------------------------------------------------------------ per N
def _measure(config, repeats: int, seed: int) -> dict:
    import jax

    from ..agents.mappo import make_trainer

    trainer = make_trainer(config)
    rs = jax.block_until_ready(jax.jit(trainer.init)(jax.random.PRNGKey(seed)))
    samples = config.batch_size

    # the whole update
    upd, upd_compile = _compile(trainer.update, rs)
    upd_s, upd_cpu, upd_walls, (rs, _m) = _timed(upd, (rs,), repeats, chain=True)

    # collect and learn apart
    collect = lambda r: trainer.collect(r)[:2]  # noqa: E731  (rs, data): the un-flat traj is not needed
    col, col_compile = _compile(collect, rs)
    col_s, _, col_walls, (rs, data) = _timed(col, (rs,), repeats, chain=True)
    lrn, lrn_compile = _compile(trainer.learn, rs, data)
    lrn_s, _, lrn_walls, _ = _timed(lrn, (rs, data), repeats, chain=False)

    # the networks alone, on the states of that collect
    network_only, pieces = _network_fns(config, trainer)
    tr, adv, ret = data
    key = jax.random.PRNGKey(seed + 1)
    net_args = (rs.actor_params, rs.critic_params, tr, adv, ret, key)
    net, net_compile = _compile(network_only, *net_args)
    net_s, _, net_walls, _ = _timed(net, net_args, repeats, chain=False)

    # FLOPs per sample from loop-free pieces (one minibatch; per-sample = total / minibatch size)
    mb = pieces["mb"]
    tr_mb, adv_mb, ret_mb = jax.tree.map(lambda x: x[:mb], (tr, adv, ret))
    per_sample = {
        "actor_fwd": _flops(pieces["actor_fwd"], rs.actor_params, tr_mb) / mb,
        "critic_fwd": _flops(pieces["critic_fwd"], rs.critic_params, tr_mb) / mb,
        "actor_fwd_bwd": _flops(pieces["actor_fwd_bwd"], rs.actor_params, tr_mb, adv_mb) / mb,
        "critic_fwd_bwd": _flops(pieces["critic_fwd_bwd"], rs.critic_params, tr_mb, ret_mb) / mb,
    }
    rollout_flops = (per_sample["actor_fwd"] + per_sample["critic_fwd"]
                     + per_sample["critic_fwd"] / config.rollout_steps)
    learn_flops = config.update_epochs * (per_sample["actor_fwd_bwd"] + per_sample["critic_fwd_bwd"])
    per_env_step = rollout_flops + learn_flops
    update_flops = per_env_step * samples
    return {
        "num_envs": config.num_envs,
        "rollout_steps": config.rollout_steps,
        "samples_per_update": samples,
        "update_epochs": config.update_epochs,
        "num_minibatches": config.num_minibatches,
        "minibatch": mb,
        "env_steps_per_s": samples / upd_s,
        "cpu_env_steps_per_s": samples / upd_cpu,  # per second of CPU time (all threads)
        "update_s": upd_s,
        "update_walls_s": upd_walls,
        "compile_update_s": upd_compile,
        "collect_s": col_s,
        "learn_s": lrn_s,
        "network_s": net_s,
        "compile_collect_s": col_compile,
        "compile_learn_s": lrn_compile,
        "compile_network_s": net_compile,
        "collect_walls_s": col_walls,
        "learn_walls_s": lrn_walls,
        "network_walls_s": net_walls,
        "train_over_network": upd_s / net_s,
        "flops_per_sample": per_sample,
        "flops_per_env_step": per_env_step,
        "flops_per_env_step_rollout": rollout_flops,
        "flops_per_env_step_learn": learn_flops,
        "flops_per_agent_step": per_env_step / config.env.num_uavs,
        "flops_per_update": update_flops,
        "achieved_flop_per_s": update_flops / upd_s,
        "network_flop_per_s": update_flops / net_s,
    }


# ------------------------------------------------------------------------------------ time-to
def _time_to(preset: str, target: float, budget_s: float, seed: int, poll_s: float = 3.0) -> dict:
    """Train `preset` in a subprocess until the eval detection probability reaches `target`."""
    with tempfile.TemporaryDirectory(prefix="bench_train_") as tmp:
        out = os.path.join(tmp, "run")
        cmd = [sys.executable, "-m", "oc_mappo_jax.cli.main", "train", "--preset", preset, "--out", out,
               "--num-updates", "1000", "--log-every", "5", "--no-progress", "--seed", str(seed)]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        metrics = os.path.join(out, "metrics.jsonl")
        result = {"preset": preset, "target": target, "budget_s": budget_s, "reached": False,
                  "command": " ".join(cmd[1:])}
        best, last = None, None
        read = 0
        try:
            while True:
                if os.path.exists(metrics):
                    with open(metrics) as f:
                        f.seek(read)
                        chunk = f.read()
                    complete = chunk[: chunk.rfind("\n") + 1]  # a line still being written waits
                    read += len(complete)
                    for line in complete.splitlines():
                        rec = json.loads(line)
                        if "eval_detection_prob_predicted" not in rec:
                            continue
                        ev = rec["eval_detection_prob_predicted"]  # one per seed
                        p = sum(ev) / len(ev)
                        last = {"update": rec["update"] + 1, "env_steps": rec["env_steps"],
                                "run_wall_s": rec["wall_s"], "eval_detection_prob": p}
                        best = p if best is None else max(best, p)
                        if p >= target:
                            result.update(reached=True, **last, bench_wall_s=time.perf_counter() - t0)
                            return result
                if proc.poll() is not None:
                    err = proc.stderr.read() if proc.stderr else ""
                    result.update(exited=proc.returncode, stderr_tail=err[-2000:])
                    break
                if time.perf_counter() - t0 > budget_s:
                    break
                time.sleep(poll_s)
            result.update(bench_wall_s=time.perf_counter() - t0, best_eval_detection_prob=best,
                          last_block=last)
            return result
        finally:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            if proc.stderr:
                proc.stderr.close()


# ---------------------------------------------------------------------------------------- main
def _rollout_for(args, i: int, n: int) -> int:
    r = args.rollout_steps
    if r is None:
        return _DEFAULT_ROLLOUT.get(n, _DEFAULT_ROLLOUT_OTHER)
    if len(r) == 1:
        return r[0]
    if len(r) != len(args.num_envs):
        raise ValueError(f"--rollout-steps: give one value or one per --num-envs ({len(args.num_envs)})")
    return r[i]


def run(args: argparse.Namespace) -> int:
    import jax

    from ..agents.config import default_config
    from ..cli.common import env_from_args

    params, spread = env_from_args(args)
    if args.updates < 1:
        raise ValueError("--updates: must be >= 1")
    if args.matmul_size < 1 or args.matmul_repeats < 1:
        raise ValueError("--matmul-size, --matmul-repeats: must be >= 1")
    if args.time_to is not None and not 0.0 < args.time_to <= 1.0:
        raise ValueError(f"--time-to: a detection probability in (0, 1], got {args.time_to}")
    configs = []
    for i, n in enumerate(args.num_envs):
        r = _rollout_for(args, i, n)
        base = default_config(args.preset, env=params, target_spread=spread)
        mbs = _pick_minibatches(base.num_minibatches, n * r, args.num_minibatches)
        configs.append(default_config(args.preset, env=params, target_spread=spread, num_envs=n,
                                      rollout_steps=r, num_minibatches=mbs))

    cache_was = jax.config.jax_enable_compilation_cache
    if not args.compile_cache:
        jax.config.update("jax_enable_compilation_cache", False)
    try:
        matmul = _measure_matmul(args.matmul_size, args.matmul_repeats)
        print(f"matmul {args.matmul_size}x{args.matmul_size} f32: {matmul['flop_per_s'] / 1e9:,.1f} GFLOP/s "
              f"(best of {args.matmul_repeats})", flush=True)
        rows = []
        for config in configs:
            row = _measure(config, args.updates, args.seed)
            row["over_matmul"] = row["achieved_flop_per_s"] / matmul["flop_per_s"]
            row["network_over_matmul"] = row["network_flop_per_s"] / matmul["flop_per_s"]
            rows.append(row)
            _print_row(row, header=len(rows) == 1)
    finally:
        jax.config.update("jax_enable_compilation_cache", cache_was)
    _print_flops(rows, params.num_uavs)

    time_to = None
    if args.time_to is not None:
        print(f"time-to {args.time_to}: training preset {args.preset} (budget {args.budget_s:.0f} s) ...",
              flush=True)
        time_to = _time_to(args.preset, args.time_to, args.budget_s, args.seed)
        if time_to["reached"]:
            print(f"  reached {time_to['eval_detection_prob']:.3f} after {time_to['update']} updates, "
                  f"{time_to['env_steps']:,} env-steps, {time_to['run_wall_s']:.0f} s of training "
                  f"({time_to['bench_wall_s']:.0f} s with start-up)")
        else:
            print(f"  not reached in {time_to['bench_wall_s']:.0f} s; "
                  f"best {time_to['best_eval_detection_prob']}")

    out = {
        "bench": "train",
        "preset": args.preset,
        "params": params.to_dict(),
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "cpu_count": os.cpu_count(),
        "jax_version": jax.__version__,
        "compile_cache": bool(args.compile_cache),
        "configs": [c.to_dict() for c in configs],
        "notes": [
            "env-steps/s = N x R / best wall time of --updates chained update calls (after a warm-up)",
            "collect = rollout + GAE, learn = PPO epochs x minibatches, each jitted apart",
            "network = actor N x R + critic 2 x N x R forwards, then epochs x minibatches of actor "
            "and critic forward + backward (SGD step), on the states of one collect, no env",
            "FLOPs: XLA cost_analysis() of loop-free single-minibatch functions, combined by hand "
            "(cost_analysis counts a scan body once)",
            "achieved FLOP/s = training FLOPs per update / update time; matmul = best n x n f32 matmul",
        ],
        "matmul": matmul,
        "rows": rows,
        "time_to": time_to,
    }
    if args.json:
        write_results(args.json, out)
    return 0


def _print_row(row: dict, header: bool) -> None:
    if header:
        print(f"{'N':>5} {'R':>4} {'env-st/s':>9} {'compile s':>9} {'update s':>8} {'collect s':>9} "
              f"{'learn s':>8} {'net s':>7} {'train/net':>9} {'GFLOP/s':>8} {'/matmul':>7}")
    print(f"{row['num_envs']:>5} {row['rollout_steps']:>4} {row['env_steps_per_s']:>9,.0f} "
          f"{row['compile_update_s']:>9.1f} {row['update_s']:>8.3f} {row['collect_s']:>9.3f} "
          f"{row['learn_s']:>8.3f} {row['network_s']:>7.3f} {row['train_over_network']:>9.2f} "
          f"{row['achieved_flop_per_s'] / 1e9:>8.2f} {row['over_matmul']:>7.3f}", flush=True)


def _print_flops(rows: list[dict], num_uavs: int) -> None:
    m = 1e6
    for row in rows:
        ps = row["flops_per_sample"]
        print(f"FLOPs, N={row['num_envs']} R={row['rollout_steps']} (minibatch {row['minibatch']}): "
              f"per sample actor fwd {ps['actor_fwd'] / m:.2f} M, critic fwd {ps['critic_fwd'] / m:.2f} M, "
              f"actor fwd+bwd {ps['actor_fwd_bwd'] / m:.2f} M, "
              f"critic fwd+bwd {ps['critic_fwd_bwd'] / m:.2f} M")
        print(f"  per env-step of training {row['flops_per_env_step'] / m:.2f} MFLOP (rollout "
              f"{row['flops_per_env_step_rollout'] / m:.2f} + learn "
              f"{row['flops_per_env_step_learn'] / m:.2f}, "
              f"{row['update_epochs']} epochs); per agent-step ({num_uavs} UAVs) "
              f"{row['flops_per_agent_step'] / m:.2f} MFLOP")

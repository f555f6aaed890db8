"""`oc-mappo bench env`: env-only throughput, JAX against the NumPy reference, in one run.

What is measured, per batch size N:
- JAX: `jax.jit` of a `lax.scan` over `--steps` steps of a `jax.vmap`-ed env step over N envs.
  Actions are random, drawn uniformly among the available ones (info["avail"] of the previous
  step); an env whose episode ends (truncated at max_steps, or terminated) restarts from the reset
  state (one for all envs: they play the same scenario). The reward is summed into the carry, so nothing the env computes is dead code except the
  observation: the main rows use `step_state`, which never builds it. The "obs" row uses `step` and
  carries the last observation out of the loop, so XLA has to build it on every step.
  Compile time is measured apart (lower + compile, with the persistent compilation cache off
  unless `--compile-cache`); the best of `--repeats` timed calls is kept, as env-steps per second
  of wall time and per second of the process's CPU time (the latter is what a busy, shared
  machine does not distort). `--prng` picks the key implementation (JAX's default threefry2x32 is
  a rolled loop on CPU; philox2x32 is one fused kernel); `--chunk C` runs all steps of C envs at
  a time (cache blocking).
- NumPy loop: the reference `np_step`, one env after another in a Python loop, gym-style, with the
  same random masked actions and resets. At large N it times fewer steps (at least one full sweep
  over the N envs, up to `--numpy-budget-s`); the rate is env-steps/s either way.
- NumPy batched: the reference `NumpyBatchEnv` on all N envs at once.
- Memory: XLA's own figure for the compiled loop (arguments + outputs + temporaries), and the
  growth of the process's peak RSS (ru_maxrss) over each measurement (0 when an earlier, larger
  peak already covered it).

`--devices 2` forces two XLA host devices (the flag must be set before JAX starts, so the command
re-executes itself with XLA_FLAGS set) and also measures the batch split over them with
`jax.shard_map`, next to the one-device figure.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time

_DEVICES_ENV = "OC_MAPPO_BENCH_ENV_DEVICES"  # set in the re-executed child, stops a second re-exec
_DEFAULT_NUM_ENVS = (1, 10, 768, 4096)


def _ints_or_none(s: str) -> tuple[int, ...]:
    from ..cli.common import positive_ints

    return () if s.strip().lower() in ("", "none") else positive_ints(s)


def add_args(p: argparse.ArgumentParser) -> None:
    from ..cli.common import add_common_args, positive_ints

    add_common_args(p, out_required=False)
    p.set_defaults(preset="paper")
    g = p.add_argument_group("benchmark")
    g.add_argument("--num-envs", type=positive_ints, default=_DEFAULT_NUM_ENVS,
                   help="batch sizes N, comma-separated (default 1,10,768,4096)")
    g.add_argument("--steps", type=int, default=None,
                   help="JAX steps per timed call (default: about 2M env-steps per call, 600..3000 steps)")
    g.add_argument("--repeats", type=int, default=5, help="timed calls per measurement; the best is kept")
    g.add_argument("--numpy-budget-s", type=float, default=2.0,
                   help="wall time per NumPy measurement (at least one step of every env is timed)")
    g.add_argument("--no-numpy", action="store_true", help="measure JAX only")
    g.add_argument("--obs-num-envs", type=_ints_or_none, default=(768,),
                   help="batch sizes that also get the row with observations built ('none' for none; "
                        "default 768)")
    g.add_argument("--prng", default="threefry2x32",
                   choices=("threefry2x32", "philox2x32", "philox4x32", "rbg", "unsafe_rbg"),
                   help="JAX PRNG implementation of the per-env keys (default: JAX's default, threefry2x32)")
    g.add_argument("--chunk", type=int, default=0,
                   help="cache blocking: run all steps of CHUNK envs at a time (lax.map over chunks); 0 = off")
    g.add_argument("--devices", type=int, default=1,
                   help="force this many XLA host devices and also measure the batch sharded over them")
    g.add_argument("--compile-cache", action="store_true",
                   help="let the persistent compilation cache serve the compiles (default: off while "
                        "measuring, so compile s is a real compile)")
    g.add_argument("--json", default="results/bench_env.json", help="where to write the results")


# ----------------------------------------------------------------------------------------- JAX
def _jax_runner(params, steps: int, with_obs: bool, chunk: int = 0):
    """-> (init(key, n) -> carry, loop(carry) -> carry): `steps` env steps of a batch of envs."""
    import jax
    import jax.numpy as jnp

    from ..env import reset, step, step_state
    from ..env.core import available_actions

    u = params.num_uavs

    def policy(uniform, avail):
        """Uniform among the available actions of each UAV: the k-th True of avail, k ~ U{0..n-1}.
        It ends in an argmax, as a network policy's sampling does: XLA materialises a reduction,
        where an all-elementwise sampler would be fused into (recomputed by) every consumer of
        the actions."""
        a = avail.astype(jnp.int32)
        n = a[:, 0] + a[:, 1] + a[:, 2]
        k = jnp.minimum((uniform * n).astype(jnp.int32), n - 1)
        rank = jnp.stack([jnp.zeros_like(n), a[:, 0], a[:, 0] + a[:, 1]], axis=-1)  # of each action
        return jnp.argmax(avail & (rank == k[:, None]), axis=-1).astype(jnp.int32)

    def draw(key):
        """-> (next key, key for the env step, U uniforms) from one hash of `key`: on CPU each
        threefry call is a loop of its own (split, then uniform, would be two)."""
        typed = jnp.issubdtype(key.dtype, jax.dtypes.prng_key)
        width = jax.random.key_data(key).shape[-1] if typed else key.shape[-1]
        bits = jax.random.bits(key, (2 * width + u,), jnp.uint32)
        wrap = (lambda b: jax.random.wrap_key_data(b, impl=jax.random.key_impl(key))) if typed else (lambda b: b)
        uniform = jax.lax.bitcast_convert_type((bits[2 * width :] >> 9) | jnp.uint32(0x3F800000), jnp.float32) - 1.0
        return wrap(bits[:width]), wrap(bits[width : 2 * width]), uniform

    def reset_one(key):
        obs, state = reset(key, params)
        return {"state": state, "avail": available_actions(state, params), "obs": obs}

    def step_one(c, s0):
        key, k_s, uniform = draw(c["key"])
        actions = policy(uniform, c["avail"])
        if with_obs:
            obs, state, reward, term, trunc, info = step(k_s, c["state"], actions, params)
        else:
            state, reward, term, trunc, info = step_state(k_s, c["state"], actions, params)
        done = term | trunc
        pick = lambda a, b: jnp.where(done, a, b)  # noqa: E731  reset where the episode ended
        out = {
            "key": key,
            "state": jax.tree.map(pick, s0["state"], state),
            "avail": pick(s0["avail"], info["avail"]),
            "ret": c["ret"] + reward,
            "episodes": c["episodes"] + done.astype(jnp.int32),
        }
        if with_obs:
            out["obs"] = pick(s0["obs"], obs)
        return out

    def init(key, n):
        # One reset state for every env (they all play the same scenario): an ended episode
        # restarts from it, read from cache instead of from a per-env copy of the map.
        k_env, k_run = jax.random.split(key)
        s0 = reset_one(k_env)
        if not with_obs:
            s0.pop("obs")
        tile = lambda x: jnp.broadcast_to(x, (n,) + x.shape)  # noqa: E731
        carry = {
            "key": jax.random.split(k_run, n),
            "state": jax.tree.map(tile, s0["state"]),
            "avail": tile(s0["avail"]),
            "ret": jnp.zeros(n, jnp.float32),
            "episodes": jnp.zeros(n, jnp.int32),
        }
        if with_obs:
            carry["obs"] = tile(s0["obs"])
        return carry, s0

    def scan_steps(carry, s0):
        body = lambda c, _: (jax.vmap(step_one, in_axes=(0, None))(c, s0), None)  # noqa: E731
        return jax.lax.scan(body, carry, None, length=steps)[0]

    def loop(carry, s0):
        n = carry["ret"].shape[0]
        if not chunk or chunk >= n:
            return scan_steps(carry, s0)
        # Cache blocking: all steps of `chunk` envs at a time (their maps stay in L2), then the next
        # chunk. Envs are independent, so this is the same computation in another order.
        split = lambda x: x.reshape((n // chunk, chunk) + x.shape[1:])  # noqa: E731
        out = jax.lax.map(lambda c: scan_steps(c, s0), jax.tree.map(split, carry))
        return jax.tree.map(lambda x: x.reshape((n,) + x.shape[2:]), out)

    return init, loop


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def _mem_bytes(compiled) -> int | None:
    try:
        m = compiled.memory_analysis()
        return int(m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes
                   - m.alias_size_in_bytes)
    except Exception:  # not every backend reports it
        return None


def _measure_jax(params, n: int, steps: int, repeats: int, seed: int, *, with_obs=False, mesh=None,
                 prng: str = "threefry2x32", chunk: int = 0):
    import jax
    import numpy as np

    rss0 = _maxrss_mb()
    if chunk and n % chunk:
        raise ValueError(f"--chunk: {chunk} does not divide the batch size {n}")
    init, loop = _jax_runner(params, steps, with_obs, chunk)
    key = jax.random.PRNGKey(seed) if prng == "threefry2x32" else jax.random.key(seed, impl=prng)
    carry, s0 = jax.jit(init, static_argnums=1)(key, n)
    if mesh is not None:
        from jax.sharding import NamedSharding, PartitionSpec as P

        spec = P(mesh.axis_names[0])
        shard = NamedSharding(mesh, spec)
        carry = jax.device_put(carry, shard)
        s0 = jax.device_put(s0, NamedSharding(mesh, P()))
        fn = jax.jit(jax.shard_map(loop, mesh=mesh, in_specs=(spec, P()), out_specs=spec),
                     donate_argnums=0)
    else:
        fn = jax.jit(loop, donate_argnums=0)
    jax.block_until_ready(carry)
    t0 = time.perf_counter()
    compiled = fn.lower(carry, s0).compile()
    compile_s = time.perf_counter() - t0
    carry = jax.block_until_ready(compiled(carry, s0))  # warm-up call
    best = best_cpu = float("inf")
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        carry = jax.block_until_ready(compiled(carry, s0))
        best = min(best, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    if not np.isfinite(float(carry["ret"].sum())):
        raise RuntimeError(f"JAX env returned NaN reward at N={n}")
    return {
        "steps_per_s": n * steps / best,
        "cpu_steps_per_s": n * steps / best_cpu,  # per second of CPU time, all threads: immune to a busy machine
        "best_call_s": best,
        "steps": steps,
        "compile_s": compile_s,
        "xla_mem_mb": None if (b := _mem_bytes(compiled)) is None else b / 2**20,
        "maxrss_delta_mb": _maxrss_mb() - rss0,
    }


# --------------------------------------------------------------------------------------- NumPy
def _np_masked_uniform(rng, avail):
    """Same policy as the JAX runner: uniform among the available actions; avail [..., U, 3]."""
    import numpy as np

    avail = np.asarray(avail, bool)
    n = avail.sum(-1)
    k = np.minimum((rng.random(n.shape) * n).astype(np.int64), n - 1)
    rank = np.cumsum(avail, -1) - 1
    return np.argmax(avail & (rank == k[..., None]), -1).astype(np.int32)


def _measure_numpy_loop(params, n: int, budget_s: float, seed: int):
    """Gym-style: each env stepped in turn by a Python loop over the reference `np_step` (float64,
    plain loops over cells), round robin over the N envs until the budget is spent."""
    import numpy as np

    from ..reference import np_available_actions, np_reset, np_step

    rss0 = _maxrss_mb()
    rng = np.random.default_rng(seed)
    s_reset = np_reset(params)
    avail0 = np.asarray(np_available_actions(s_reset["pos"], s_reset["heading"], params))
    states = [dict(s_reset) for _ in range(n)]  # np_step never writes into its input state
    avails = [avail0] * n
    total = 0.0
    done_steps, chunk = 0, min(n, 64)  # check the clock every `chunk` env-steps
    t0, c0 = time.perf_counter(), time.process_time()
    # Env i steps at k = i, i + n, ...: a gym-style round robin over the N envs, stopped when the
    # budget is spent (one sweep of 4096 envs would take ~30 s), so at large N it times fewer steps
    # per env than JAX does; env-steps/s does not depend on how many were timed.
    while done_steps < 10 or time.perf_counter() - t0 < budget_s:
        for j in range(done_steps, done_steps + chunk):
            i = j % n
            states[i], r, info = np_step(states[i], _np_masked_uniform(rng, avails[i]), params)
            total += float(r)
            if states[i]["t"] >= params.max_steps:
                states[i], avails[i] = dict(s_reset), avail0
            else:
                avails[i] = info["avail"]
        done_steps += chunk
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    return {"steps_per_s": done_steps / dt, "cpu_steps_per_s": done_steps / dc,
            "env_steps_timed": done_steps, "wall_s": dt,
            "maxrss_delta_mb": _maxrss_mb() - rss0, "reward_sum": total}


def _measure_numpy_batch(params, n: int, budget_s: float, seed: int):
    """The vectorised reference (`NumpyBatchEnv`, float32, auto-reset) on all N envs at once, same
    policy, batched steps until the budget is spent (at least one)."""
    import numpy as np

    from ..reference import NumpyBatchEnv

    rss0 = _maxrss_mb()
    rng = np.random.default_rng(seed)
    env = NumpyBatchEnv(params, n)
    avail = env.reset()
    steps = 0
    t0, c0 = time.perf_counter(), time.process_time()
    while steps == 0 or time.perf_counter() - t0 < budget_s:
        a = _np_masked_uniform(rng, avail)
        avail = env.step(a)
        steps += 1
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    return {"steps_per_s": n * steps / dt, "cpu_steps_per_s": n * steps / dc, "steps": steps, "wall_s": dt,
            "maxrss_delta_mb": _maxrss_mb() - rss0}


# ---------------------------------------------------------------------------------------- main
def _default_steps(n: int) -> int:
    return int(min(3000, max(600, round(2_000_000 / n / 60) * 60)))


def _reexec_with_devices(k: int) -> int:
    env = dict(os.environ)
    flags = env.get("XLA_FLAGS", "")
    env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={k}".strip()
    env[_DEVICES_ENV] = str(k)
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, [sys.executable, *sys.orig_argv[1:]], env)
    return 1  # not reached


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def run(args: argparse.Namespace) -> int:
    import jax

    from ..cli.common import env_from_args

    if args.devices > 1 and jax.device_count() < args.devices:
        if os.environ.get(_DEVICES_ENV):
            raise ValueError(f"--devices: asked for {args.devices}, JAX sees {jax.device_count()}")
        return _reexec_with_devices(args.devices)  # XLA reads the flag only at start-up
    params, _spread = env_from_args(args)
    if args.repeats < 1:
        raise ValueError("--repeats: must be >= 1")
    have_ref = not args.no_numpy
    if have_ref:
        try:
            import oc_mappo_jax.reference  # noqa: F401
        except ImportError as e:
            print(f"note: NumPy reference not importable ({e}); JAX only", file=sys.stderr)
            have_ref = False
    mesh = None
    if args.devices > 1:
        mesh = jax.make_mesh((args.devices,), ("env",), devices=jax.devices()[: args.devices])

    cache_was = jax.config.jax_enable_compilation_cache
    if not args.compile_cache:
        jax.config.update("jax_enable_compilation_cache", False)
    try:
        rows = _measure_all(args, params, have_ref, mesh)
    finally:
        jax.config.update("jax_enable_compilation_cache", cache_was)
    _write_json(args, params, rows)
    return 0


def _measure_all(args, params, have_ref: bool, mesh) -> list:
    rows = []
    for n in sorted(args.num_envs):
        steps = args.steps or _default_steps(n)
        variants = [("step_state", False, None)]
        if n in args.obs_num_envs:
            variants.append(("step+obs", True, None))
        if mesh is not None and n % args.devices == 0:
            variants.append((f"step_state x{args.devices}dev", False, mesh))
        for label, with_obs, m in variants:
            st = max(60, steps // 10) if with_obs else steps  # building the obs costs ~10x the step
            row = {"num_envs": n, "measured": label,
                   "jax": _measure_jax(params, n, st, args.repeats, args.seed, with_obs=with_obs, mesh=m,
                                       prng=args.prng, chunk=args.chunk)}
            if have_ref and label == "step_state":
                row["numpy_loop"] = _measure_numpy_loop(params, n, args.numpy_budget_s, args.seed)
                row["numpy_batch"] = _measure_numpy_batch(params, n, args.numpy_budget_s, args.seed)
                row["jax_over_loop"] = row["jax"]["steps_per_s"] / row["numpy_loop"]["steps_per_s"]
                row["jax_over_batch"] = row["jax"]["steps_per_s"] / row["numpy_batch"]["steps_per_s"]
                # the same ratios per second of CPU time (robust to other processes on the machine)
                row["cpu_jax_over_loop"] = row["jax"]["cpu_steps_per_s"] / row["numpy_loop"]["cpu_steps_per_s"]
                row["cpu_jax_over_batch"] = row["jax"]["cpu_steps_per_s"] / row["numpy_batch"]["cpu_steps_per_s"]
            rows.append(row)
            _print_row(row, header=len(rows) == 1)
    return rows


def _write_json(args, params, rows) -> None:
    import jax

    out = {
        "bench": "env",
        "preset": args.preset,
        "params": params.to_dict(),
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "cpu_count": os.cpu_count(),
        "jax_version": jax.__version__,
        "prng": args.prng,
        "compile_cache": bool(args.compile_cache),
        "chunk": args.chunk,
        "load_average": os.getloadavg(),
        "notes": [
            ("env-steps/s = environments x steps / best wall time of --repeats calls; cpu_steps_per_s "
            "divides by the process's CPU time instead (all threads), which other processes do not inflate"),
            ("measured=step_state: no observation (under jit an unused obs is dead code anyway); "
            "measured=step+obs: step() with the observation carried out of the loop, so built every step"),
            "random actions uniform among info['avail']; envs reset to their reset state at episode end",
            ("numpy_loop: np_step on one env after another (round robin over the N envs) until the time "
            "budget is spent, so at large N far fewer steps than JAX are timed (env_steps_timed)"),
            "numpy_batch: NumpyBatchEnv (float32, auto-reset) on all N envs at once",
            ("xla_mem_mb: XLA's arguments + outputs + temporaries of the compiled loop (per device when "
            "sharded); maxrss_delta_mb: growth of the process's peak RSS over the measurement"),
        ],
        "rows": rows,
    }
    if args.json:
        from ..runs import write_results

        write_results(args.json, out)


def _print_row(row: dict, header: bool) -> None:
    if header:
        print(f"{'N':>5} {'measured':<18} {'JAX st/s':>11} {'per CPU-s':>11} {'compile s':>9} {'steps':>5} "
              f"{'NP-loop st/s':>12} {'NP-batch st/s':>13} {'JAX/loop':>8} {'JAX/batch':>9} "
              f"{'XLA MB':>7} {'dRSS MB':>7}")
    j = row["jax"]
    lp, bt = row.get("numpy_loop"), row.get("numpy_batch")
    print(f"{row['num_envs']:>5} {row['measured']:<18} {j['steps_per_s']:>11,.0f} {j['cpu_steps_per_s']:>11,.0f} "
          f"{j['compile_s']:>9.2f} {j['steps']:>5} {_fmt(lp and lp['steps_per_s'], '>12,.0f'):>12} "
          f"{_fmt(bt and bt['steps_per_s'], '>13,.0f'):>13} {_fmt(row.get('jax_over_loop'), '>8.0f'):>8} "
          f"{_fmt(row.get('jax_over_batch'), '>9.1f'):>9} {_fmt(j['xla_mem_mb'], '>7.1f'):>7} "
          f"{j['maxrss_delta_mb']:>7.1f}", flush=True)

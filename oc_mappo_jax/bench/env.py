"""`oc-mappo bench env`: env-only throughput against the machine's memory bound and the NumPy env.

In one run, at batch size N (default 768, the paper preset):
- JAX: `lax.scan` over `steps` steps of `jax.vmap(step_state)` over N envs, with random actions
  drawn among the available ones and a reset where an episode ends (so nothing is dead code but the
  observation, which the trainer never builds either). Best of `repeats` calls.
- bytes per env-step: XLA's "bytes accessed" of one vmapped step (loop-free, so counted right),
  over N; the floor is one read and one write of the H x W f32 map (2 x 4 H W bytes).
- streaming bandwidth: one fused read + write pass over N maps' worth of f32, same working set.
  bound_fraction = steps/s x XLA bytes per step / bandwidth: how near the memory roofline the env
  runs given what it moves; floor_fraction = the same with the floor's bytes.
- NumPy: the reference `NumpyBatchEnv` (float32) on the same N envs and policy.
"""

from __future__ import annotations

import time

from .common import best_time, compiled, cost, line, preset_name, stream_bandwidth


def random_policy(uniform, avail):
    """Uniform among the available actions [U, 3] of each UAV: the k-th True, k ~ U{0..n-1}."""
    import jax.numpy as jnp

    a = avail.astype(jnp.int32)
    n = a[:, 0] + a[:, 1] + a[:, 2]
    k = jnp.minimum((uniform * n).astype(jnp.int32), n - 1)
    rank = jnp.stack([jnp.zeros_like(n), a[:, 0], a[:, 0] + a[:, 1]], axis=-1)
    return jnp.argmax(avail & (rank == k[:, None]), axis=-1).astype(jnp.int32)


def make_runner(params, steps: int):
    """-> (init(key, n) -> (carry, s0), one_step(carry, s0) -> carry, loop(carry, s0) -> carry)."""
    import jax
    import jax.numpy as jnp

    from ..env import reset, step_state
    from ..env.core import available_actions

    u = params.num_uavs

    def draw(key):
        """-> (next key, the env step's key, U uniforms) from ONE threefry call: on CPU each call
        is a rolled loop of its own, and split-then-uniform would be two of them."""
        bits = jax.random.bits(key, (4 + u,), jnp.uint32)
        uniform = jax.lax.bitcast_convert_type((bits[4:] >> 9) | jnp.uint32(0x3F800000), jnp.float32) - 1.0
        return bits[:2], bits[2:4], uniform

    def step_one(c, s0):
        key, k_step, uniform = draw(c["key"])
        actions = random_policy(uniform, c["avail"])
        state, reward, term, trunc, info = step_state(k_step, c["state"], actions, params)
        done = term | trunc
        pick = lambda a, b: jnp.where(done, a, b)  # noqa: E731  reset where the episode ended
        return {"key": key, "state": jax.tree.map(pick, s0["state"], state),
                "avail": pick(s0["avail"], info["avail"]), "ret": c["ret"] + reward}

    def init(key, n):
        k_env, k_run = jax.random.split(key)
        _, state = reset(k_env, params)
        s0 = {"state": state, "avail": available_actions(state, params)}
        tile = lambda x: jnp.broadcast_to(x, (n,) + x.shape)  # noqa: E731
        return {"key": jax.random.split(k_run, n), **jax.tree.map(tile, s0),
                "ret": jnp.zeros(n, jnp.float32)}, s0

    def one_step(carry, s0):
        return jax.vmap(step_one, in_axes=(0, None))(carry, s0)

    def loop(carry, s0):
        return jax.lax.scan(lambda c, _: (one_step(c, s0), None), carry, None, length=steps)[0]

    return init, one_step, loop


def numpy_rate(params, n: int, budget_s: float, seed: int) -> float:
    """env-steps/s of `NumpyBatchEnv` on n envs with the same random policy (at least one step)."""
    import numpy as np

    from ..reference.batch import NumpyBatchEnv

    rng = np.random.default_rng(seed)
    env = NumpyBatchEnv(params, n)
    avail = env.reset()
    steps, t0 = 0, time.perf_counter()
    while steps == 0 or time.perf_counter() - t0 < budget_s:
        cnt = avail.sum(-1)
        k = np.minimum((rng.random(cnt.shape) * cnt).astype(np.int64), cnt - 1)
        avail = env.step(np.argmax(avail & (np.cumsum(avail, -1) - 1 == k[..., None]), -1))
        steps += 1
    return n * steps / (time.perf_counter() - t0)


def measure(params, *, num_envs: int = 768, steps: int = 600, repeats: int = 3, numpy_budget_s: float = 2.0,
            seed: int = 0) -> dict:
    """The figures of one run at batch size num_envs (the module docstring says what each is);
    `steps` env steps per timed call, the best of `repeats` calls; the NumPy row runs for about
    numpy_budget_s seconds."""
    import jax
    import numpy as np

    n, h, w = num_envs, params.height, params.width
    init, one_step, loop = make_runner(params, steps)
    carry, s0 = jax.jit(init, static_argnums=1)(jax.random.PRNGKey(seed), n)
    step_cost = cost(one_step, carry, s0)
    fn, compile_s = compiled(loop, carry, s0, donate=(0,))
    best, carry = best_time(fn, carry, s0, repeats=repeats, chain=True)
    if not np.isfinite(float(carry["ret"].sum())):
        raise RuntimeError("bench env: non-finite reward")
    rate = n * steps / best
    bandwidth = stream_bandwidth(n * h * w)
    bytes_step = step_cost["bytes"] / n
    floor = 2.0 * 4 * h * w
    np_rate = numpy_rate(params, n, numpy_budget_s, seed)
    res = {
        "num_envs": n, "steps": steps, "compile_s": compile_s,
        f"steps_per_s_{n}": rate,
        "bytes_per_step": bytes_step, "flops_per_step": step_cost["flops"] / n, "floor_bytes_per_step": floor,
        "stream_bytes_per_s": bandwidth,
        "bound_steps_per_s": bandwidth / bytes_step, "floor_bound_steps_per_s": bandwidth / floor,
        "bound_fraction": rate * bytes_step / bandwidth, "floor_fraction": rate * floor / bandwidth,
        "numpy_batch_steps_per_s": np_rate, "over_numpy_batch": rate / np_rate,
    }
    print(f"bench env: preset {preset_name(params)} {h}x{w}, {params.num_uavs} UAVs, N={n}, {steps} steps/call "
          f"(compile {compile_s:.1f} s)")
    print(line(f"env-steps/s at N={n}", rate, "st/s", "NumPy batched env", np_rate, "st/s"))
    print(line("bytes per env-step (XLA)", bytes_step, "B", "floor: map read + write", floor, "B"))
    print(line("bytes/s moved", rate * bytes_step, "B/s", "streaming bandwidth", bandwidth, "B/s"))
    print(line("env-steps/s", rate, "st/s", "floor-bytes bound", bandwidth / floor, "st/s"))
    return res

"""What every bench shares: timing, XLA's cost figures, and the machine's own yardsticks (f32 matmul
rate, streaming bandwidth), measured in the same run as the figure they are compared with."""

from __future__ import annotations

import contextlib
import os
import time

PRESET = "paper"  # the scenario every bench measures unless told otherwise (the CLI's --preset default)


def preset_name(params) -> str:
    """The first preset whose EnvParams these are (what the printed lines call the scenario), else
    "custom"."""
    from ..env.presets import PRESETS

    return next((name for name, p in PRESETS.items() if p.env == params), "custom")


def best_time(fn, *args, repeats: int = 3, chain: bool = False):
    """One warm-up call, then `repeats` timed calls; -> (best wall s, last output). chain=True feeds
    each output back as the first argument (a runner state, a donated carry)."""
    import jax

    out = jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        if chain:
            args = (out[0] if isinstance(out, tuple) else out,) + tuple(args[1:])
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best, out


def compiled(fn, *args, donate=()):
    """-> (jax.jit(fn) compiled for args, compile seconds)."""
    import jax

    t0 = time.perf_counter()
    c = jax.jit(fn, donate_argnums=donate).lower(*args).compile()
    return c, time.perf_counter() - t0


def cost(fn, *args) -> dict:
    """XLA's FLOPs and bytes accessed of fn(*args), compiled. For loop-free functions: XLA counts a
    while-loop body (what lax.scan lowers to) once, not once per trip."""
    import jax

    return cost_of(jax.jit(fn).lower(*args).compile())


def cost_of(compiled) -> dict:
    """cost() of an already compiled function (time the same object, compile once)."""
    ca = compiled.cost_analysis()
    if isinstance(ca, (list, tuple)):  # older JAX: one dict per computation
        ca = ca[0] if ca else {}
    ca = ca or {}
    return {"flops": float(ca.get("flops", 0.0)), "bytes": float(ca.get("bytes accessed", 0.0))}


def matmul_rate(n: int = 1024, repeats: int = 5) -> float:
    """FLOP/s of the best jitted f32 n x n matmul: the machine's dense rate in this run."""
    import jax
    import jax.numpy as jnp

    a = jax.random.normal(jax.random.PRNGKey(0), (n, n), jnp.float32)
    s, _ = best_time(jax.jit(lambda a, b: a @ b), a, a, repeats=repeats)
    return 2.0 * n**3 / s


def stream_bandwidth(num_floats: int, repeats: int = 5) -> float:
    """Bytes/s of fused read + write passes over `num_floats` f32 (x -> 0.5 x + 1): the rate a
    memory-bound kernel of that working set can reach on this machine now."""
    import jax
    import jax.numpy as jnp

    passes = 20  # in one program, so a small working set is not timed as call overhead
    x = jnp.ones((num_floats,), jnp.float32)
    f = jax.jit(lambda x: jax.lax.fori_loop(0, passes, lambda _, y: y * 0.5 + 1.0, x))
    s, _ = best_time(f, x, repeats=repeats)
    return 8.0 * num_floats * passes / s


@contextlib.contextmanager
def real_compiles():
    """The persistent compilation cache off: compile times are compiles, not cache reads."""
    import jax

    was = jax.config.jax_enable_compilation_cache
    jax.config.update("jax_enable_compilation_cache", False)
    try:
        yield
    finally:
        jax.config.update("jax_enable_compilation_cache", was)


def machine() -> dict:
    import jax

    return {"backend": jax.default_backend(), "device": str(jax.devices()[0]), "jax": jax.__version__,
            "cpu_count": os.cpu_count(), "load_average": list(os.getloadavg())}


def line(name: str, value: float, unit: str, against: str, other: float, other_unit: str = "") -> str:
    """'name: value unit  vs  against other (ratio)' -- every figure printed beside its comparison."""
    ratio = value / other if other else float("nan")
    return (f"  {name:<34} {value:>12,.4g} {unit:<10} vs {against} {other:,.4g} {other_unit}"
            f"  (ratio {ratio:.3g})")

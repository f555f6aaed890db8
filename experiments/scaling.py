"""Scaling: env throughput and peak memory against the batch size N and the grid size, and the
trainer's compile time and peak memory against the horizon T, the number of updates fused into one
program and the number of environments.

    python experiments/scaling.py                  # about 4 minutes on 2 idle CPU cores
    python experiments/scaling.py --quick          # a smoke run (small sizes, seconds)

- Env: the bench's own runner (`oc_mappo_jax.bench.env.make_runner`: `lax.scan` of the vmapped
  `step_state` with random available actions and resets) at N = 10 ... 16384 on the paper preset,
  and at grid 16 ... 128 with N = 768. Throughput is the best of 5 timed calls; peak memory is
  XLA's own account of the compiled program (arguments + outputs + temporaries - aliased),
  which is what the program needs, not what the allocator happened to keep.
- Trainer: `agents.mappo.make_train(config)` (the whole run under one jit) on the quick preset,
  lowered and compiled for each size, nothing run: compile seconds and XLA's peak memory against
  T (max_steps = rollout_steps), the number of fused updates and num_envs.

Writes results/scaling.json and docs/img/scaling_env.png, docs/img/scaling_train.png.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import jax

from oc_mappo_jax.agents.config import default_config
from oc_mappo_jax.agents.mappo import make_train
from oc_mappo_jax.bench.common import best_time, machine, real_compiles
from oc_mappo_jax.bench.env import make_runner
from oc_mappo_jax.env import get_preset

import fig_common as fc

ROOT = fc.ROOT


def peak_bytes(compiled) -> int:
    m = compiled.memory_analysis()
    return int(m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes - m.alias_size_in_bytes)


def env_point(params, n: int, seed: int = 0, timed: bool = True) -> dict:
    """Throughput (timed=True) and XLA's peak memory of the env alone at batch size n."""
    steps = int(min(6000, max(40, 600_000 // n)))  # each timed call about half a second
    init, _, loop = make_runner(params, steps)
    carry, s0 = jax.jit(init, static_argnums=1)(jax.random.PRNGKey(seed), n)
    t0 = time.perf_counter()
    fn = jax.jit(loop, donate_argnums=(0,)).lower(carry, s0).compile()
    compile_s = time.perf_counter() - t0
    out = {"num_envs": n, "grid": params.height, "steps": steps, "compile_s": compile_s, "peak_bytes": peak_bytes(fn)}
    if timed:
        best, _ = best_time(fn, carry, s0, repeats=5, chain=True)
        out["steps_per_s"] = n * steps / best
    return out


def train_point(config) -> dict:
    """Compile seconds and XLA's peak memory of `make_train(config)` under one jit (nothing run)."""
    t0 = time.perf_counter()
    compiled = jax.jit(make_train(config)).lower(jax.random.PRNGKey(0)).compile()
    return {"num_envs": config.num_envs, "T": config.rollout_steps, "updates": config.num_updates,
            "compile_s": time.perf_counter() - t0, "peak_bytes": peak_bytes(compiled)}


def quick(max_steps: int | None = None, **overrides):
    config = default_config("quick", **overrides)
    if max_steps is None:
        return config
    return dataclasses.replace(config, env=config.env.replace(max_steps=max_steps), rollout_steps=max_steps)


def plot(res: dict, img: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    img.mkdir(parents=True, exist_ok=True)
    title = f"{res['machine']['cpu_count']} {res['machine']['backend']} cores, jax {res['machine']['jax']}"
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    for col, (rows, x, xlabel) in enumerate(((res["env_n"], "num_envs", "environments N (paper preset, 32x32)"),
                                             (res["env_grid"], "grid", "grid side (N = 768)"))):
        xs = [r[x] for r in rows]
        axes[0, col].loglog(xs, [r["steps_per_s"] for r in rows], "o-")
        axes[0, col].set_ylabel("env-steps/s")
        axes[1, col].loglog(xs, [r["peak_bytes"] / 2**20 for r in rows], "o-", label="XLA peak")
        lin = [rows[0]["peak_bytes"] / 2**20 * (v / xs[0]) ** (1 if x == "num_envs" else 2) for v in xs]
        axes[1, col].loglog(xs, lin, "k:", label="linear in N" if x == "num_envs" else "linear in cells")
        axes[1, col].set_ylabel("peak memory (MiB)")
        axes[1, col].set_xlabel(xlabel)
        axes[1, col].legend()
        _ticks_at(axes[:, col], xs)
    env_png = _save(fig, img / "scaling_env.png", f"env alone: throughput and XLA's peak memory ({title})")

    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    for col, (key, x, xlabel) in enumerate((("train_T", "T", "horizon T (= rollout steps)"),
                                            ("train_updates", "updates", "updates fused into one program"),
                                            ("train_n", "num_envs", "environments per update"))):
        rows = res[key]
        xs = [r[x] for r in rows]
        axes[0, col].plot(xs, [r["compile_s"] for r in rows], "o-")
        axes[0, col].set_ylabel("compile s")
        axes[0, col].set_ylim(bottom=0)
        axes[1, col].plot(xs, [r["peak_bytes"] / 2**20 for r in rows], "o-")
        axes[1, col].set_ylabel("XLA peak memory (MiB)")
        axes[1, col].set_ylim(bottom=0)
        axes[1, col].set_xlabel(xlabel)
        for ax in axes[:, col]:
            ax.set_xscale("log", base=2)
        _ticks_at(axes[:, col], xs)
    train_png = _save(fig, img / "scaling_train.png",
                      f"make_train(config) under one jit, quick preset: compile time and peak memory ({title})")
    return [env_png, train_png]


def _ticks_at(axes, xs) -> None:
    for ax in axes:
        ax.set_xticks(xs, [str(v) for v in xs])
        ax.minorticks_off()


def _save(fig, path: Path, title: str) -> Path:
    import matplotlib.pyplot as plt

    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small sizes only (a smoke run)")
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results" / "scaling.json"))
    ap.add_argument("--img", default=str(ROOT / "docs" / "img"), help="where the two PNGs go")
    args = ap.parse_args(argv)
    fc.check_paths(args, args.out)
    paper = get_preset("paper").env
    if args.quick:
        ns, grids, ts, ups, tns = (10, 100), (16, 32), (8, 16), (1, 2), (8, 16)
    else:
        ns, grids = (10, 100, 768, 4096, 16384), (16, 32, 64, 128)
        ts, ups, tns = (12, 24, 48, 96), (1, 4, 16, 64), (16, 64, 256, 1024)
    res = {"machine": machine(), "command": fc.command("scaling.py", argv),
           "env_n": [], "env_grid": [], "train_T": [], "train_updates": [], "train_n": []}
    t_all = time.perf_counter()
    with real_compiles():
        for n in ns:
            res["env_n"].append(env_point(paper, n))
            print("env", res["env_n"][-1], file=sys.stderr)
        for g in grids:
            on_grid = paper.replace(height=g, width=g, target_start=(g * 5 // 8, g * 5 // 8))  # the start scaled
            res["env_grid"].append(env_point(on_grid, 768 if not args.quick else 100))
            print("env", res["env_grid"][-1], file=sys.stderr)
        for t in ts:
            res["train_T"].append(train_point(quick(max_steps=t, num_updates=2)))
            print("train", res["train_T"][-1], file=sys.stderr)
        for u in ups:
            res["train_updates"].append(train_point(quick(num_updates=u)))
            print("train", res["train_updates"][-1], file=sys.stderr)
        for n in tns:
            res["train_n"].append(train_point(quick(num_envs=n, num_updates=2)))
            print("train", res["train_n"][-1], file=sys.stderr)
    res["wall_s"] = time.perf_counter() - t_all
    fc.write_results(args.out, res)
    pngs = plot(res, Path(args.img))
    print(f"wrote {args.out}, " + ", ".join(map(str, pngs)) + f" ({res['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OC_MAPPO_COMPILE_CACHE", "off")
    raise SystemExit(main())

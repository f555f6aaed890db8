"""What padding costs the env: env-steps/s of a smaller env padded into larger static shapes (EnvParams'
size leaves, docs/model.md) beside the same env compiled at its own size, and, given a copy of the
package from before the size leaves, the paper's env before and after them: their rates, and
whether the vmapped `step` compiles to the same HLO (metadata aside) under every Bayes mode, border
and separation rule.

Every env runs `oc-mappo bench env`'s loop (bench/env.py's `make_runner`: `lax.scan` of the vmapped
`step_state`, random available actions, resets where an episode ends) over N envs. All variants are
compiled first, then timed round-robin, one call of each per round, so that the machine's load falls
on all of them alike; each figure is the best call's, in wall time and in CPU time of this process.

    python experiments/probes/padding_cost.py                    # the padding figures
    git archive COMMIT oc_mappo_jax | tar -x -C DIR && mv DIR/oc_mappo_jax DIR/oc_mappo_jax_base   # a commit before
    python experiments/probes/padding_cost.py --base DIR         # ... and the paper's env before/after
"""

from __future__ import annotations

import argparse
import importlib
import itertools
import sys
import time

from oc_mappo_jax.cli.common import positive_int

FORMATION = ((0, 0), (0, 2), (2, 0), (2, 2))  # the paper's L, and a fourth UAV closing the square


def variants(env_params):
    """(name, EnvParams) pairs, in pairs: each padded env right after the native one it is."""
    paper = env_params()

    def fleet(n, **kw):
        return dict(num_uavs=n, uav_starts=FORMATION[:n], uav_headings=(1,) * n, **kw)

    big = dict(height=40, width=40, target_start=(15, 15))
    small = dict(height=24, width=24, target_start=(15, 15))
    area = dict(valid_height=24, valid_width=24)
    two_of_four = fleet(4, active=(True, True, False, False))
    return [
        ("24x24, 3 UAVs (native)", paper.replace(**small)),
        ("24x24 inside 40x40, 3 UAVs", paper.replace(**big, **area)),
        ("32x32, 2 UAVs (native)", paper.replace(**fleet(2))),
        ("32x32, 2 of 4 UAVs", paper.replace(**two_of_four)),
        ("24x24, 2 UAVs (native)", paper.replace(**small, **fleet(2))),
        ("24x24 inside 40x40, 2 of 4 UAVs", paper.replace(**big, **area, **two_of_four)),
        ("40x40, 4 UAVs (native)", paper.replace(**big, **fleet(4))),
        ("40x40, 4 UAVs, masks at full size", paper.replace(**big, valid_height=40, valid_width=40, horizon=60,
                                                            **fleet(4, active=(True,) * 4))),
    ]


def step_hlo(env, params) -> str:
    """The compiled HLO text of `env`'s vmapped `step` over 8 envs, without its metadata."""
    import re

    import jax
    import jax.numpy as jnp

    _, state = env.reset(jax.random.PRNGKey(0), params)
    state = jax.tree.map(lambda x: jnp.broadcast_to(x, (8,) + x.shape), state)
    keys = jax.random.split(jax.random.PRNGKey(1), 8)
    actions = jnp.ones((8, params.num_uavs), jnp.int32)
    fn = jax.jit(jax.vmap(lambda k, s, a: env.step(k, s, a, params)))
    text = fn.lower(keys, state, actions).compile().as_text()
    text = re.sub(r", metadata=\{[^}]*\}", "", text[text.index("HloModule"):])
    return re.sub(r"\n(FileNames|FunctionNames|FileLocations|StackFrames)\n.*?\n\n", "\n", text, flags=re.S)


def runner(bench_env, params, num_envs: int, steps: int):
    """The compiled loop of `num_envs` envs, `steps` steps a call, and its first carry."""
    import jax

    init, _, loop = bench_env.make_runner(params, steps)
    carry, s0 = jax.jit(init, static_argnums=1)(jax.random.PRNGKey(0), num_envs)
    fn = jax.jit(loop, donate_argnums=(0,)).lower(carry, s0).compile()
    return fn, carry, s0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", default=None, help="a folder holding the package from before as oc_mappo_jax_base")
    ap.add_argument("--num-envs", type=positive_int, default=256, help="envs stepped at once (default: %(default)s)")
    ap.add_argument("--steps", type=positive_int, default=100, help="env steps per timed call (default: %(default)s)")
    ap.add_argument("--rounds", type=positive_int, default=7, help="timed calls of each variant (default: %(default)s)")
    args = ap.parse_args(argv)

    import jax

    from oc_mappo_jax.bench import env as bench_env
    from oc_mappo_jax.env import EnvParams

    todo = []
    if args.base is not None:
        sys.path.insert(0, args.base)
        old = importlib.import_module("oc_mappo_jax_base.bench.env")
        old_params = importlib.import_module("oc_mappo_jax_base.env").EnvParams
        todo += [("paper, before the size leaves", old, old_params()), ("paper, after", bench_env, EnvParams())]
        old_env = importlib.import_module("oc_mappo_jax_base.env")
        import oc_mappo_jax.env as new_env

        for modes in itertools.product(("exact", "paper"), ("reflect", "absorb"), ("penalty", "shield")):
            kw = dict(zip(("bayes", "boundary", "separation"), modes))
            same = step_hlo(old_env, old_params(**kw)) == step_hlo(new_env, EnvParams(**kw))
            print(f"paper preset, {'/'.join(modes)}: step's compiled HLO {'the same' if same else 'DIFFERS'}")
    todo += [(name, bench_env, p) for name, p in variants(EnvParams)]

    compiled = [(name, *runner(b, p, args.num_envs, args.steps)) for name, b, p in todo]
    best = {name: [float("inf"), float("inf")] for name, *_ in compiled}
    carries = {name: carry for name, _, carry, _ in compiled}
    for rnd in range(args.rounds + 1):  # the first round warms up
        for name, fn, _, s0 in compiled:
            w0, c0 = time.perf_counter(), time.process_time()
            carries[name] = jax.block_until_ready(fn(carries[name], s0))
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            if rnd > 0:
                best[name] = [min(best[name][0], wall), min(best[name][1], cpu)]
    n = args.num_envs * args.steps
    print(f"N={args.num_envs}, {args.steps} steps a call, best of {args.rounds} round-robin calls")
    print(f"{'env':36s} {'k env-steps/s':>14s} {'k per CPU-s':>12s}   second of each pair over the first")
    rows = list(best.items())
    for i, (name, (wall, cpu)) in enumerate(rows):
        ratio = "" if i % 2 == 0 else f"   {rows[i - 1][1][0] / wall:.2f}x wall, {rows[i - 1][1][1] / cpu:.2f}x CPU"
        print(f"{name:36s} {n / wall / 1e3:14.1f} {n / cpu / 1e3:12.1f}{ratio}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Training speed over sizes: env-steps/s of one PPO update of `--preset fleet --network fleet` (the
12 trained cells padded into 40x40 with 4 UAVs) beside `--preset paper` with today's networks and
with the fleet networks, and beside the (40, 4) cell alone at its size with the fleet networks
(`train --preset fleet --cell 40,4 --network fleet`: the same static shapes, no padding, no cell
draws), the four updates compiled first, then timed interleaved in one process,
the best of --repeats rounds kept.

    python experiments/probes/fleet_train_speed.py --num-envs 32 --repeats 3
"""

from __future__ import annotations

import argparse
import time


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num-envs", type=int, default=32, help="environments per update, for every trainer (default 32)")
    p.add_argument("--repeats", type=int, default=3, help="interleaved rounds, the best of each kept")
    p.add_argument("--json", default=None, help="write the figures here")
    args = p.parse_args(argv)

    import jax

    from oc_mappo_jax.agents.config import default_config
    from oc_mappo_jax.agents.mappo import make_trainer
    from oc_mappo_jax.env import fleet_params, get_preset

    runs = {"paper, fixed networks": default_config("paper", num_envs=args.num_envs),
            "paper, fleet networks": default_config("paper", num_envs=args.num_envs, network="fleet"),
            "fleet preset (12 cells padded into 40x40, 4 UAVs)": default_config("fleet", num_envs=args.num_envs,
                                                                                 network="fleet"),
            "the (40, 4) cell alone, fleet networks": default_config(
                "fleet", num_envs=args.num_envs, network="fleet", train_cells=(),
                env=fleet_params(40, 4, get_preset("fleet").env))}
    fns, states, steps = {}, {}, {}
    for name, config in runs.items():
        tr = make_trainer(config)
        fns[name] = jax.jit(tr.update)
        states[name] = jax.jit(tr.init)(jax.random.PRNGKey(0))
        steps[name] = config.batch_size
        t0 = time.perf_counter()
        jax.block_until_ready(fns[name](states[name]))
        print(f"{name}: {config.num_envs} envs x {config.rollout_steps} steps, first update (compiling) "
              f"{time.perf_counter() - t0:.1f} s", flush=True)
    best = {name: float("inf") for name in runs}
    for _ in range(args.repeats):
        for name in runs:
            t0 = time.perf_counter()
            jax.block_until_ready(fns[name](states[name]))
            best[name] = min(best[name], time.perf_counter() - t0)
    out = {"num_envs": args.num_envs, "repeats": args.repeats, "best_update_s": best,
           "env_steps_per_s": {name: steps[name] / best[name] for name in runs}}
    for name in runs:
        print(f"{name}: best update {best[name]:.2f} s, {out['env_steps_per_s'][name]:,.0f} env-steps/s")
    if args.json:
        from oc_mappo_jax.files import write_results

        write_results(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

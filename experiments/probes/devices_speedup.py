"""Training speed on 1 and 2 devices, side by side in one process (docs/howto/long-runs.md).

    XLA_FLAGS=--xla_force_host_platform_device_count=2 python experiments/probes/devices_speedup.py

On a CPU the two "devices" are one host platform split in two: they share the cores, so this
measures what the data-parallel layer costs or gains there, not what two GPUs would give. Each
setting trains the quick preset (64 envs x 48 steps per update) for --updates updates, in the
order 1, 2, 1, 2, ... devices, and reports the median env-steps/s of its blocks after the first
(metrics.jsonl's env_steps_per_s: the jitted block alone, no compile, evaluation or checkpoint).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

import jax

from oc_mappo_jax.training import compile_cache, runs
from oc_mappo_jax.agents.config import default_config
from oc_mappo_jax.training.loop import train_run


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--updates", type=int, default=6)
    ap.add_argument("--log-every", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2, help="times each device count is measured, alternating")
    ap.add_argument("--out", default="experiments/results/devices_speedup.json")
    args = ap.parse_args(argv)
    compile_cache.enable()
    if jax.device_count() < 2:
        raise SystemExit("needs 2 devices: run with XLA_FLAGS=--xla_force_host_platform_device_count=2")
    config = default_config("quick", num_updates=args.updates, log_every=args.log_every, eval_envs=9, eval_walks=10)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for n in (1, 2):
                out = Path(tmp) / f"r{r}d{n}"
                summary = train_run(config, out, progress=False, devices=n)
                blocks = [rec["env_steps_per_s"] for rec in runs.MetricsLog(out / "metrics.jsonl").read()
                          if rec["update"] % args.log_every == 0][1:]
                rows.append({"round": r, "devices": n, "block_env_steps_per_s": blocks,
                             "median_env_steps_per_s": statistics.median(blocks),
                             "compile_s": summary["compile_s"]})
                print(f"round {r} devices {n}: {rows[-1]['median_env_steps_per_s']:,.0f} env-steps/s "
                      f"(blocks {', '.join(f'{b:,.0f}' for b in blocks)}; compile {summary['compile_s']:.1f} s)")
    med = {n: statistics.median(x["median_env_steps_per_s"] for x in rows if x["devices"] == n) for n in (1, 2)}
    print(f"speed-up 2 devices / 1: {med[2] / med[1]:.2f}x ({med[1]:,.0f} -> {med[2]:,.0f} env-steps/s)")
    runs.write_results(args.out, {"config": config.to_dict(), "rows": rows, "median": med,
                                  "speedup": med[2] / med[1], "backend": jax.default_backend(),
                                  "devices": [str(d) for d in jax.devices()]})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Members mapped against members vmapped: the cost of `member_batching map` (the default) beside
`vmap`, measured interleaved in one process, and whether a member inside a batch equals its solo run.

Both trace the same block of training updates (training/loop.py's `over_members`, the real trainer);
"map" runs the M members one after another inside the program, "vmap" as one batched program.

    python experiments/probes/member_batching.py               # quick preset, 4 members, 4 updates, 3 reps
    python experiments/probes/member_batching.py --preset paper --members 6

Prints seconds per block for each, their ratio, and the largest parameter difference between member 0
of the batch and the same setting trained alone (0 = bit-identical).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from oc_mappo_jax.cli.common import positive_int


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--members", type=positive_int, default=4, help="settings in the batch (default: %(default)s)")
    ap.add_argument("--updates", type=positive_int, default=4, help="updates per block (default: %(default)s)")
    ap.add_argument("--reps", type=positive_int, default=3, help="timed repetitions of each (default: %(default)s)")
    args = ap.parse_args(argv)

    import jax
    import numpy as np

    from oc_mappo_jax.agents.config import default_config
    from oc_mappo_jax.training.programs import build_algorithm, members, over_members

    config = default_config(args.preset)
    algo = build_algorithm(config)
    settings = [{"actor_lr": float(lr)} for lr in np.geomspace(1e-4, 2e-3, args.members)]

    def compiled(how: str, hparams):
        keys, hp, _ = members(config, 0, hparams)
        rs = algo.init_seeds(keys, hp)
        block = over_members(how, lambda r: jax.lax.scan(lambda r, _: algo.update(r), r, None,
                                                         length=args.updates))
        return jax.jit(block).lower(rs).compile(), rs

    programs = {how: compiled(how, settings) for how in ("map", "vmap")}
    times: dict[str, list[float]] = {how: [] for how in programs}
    finals = {}
    for _ in range(args.reps):
        for how, (fn, rs) in programs.items():
            t = time.perf_counter()
            finals[how] = jax.block_until_ready(fn(rs))
            times[how].append(time.perf_counter() - t)
    env_steps = args.members * args.updates * config.batch_size
    for how, ts in times.items():
        print(f"{how:4s}: {min(ts):7.2f} s per block (min of {args.reps}; all {[round(t, 2) for t in ts]}), "
              f"{env_steps / min(ts):,.0f} env-steps/s")
    print(f"map / vmap time: {min(times['map']) / min(times['vmap']):.2f}  (load average {os.getloadavg()[0]:.1f})")
    for how in programs:
        fn, rs = compiled(how, settings[:1])
        alone = jax.block_until_ready(fn(rs))
        diff = max(float(np.max(np.abs(np.asarray(a)[0] - np.asarray(b)[0])))
                   for a, b in zip(jax.tree.leaves(alone[0].params.actor),
                                   jax.tree.leaves(finals[how][0].params.actor)))
        print(f"{how:4s}: member 0 in the batch vs alone, max |parameter difference| {diff:.3g}"
              + (" (bit-identical)" if diff == 0 else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())

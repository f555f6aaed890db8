"""Where one minibatch step of learning spends its time, kernel by kernel: the trainer's own actor
and critic losses (forward + backward) at a preset's training size, traced with JAX's profiler,
each XLA kernel's time next to the operation it came from.

    python experiments/probes/profile_learn.py                # paper preset, both losses, top 15
    python experiments/probes/profile_learn.py --part actor --top 30

A kernel named `ynn_fusion` is a fusion around a matmul; `copy_*` / `*_transpose` are layout
changes; the op name says which line of the network made it (e.g. `PatchConvStack_0/Dense_1`).
The times are summed over the calls of the trace and divided by them; the total is the sum of all
kernels, so it is higher than the wall time when kernels run side by side on several threads.
"""

from __future__ import annotations

import argparse
import collections
import gzip
import json
import re
import tempfile
from pathlib import Path


def kernel_times(fn, args, calls: int) -> dict[str, float]:
    """-> {kernel name: seconds per call} of the compiled fn, from a profiler trace of `calls` calls."""
    import jax

    jax.block_until_ready(fn(*args))
    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d):
            for _ in range(calls):
                jax.block_until_ready(fn(*args))
        trace = next(Path(d).glob("**/*.trace.json.gz"))
        events = json.load(gzip.open(trace))["traceEvents"]
    total: collections.Counter = collections.Counter()
    for e in events:
        name = e.get("name", "")
        # XLA's kernels only: not the host-side frames (Python `$...`, the executor, the thread pool)
        if e.get("ph") == "X" and "dur" in e and not name.startswith(("$", "Thunk", "Pjit", "Slinky")):
            total[name] += e["dur"] * 1e-6 / calls
    return dict(total)


def describe(hlo: str, kernel: str) -> tuple[str, str]:
    """(result shape, op name) of a kernel in the compiled module's text."""
    line = re.search(rf"^\s*(?:ROOT )?%{re.escape(kernel)} = (\S+) .*$", hlo, re.M)
    if not line:
        return "", ""
    op = re.search(r'op_name="([^"]*)"', line.group(0))
    return line.group(1).split("{")[0], (op.group(1) if op else "").replace("jit(<lambda>)/", "")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="paper", choices=["paper", "quick", "various"])
    ap.add_argument("--part", default="both", choices=["actor", "critic", "both"])
    ap.add_argument("--top", type=int, default=15, help="kernels listed per loss (15)")
    ap.add_argument("--calls", type=int, default=5, help="traced calls, averaged (5)")
    args = ap.parse_args(argv)
    if args.top < 1 or args.calls < 1:
        raise SystemExit("--top and --calls: must be >= 1")

    import jax

    from oc_mappo_jax.agents.config import HParams, default_config
    from oc_mappo_jax.agents.mappo import make_trainer

    config = default_config(args.preset)
    trainer = make_trainer(config)
    rs = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    _, data = jax.jit(trainer.collect_batch)(rs)
    mb = config.batch_size // config.num_minibatches
    batch, adv, ret = jax.tree.map(lambda x: x[:mb], data)
    hp = HParams.from_config(config)
    losses = {
        "actor": (lambda p, b, a: jax.grad(lambda p: trainer.loss_actor(p, b, a, hp)[0])(p), rs.params.actor, adv),
        "critic": (lambda p, b, r: jax.grad(lambda p: trainer.loss_critic(p, b, r, hp))(p), rs.params.critic, ret),
    }
    print(f"preset {args.preset}: one minibatch of {mb} samples, forward + backward "
          f"({config.update_epochs} epochs x {config.num_minibatches} minibatches per update)")
    for part in (["actor", "critic"] if args.part == "both" else [args.part]):
        grad, params, target = losses[part]
        compiled = jax.jit(grad).lower(params, batch, target).compile()
        times = kernel_times(compiled, (params, batch, target), args.calls)
        hlo = compiled.as_text()
        print(f"\n{part} loss gradient: {sum(times.values()) * 1e3:.1f} ms of kernels per call")
        for name, sec in sorted(times.items(), key=lambda kv: -kv[1])[: args.top]:
            shape, op = describe(hlo, name)
            print(f"  {sec * 1e3:7.2f} ms  {name:<30} {shape:<28} {op[-80:]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

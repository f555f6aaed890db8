"""A training process that kills itself (SIGKILL, nothing flushed or cleaned up) at a chosen moment,
for tests/test_reliability.py:

    python tests/crash_child.py MODE SEED oc-mappo-train-args...

MODE: before-first-checkpoint (the first save is never started), mid-block (while the third block
computes), mid-checkpoint (right after the second save was handed to Orbax, its files half written),
mid-metrics-write (half of the third metrics line written), before-cleanup (the last step committed,
Orbax about to delete the step it replaces: one step too many is left), random (at a time drawn from SEED,
once the first block has been saved), none (no kill).
"""

import os
import random
import signal
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import conftest  # noqa: E402,F401  (the tests' compile cache)

from oc_mappo_jax import files  # noqa: E402
from oc_mappo_jax.training import runs  # noqa: E402
from oc_mappo_jax.training.checkpoint import Checkpoints  # noqa: E402
from oc_mappo_jax.cli.main import main  # noqa: E402


def die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def die_in(seconds: float) -> None:
    threading.Thread(target=lambda: (time.sleep(seconds), die()), daemon=True).start()


def install(mode: str, seed: int, last_step: int) -> None:
    real_save, real_write = Checkpoints.save, runs.MetricsLog.write
    calls = {"save": 0, "write": 0}

    def save(self, step, state, meta):
        calls["save"] += 1
        if mode == "before-first-checkpoint":
            die()
        if mode == "before-cleanup" and step == last_step:  # Orbax's deleter runs on its finalize thread
            self.manager.wait_until_finished()  # the previous save's cleanup must not be the one to die
            self.manager._checkpoint_deleter.delete_steps = lambda steps: die()
        real_save(self, step, state, meta)
        if mode == "mid-checkpoint" and calls["save"] == 2:
            die()
        if mode == "mid-block" and calls["save"] == 2:
            self.manager.wait_until_finished()
            die_in(0.05)  # the next block is running by then
        if mode == "random" and calls["save"] == 1:
            die_in(random.Random(seed).uniform(0.0, 1.5))

    def write(self, record):
        calls["write"] += 1
        if mode == "mid-metrics-write" and calls["write"] == 3:
            line = files.json_line(record)
            with open(self.path, "a") as f:
                f.write(line[: len(line) // 2])
            die()
        real_write(self, record)

    Checkpoints.save, runs.MetricsLog.write = save, write


if __name__ == "__main__":
    args = sys.argv[3:]
    install(sys.argv[1], int(sys.argv[2]), int(args[args.index("--num-updates") + 1]))
    sys.exit(main(args))

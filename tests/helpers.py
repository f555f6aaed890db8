"""The tiny configurations the tests share (one place, so that tests of different files compile
the same programs and the persistent compile cache serves them all)."""

import subprocess
import sys
from pathlib import Path

from oc_mappo_jax.agents.config import TrainConfig
from oc_mappo_jax.env import EnvParams
from oc_mappo_jax.training import runs

TINY_ENV = EnvParams(height=8, width=8, num_uavs=2, max_steps=8, target_start=(5, 5), time_since_lost=1,
                     uav_starts=((0, 0), (0, 2)), uav_headings=(1, 1))


def tiny_config(**kw):
    base = dict(env=TINY_ENV, preset="tiny", num_envs=6, rollout_steps=10, num_updates=2, num_minibatches=2,
                conv_features=(8, 8), conv_patches=(2, 2), hidden=32, log_every=1, eval_envs=4, eval_walks=50)
    base.update(kw)
    return TrainConfig(**base)


# a tiny run from the command line (test_experiment, test_reliability, test_fuzz, ...)
TINY_FLAGS = ["--height", "8", "--width", "8", "--num-uavs", "2", "--uav-starts", "0,0;0,2", "--uav-headings", "1,1",
              "--target-start", "5,5", "--max-steps", "8", "--num-envs", "4", "--rollout-steps", "8",
              "--num-minibatches", "2", "--conv-features", "8,8", "--conv-patches", "2,2", "--hidden", "16",
              "--eval-envs", "2", "--eval-walks", "20", "--log-every", "1", "--no-progress"]

# the tiny run test_reliability kills and resumes (and test_wheel runs from the wheel)
RELIABILITY_UPDATES = 8
RELIABILITY_FLAGS = [*TINY_FLAGS, "--num-updates", str(RELIABILITY_UPDATES), "--log-every", "2", "--seed", "3"]
TIMING = {"wall_s", "env_steps_per_s"}


def records(run_dir):
    """metrics.jsonl's records without their timings: what two runs of the same work share."""
    return [{k: v for k, v in r.items() if k not in TIMING} for r in runs.MetricsLog(run_dir / "metrics.jsonl").read()]


# holds DIR's lock until its stdin closes (then releases it) or it is killed
HOLDER = r"""
import sys
from oc_mappo_jax.training import runlock
runlock.acquire(sys.argv[1])
print("held", flush=True)
sys.stdin.read()
runlock.release(sys.argv[1])
"""


def error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err[-3000:]
    return lines[0]


def snapshot(d: Path) -> dict:
    """Every file under d: (size, mtime, content) -- what "touching nothing" leaves unchanged."""
    return {str(p.relative_to(d)): (p.stat().st_size, p.stat().st_mtime_ns, p.read_bytes())
            for p in sorted(d.rglob("*")) if p.is_file()}


def start_holder(run_dir: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(run_dir)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc

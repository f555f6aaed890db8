"""The tiny configurations the tests share (one place, so that tests of different files compile
the same programs and the persistent compile cache serves them all)."""

import dataclasses
import fcntl
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from oc_mappo_jax.agents.config import TrainConfig
from oc_mappo_jax.training import runs

# a tiny run from the command line (test_experiment, test_reliability, test_fuzz, ...)
TINY_FLAGS = ["--height", "8", "--width", "8", "--num-uavs", "2", "--uav-starts", "0,0;0,2", "--uav-headings", "1,1",
              "--target-start", "5,5", "--max-steps", "8", "--num-envs", "4", "--rollout-steps", "8",
              "--num-minibatches", "2", "--conv-features", "8,8", "--conv-patches", "2,2", "--hidden", "16",
              "--eval-envs", "2", "--eval-walks", "20", "--log-every", "1", "--no-progress"]


def tiny_config(**kw) -> TrainConfig:
    """TINY_FLAGS' config with 2 updates, as `train` builds it (so that a test's in-process run shares
    the programs of the CLI runs in its worker, and their XLA compiles), with fields replaced by kw."""
    from oc_mappo_jax.cli.main import build_parser
    from oc_mappo_jax.cli.train_cmd import config_from_args

    base = config_from_args(build_parser().parse_args(["train", *TINY_FLAGS, "--num-updates", "2", "--out", "-"]))
    return dataclasses.replace(base, **kw)


TINY_ENV = tiny_config().env  # 8x8, 2 UAVs, 8 steps, the target at (5, 5)


# Built once per test run: with pytest-xdist every worker is a session of its own, so a session or
# module fixture would be built by each worker that runs one of its tests.
def built_once(tmp_path_factory, name: str, build) -> Path:
    """build(dir) once per test run, in a directory shared by the xdist workers; -> dir."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):  # one process: pytest's own temp dir
        out = tmp_path_factory.mktemp(name)
        build(out)
        return out
    out = tmp_path_factory.getbasetemp().parent / f"shared-{name}"  # the run's, above the workers' own
    with open(f"{out}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (out / ".built").is_file():  # (a worker that failed to build it leaves no mark)
            shutil.rmtree(out, ignore_errors=True)
            out.mkdir()
            build(out)
            (out / ".built").touch()
    return out


# the tiny run test_reliability kills and resumes (and test_wheel runs from the wheel)
RELIABILITY_UPDATES = 8
RELIABILITY_FLAGS = [*TINY_FLAGS, "--num-updates", str(RELIABILITY_UPDATES), "--log-every", "2", "--seed", "3"]
TIMING = {"wall_s", "env_steps_per_s", "with_training_wall_s"}


def records(run_dir):
    """metrics.jsonl's records without their timings: what two runs of the same work share."""
    return [{k: v for k, v in r.items() if k not in TIMING} for r in runs.MetricsLog(run_dir / "metrics.jsonl").read()]


# Two programs that train the same work (a device mesh against one device, two processes against one,
# vmapped members against each alone) sum in different orders. float32 rounds a sum to ~1e-7 of its
# terms; the first update's PPO steps carry that through Adam to ~1e-6, and each later update on from
# there. So a metric is held to REORDER_REL of its scale: the largest size it takes over the run, or the
# size of its terms where they cancel to near zero (a difference taken relative to such a value is noise).
REORDER_REL = (1e-5, 1e-4)  # the first update, every later one
TERM_SCALE = {"actor_loss": 1.0,  # a mean of ratio x normalised advantage: terms of size 1, summing to ~0
              "explained_variance": 1.0,  # 1 - a ratio of two variances
              # (ratio - 1) - log(ratio): two terms of the log-ratio's size (under 0.1 inside the clip)
              # that cancel to its square
              "approx_kl": 0.1, "approx_kl_max": 0.1}


def series(recs: list[dict]) -> dict:
    """metrics.jsonl records -> {metric: array [updates, members]} (timings left out; NaN in the
    updates that lack a metric, as those between two evaluations lack the eval's)."""
    out = {}
    for k in dict.fromkeys(k for r in recs for k in r if k not in TIMING):
        if all(k in r for r in recs):
            out[k] = np.asarray([r[k] for r in recs])
        else:
            blank = np.full(np.shape(next(r[k] for r in recs if k in r)), np.nan)
            out[k] = np.asarray([r.get(k, blank) for r in recs], dtype=float)
    return out


def assert_same_training(got: dict, want: dict, what: str = "") -> None:
    """got, want: {metric: array [updates, ...]} of two trainings of the same work by different
    programs; integer metrics equal, float ones to what a change of summation order allows."""
    assert got.keys() == want.keys(), (what, sorted(got.keys() ^ want.keys()))
    for k in want:
        a, b = np.asarray(got[k]), np.asarray(want[k])
        assert a.shape == b.shape, (what, k, a.shape, b.shape)
        if not np.issubdtype(b.dtype, np.floating):
            np.testing.assert_array_equal(a, b, err_msg=f"{what} {k}")
            continue
        scale = max(float(np.nanmax(np.abs(b), initial=0.0)), TERM_SCALE.get(k, 0.0), 1e-30)
        for u in range(len(b)):
            rel = REORDER_REL[min(u, 1)]
            np.testing.assert_allclose(a[u], b[u], rtol=0, atol=rel * scale, err_msg=f"{what} {k} update {u}")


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

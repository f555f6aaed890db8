"""Shared test set-up: a persistent XLA cache, so the many small trainers and envs the tests
build compile once per machine (and once per CI run for the shapes the tests repeat)."""

import os
import sys
from pathlib import Path

# Most of the suite's time is XLA compiling many small programs, none of which runs long enough for
# LLVM's optimisations, the fusion emitters or the concurrency scheduler to pay: compile with them off
# (docs/performance.md, "The test suite"). Set before JAX starts, so child processes inherit it; flags
# given by the caller come first.
_FAST_COMPILE = " ".join([
    "--xla_backend_optimization_level=0", "--xla_llvm_disable_expensive_passes=true",
    "--xla_cpu_use_fusion_emitters=false", "--xla_cpu_enable_concurrency_optimized_scheduler=false",
    "--xla_cpu_parallel_codegen_split_count=1",
])
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_FAST_COMPILE}".strip()

sys.path.insert(0, str(Path(__file__).parent))  # tests import helpers.py (and crash_child.py runs from here)

# every program is cached, here and in the CLI's child processes (whose default, 1 s, would leave
# each of the suite's dozens of children and both workers recompiling the same small programs)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")

from oc_mappo_jax.training import compile_cache  # noqa: E402

# the CLI's child processes the tests start compile into the same cache (their own default is the user's)
os.environ["OC_MAPPO_COMPILE_CACHE"] = os.environ.get("OC_MAPPO_TEST_CACHE",
                                                      str(Path(__file__).parent.parent / ".xla-cache-tests"))
compile_cache.enable(os.environ["OC_MAPPO_COMPILE_CACHE"])

import pytest  # noqa: E402

import helpers  # noqa: E402


# Trained runs that several test files read (never write: copy one to change it), each trained once per
# test session: a tiny training is seconds of tracing and compiling. With pytest-xdist, every worker is
# a session of its own, so the first worker to ask trains the run into the directory all the workers
# share, under a file lock, and the others wait for it and read it (helpers.built_once).
@pytest.fixture(scope="session")
def reliability_run(tmp_path_factory):
    """helpers.RELIABILITY_FLAGS on one device in one process: the uninterrupted run the kill tests
    resume to, and what the device-mesh and two-process runs of the same flags must equal."""
    from oc_mappo_jax.cli.main import main
    from helpers import RELIABILITY_FLAGS

    def build(d):
        assert main(["train", *RELIABILITY_FLAGS, "--out", str(d / "run")]) == 0

    return helpers.built_once(tmp_path_factory, "reliability", build) / "run"


@pytest.fixture(scope="session")
def two_seed_run(tmp_path_factory):
    """One tiny two-seed run trained on the +-1 square (9 starts), 2 updates."""
    from oc_mappo_jax.cli.main import main
    from helpers import TINY_FLAGS

    import contextlib
    import io

    def build(d):
        printed = io.StringIO()  # what it printed goes beside the run, in train_stdout.txt
        with contextlib.redirect_stdout(printed):
            assert main(["train", *TINY_FLAGS, "--target-spread", "1", "--num-updates", "2", "--num-seeds", "2",
                         "--out", str(d / "run")]) == 0
        (d / "train_stdout.txt").write_text(printed.getvalue())

    return helpers.built_once(tmp_path_factory, "two_seeds", build) / "run"

"""Shared test set-up: a persistent XLA cache, so the many small trainers and envs the tests
build compile once per machine (and once per CI run for the shapes the tests repeat)."""

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))  # tests import each other's small helpers

from oc_mappo_jax import compile_cache  # noqa: E402

compile_cache.enable(os.environ.get("OC_MAPPO_TEST_CACHE", Path(__file__).parent.parent / ".xla-cache-tests"),
                     min_compile_secs=0.2)

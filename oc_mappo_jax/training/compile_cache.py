"""JAX's persistent compilation cache: a second run of the same shapes skips XLA compilation
(tens of seconds for the trainer on 2 CPU cores). On by default for the CLI; set
OC_MAPPO_COMPILE_CACHE=off to disable, or to a directory to move it. Programs that compile faster
than min_compile_secs are not stored; JAX's own JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS, when
set, wins (the tests lower it for their child processes)."""

from __future__ import annotations

import os
from pathlib import Path

import jax


def enable(path: str | os.PathLike | None = None, min_compile_secs: float = 1.0) -> Path | None:
    if jax.config.jax_compilation_cache_dir:  # already set (by the user, or by the tests)
        return Path(jax.config.jax_compilation_cache_dir)
    setting = os.environ.get("OC_MAPPO_COMPILE_CACHE", "")
    if setting.lower() in ("off", "0", "no"):
        return None
    path = Path(path or setting or Path.home() / ".cache" / "oc_mappo_jax" / "xla")
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    min_compile_secs = float(os.environ.get("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", min_compile_secs))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", min_compile_secs)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path

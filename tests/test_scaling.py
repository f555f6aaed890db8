"""Issue 11's scaling claims, on XLA's own memory account of the compiled programs (exact, no
timing): the env's peak memory grows linearly in the number of environments, and the fused
trainer's does not grow at all with the number of updates in one program (`experiments/scaling.py`
draws both at full size)."""

import sys
from pathlib import Path

from oc_mappo_jax.env import get_preset

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "experiments"))
import scaling  # noqa: E402

from test_mappo import tiny_config  # noqa: E402


def test_env_peak_memory_is_linear_in_the_number_of_environments():
    params = get_preset("quick").env
    small, large = (scaling.env_point(params, n, timed=False)["peak_bytes"] for n in (50, 400))
    assert 0.85 * 8 <= large / small <= 1.15 * 8, (small, large)


def test_the_fused_trainers_memory_does_not_grow_with_the_number_of_updates():
    one, many = (scaling.train_point(tiny_config(num_updates=u))["peak_bytes"] for u in (1, 6))
    assert many <= one * 1.01 + 4096, (one, many)  # a few scalars per update at most (the metrics)

"""Issue 11's scaling claim for the env, on XLA's own memory account of the compiled program (exact,
no timing): its peak memory grows linearly in the number of environments. (`experiments/scaling.py`
draws it at full size, with the fused trainer's memory, flat in the number of updates per program:
a trainer compile per point is too slow for the suite.)"""

import sys
from pathlib import Path

from oc_mappo_jax.env import get_preset

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "experiments"))
import scaling  # noqa: E402



def test_env_peak_memory_is_linear_in_the_number_of_environments():
    params = get_preset("quick").env
    small, large = (scaling.env_point(params, n, timed=False)["peak_bytes"] for n in (50, 400))
    assert 0.85 * 8 <= large / small <= 1.15 * 8, (small, large)


"""`oc-mappo bench env` end to end on a tiny configuration: the JSON has every figure, positive.
No timing is asserted (only that the rates are there and > 0)."""

import json
import math

from oc_mappo_jax.cli.main import main


def test_bench_env_tiny(tmp_path, capsys):
    out = tmp_path / "bench_env.json"
    rc = main(["bench", "env", "--preset", "quick", "--num-envs", "2,4", "--obs-num-envs", "2", "--steps", "30",
               "--repeats", "1", "--numpy-budget-s", "0.01", "--compile-cache", "--json", str(out)])
    assert rc == 0
    assert "JAX st/s" in capsys.readouterr().out
    res = json.loads(out.read_text())
    assert res["bench"] == "env" and res["preset"] == "quick"
    rows = {(r["num_envs"], r["measured"]): r for r in res["rows"]}
    assert set(rows) == {(2, "step_state"), (2, "step+obs"), (4, "step_state")}
    for row in rows.values():
        for k in ("steps_per_s", "cpu_steps_per_s", "compile_s"):
            assert math.isfinite(row["jax"][k]) and row["jax"][k] > 0, k
    for n in (2, 4):
        row = rows[(n, "step_state")]
        for k in ("numpy_loop", "numpy_batch"):
            assert row[k]["steps_per_s"] > 0, k
        assert row["jax_over_loop"] > 0 and row["jax_over_batch"] > 0


def test_bench_env_chunked_matches_unchunked_work(tmp_path):
    """Cache blocking runs the same env-steps in another order: same step count, finite rates."""
    out = tmp_path / "b.json"
    rc = main(["bench", "env", "--preset", "quick", "--num-envs", "8", "--obs-num-envs", "none", "--steps", "12",
               "--repeats", "1", "--no-numpy", "--chunk", "4", "--compile-cache", "--json", str(out)])
    assert rc == 0
    (row,) = json.loads(out.read_text())["rows"]
    assert row["jax"]["steps"] == 12 and row["jax"]["steps_per_s"] > 0

"""`oc-mappo bench train` end to end on a tiny configuration: the JSON has every figure, positive.
No timing is asserted (only that the times are there and > 0)."""

import json
import math

from oc_mappo_jax.bench.train import _pick_minibatches, _time_to
from oc_mappo_jax.cli.main import main


def test_bench_train_tiny(tmp_path, capsys):
    out = tmp_path / "bench_train.json"
    rc = main(["bench", "train", "--preset", "quick", "--num-envs", "4", "--rollout-steps", "8",
               "--updates", "1", "--matmul-size", "128", "--matmul-repeats", "2", "--compile-cache",
               "--json", str(out)])
    assert rc == 0
    assert "env-st/s" in capsys.readouterr().out
    res = json.loads(out.read_text())
    assert res["bench"] == "train" and res["preset"] == "quick"
    assert res["matmul"]["flop_per_s"] > 0
    (row,) = res["rows"]
    assert (row["num_envs"], row["rollout_steps"], row["samples_per_update"]) == (4, 8, 32)
    for k in ("env_steps_per_s", "update_s", "compile_update_s", "collect_s", "learn_s", "network_s",
              "train_over_network", "flops_per_env_step", "flops_per_agent_step", "flops_per_update",
              "achieved_flop_per_s", "over_matmul"):
        assert math.isfinite(row[k]) and row[k] > 0, k
    assert all(v > 0 for v in row["flops_per_sample"].values())
    # fwd+bwd costs more than the forward alone; per env-step = rollout + epochs x learn pieces
    ps = row["flops_per_sample"]
    assert ps["actor_fwd_bwd"] > ps["actor_fwd"] and ps["critic_fwd_bwd"] > ps["critic_fwd"]
    assert math.isclose(row["flops_per_env_step"],
                        row["flops_per_env_step_rollout"] + row["flops_per_env_step_learn"])
    assert math.isclose(row["flops_per_agent_step"] * 2, row["flops_per_env_step"])  # quick: 2 UAVs
    assert res["time_to"] is None


def test_minibatches_fall_back_to_a_divisor():
    assert _pick_minibatches(4, 10 * 819, None) == 3  # 8190 is not divisible by 4
    assert _pick_minibatches(4, 768 * 60, None) == 4
    assert _pick_minibatches(4, 8190, 2) == 2


def test_time_to_stops_at_the_budget():
    res = _time_to("quick", 0.999, budget_s=0.5, seed=0, poll_s=0.2)
    assert res["reached"] is False and res["bench_wall_s"] >= 0.5

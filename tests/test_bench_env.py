"""`oc-mappo bench env` end to end and bench mc's `measure` on tiny sizes: the figures are there,
positive, and consistent with each other. No timing is asserted."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np

from oc_mappo_jax.bench import mc
from oc_mappo_jax.bench.env import make_runner, random_policy
from oc_mappo_jax.cli.main import main
from oc_mappo_jax.env import get_preset


def test_bench_env_tiny(tmp_path, capsys):
    out = tmp_path / "env.json"
    rc = main(["bench", "env", "--preset", "quick", "--num-envs", "4", "--steps", "10", "--repeats", "1",
               "--numpy-budget-s", "0.01", "--compile-cache", "--json", str(out)])
    assert rc == 0
    assert "NumPy batched env" in capsys.readouterr().out
    env = json.loads(out.read_text())["env"]
    for k in ("steps_per_s_4", "bytes_per_step", "stream_bytes_per_s", "bound_fraction", "numpy_batch_steps_per_s"):
        assert math.isfinite(env[k]) and env[k] > 0, k
    h = w = get_preset("quick").env.height
    assert env["floor_bytes_per_step"] == 8 * h * w
    # the XLA count covers at least one read and one write of the map
    assert env["bytes_per_step"] >= env["floor_bytes_per_step"]
    assert math.isclose(env["bound_fraction"] * env["floor_bytes_per_step"],
                        env["floor_fraction"] * env["bytes_per_step"], rel_tol=1e-9)


def test_random_policy_picks_only_available_actions():
    avail = jnp.array([[True, False, True], [False, True, False], [True, True, True]])
    a = jax.jit(jax.vmap(lambda u: random_policy(jnp.full((3,), u), avail)))(jnp.linspace(0.0, 0.999, 7))
    assert bool(jnp.all(avail[jnp.arange(3)[None], a]))
    assert set(np.unique(np.asarray(a[:, 0]))) == {0, 2}  # both available actions of UAV 0 get drawn


def test_runner_steps_every_env_and_resets():
    params = get_preset("quick").env
    init, _, loop = make_runner(params, params.max_steps + 3)
    carry, _s0 = init(jax.random.PRNGKey(0), 3)
    out = jax.jit(loop)(carry, _s0)
    # past max_steps every env has reset once: its clock is 3 steps into the second episode
    assert [int(t) for t in out["state"].t] == [3, 3, 3]
    assert bool(jnp.all(out["ret"] > 0))


def test_bench_mc_tiny(capsys):
    # the library function, as `bench all` calls it (the CLI's flags: tests/test_cli_help.py)
    res = mc.measure(get_preset("quick").env, plans=3, walks=50, repeats=1, numpy_plans=1)
    assert "Fig. 7 budget, NumPy reference" in capsys.readouterr().out
    assert res["fig7_budget_s"] > 0 and res["numpy_budget_s_scaled"] > 0 and res["plans"] == 3
    assert 0.0 <= res["max_abs_diff_vs_numpy_first_plans"] <= 1.0

"""The env's public boundary: detection_probability, and the actions checks of step / rollout."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax import env
from oc_mappo_jax.env import EnvParams, detection_probability, get_preset, predicted_detection

QUICK = get_preset("quick").env
# jitted (the checks run while tracing, so they raise through jit); eager calls would compile op by op
reset, step, rollout = jax.jit(env.reset), jax.jit(env.step), jax.jit(env.rollout)


def test_detection_probability_is_one_minus_the_product_of_misses():
    plan = jnp.asarray(np.random.default_rng(0).integers(0, 3, (QUICK.max_steps, QUICK.num_uavs)), jnp.int32)
    traj = rollout(QUICK, plan)
    up = np.asarray(traj.up, np.float64)
    want = 1.0 - np.prod(1.0 - up)
    assert float(detection_probability(traj)) == pytest.approx(want, abs=1e-6)
    assert float(detection_probability(traj.up)) == pytest.approx(want, abs=1e-6)  # an up array works too


def test_detection_probability_ignores_penalties_where_the_return_does_not():
    """The straight-line plan of the README breaks separation: its return is no probability."""
    params = EnvParams()
    traj = rollout(params, jnp.ones((60, 3), jnp.int32))
    assert int(traj.violations.sum()) > 0
    p = float(detection_probability(traj))
    assert 0.0 < p < 1.0
    assert float(predicted_detection(traj.reward.sum())) < 0.0  # the penalised return gives nonsense
    no_pen = rollout(params.replace(separation_penalty=0.0), jnp.ones((60, 3), jnp.int32))
    assert float(predicted_detection(no_pen.reward.sum())) == pytest.approx(p, abs=1e-4)  # agrees without


def test_detection_probability_keeps_batch_axes():
    plans = jnp.stack([jnp.ones((QUICK.max_steps, 2), jnp.int32), jnp.zeros((QUICK.max_steps, 2), jnp.int32)])
    trajs = jax.vmap(lambda a: rollout(QUICK, a))(plans)
    p = detection_probability(trajs)
    assert p.shape == (2,)
    assert float(p[0]) == pytest.approx(float(detection_probability(rollout(QUICK, plans[0]))), abs=1e-6)


def test_step_rejects_wrong_actions_with_one_line():
    _, state = reset(jax.random.PRNGKey(0), QUICK)
    key = jax.random.PRNGKey(1)
    with pytest.raises(ValueError, match=r"step: actions must be integers .* \[num_uavs=2\]") as e:
        step(key, state, jnp.ones(3, jnp.int32), QUICK)
    assert "\n" not in str(e.value) and "has shape (3,)" in str(e.value)
    with pytest.raises(ValueError, match="has type float32"):
        step(key, state, jnp.ones(2), QUICK)
    with pytest.raises(ValueError, match="step: actions"):  # and eagerly
        env.step(key, state, jnp.ones((2, 2), jnp.int32), QUICK)
    out = step(key, state, [1, 1], QUICK)  # a list of ints is fine
    assert out[1].pos.shape == (2, 2)


def test_rollout_rejects_wrong_plans():
    with pytest.raises(ValueError, match=r"rollout: actions .* \[T, num_uavs=2\].*\(5, 3\)"):
        rollout(QUICK, jnp.ones((5, 3), jnp.int32))
    with pytest.raises(ValueError, match="rollout: actions"):
        rollout(QUICK, jnp.ones(5, jnp.int32))


def test_adapters_depend_on_the_env_alone():
    """The layout: adapters/ sits on top of env/ and imports nothing else of the package."""
    import ast
    from pathlib import Path

    import oc_mappo_jax.adapters as adapters

    for path in Path(adapters.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                target = "." * node.level + (node.module or "")
                assert target in (".", "..env") or target.startswith("..env."), f"{path.name} imports {target}"
            if isinstance(node, (ast.Import, ast.ImportFrom)) and not getattr(node, "level", 0):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module]
                assert not any(n.startswith("oc_mappo_jax") and not n.startswith("oc_mappo_jax.env")
                               for n in names), f"{path.name} imports {names}"

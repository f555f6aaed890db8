"""The PettingZoo adapter: PettingZoo's own test suite on it, and agreement with the native env."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pettingzoo.test as pzt
import pytest
from pettingzoo import ParallelEnv

from oc_mappo_jax.adapters import pettingzoo as ocpz
from oc_mappo_jax.env import get_preset, observe, rollout

QUICK = get_preset("quick").env


def _no_pettingzoo_warnings(fn, *args, **kwargs):
    """PettingZoo's checks report soft failures as warnings: count them as failures here."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn(*args, **kwargs)
    ours = [w for w in caught if "pettingzoo" in w.filename or "gymnasium" in w.filename]
    assert not ours, [f"{w.filename}:{w.lineno}: {w.message}" for w in ours]


@pytest.mark.parametrize("kw", [{}, {"action_mask_in_obs": True}, {"preset": "various"}],
                         ids=["box", "dict-obs", "various"])
def test_parallel_api_test(kw):
    kw = {"preset": "quick", **kw}
    env = ocpz.parallel_env(**kw)
    assert isinstance(env, ParallelEnv)
    _no_pettingzoo_warnings(pzt.parallel_api_test, env, num_cycles=60)


def test_paper_preset_is_the_default():
    env = ocpz.parallel_env()
    assert env.params == get_preset("paper").env
    assert env.possible_agents == ["uav_0", "uav_1", "uav_2"]
    assert env.observation_space("uav_0").shape == (32, 32, 11)
    _no_pettingzoo_warnings(pzt.parallel_api_test, env, num_cycles=70)


def test_stock_aec_seed_render_max_cycles_and_state_tests():
    _no_pettingzoo_warnings(pzt.parallel_seed_test, lambda: ocpz.parallel_env("quick"), num_cycles=30)
    _no_pettingzoo_warnings(pzt.api_test, ocpz.env("quick"), num_cycles=30)
    _no_pettingzoo_warnings(pzt.api_test, ocpz.env("quick", action_mask_in_obs=True), num_cycles=30)
    _no_pettingzoo_warnings(pzt.seed_test, lambda: ocpz.env("quick"), num_cycles=30)
    _no_pettingzoo_warnings(pzt.render_test, lambda render_mode=None: ocpz.env("quick", render_mode=render_mode))
    _no_pettingzoo_warnings(pzt.max_cycles_test, ocpz)  # max_cycles=4: PettingZoo's name for max_steps
    _no_pettingzoo_warnings(pzt.state_test, ocpz.env("quick"), ocpz.parallel_env("quick"))


def test_steps_agree_with_the_native_rollout():
    plan = np.random.default_rng(1).integers(0, 3, (QUICK.max_steps, QUICK.num_uavs)).astype(np.int32)
    traj = jax.jit(rollout)(QUICK, jnp.asarray(plan))
    env = ocpz.parallel_env("quick")
    obs, infos = env.reset(seed=3)
    rewards, ups = [], []
    for t in range(QUICK.max_steps):
        assert env.agents == ["uav_0", "uav_1"]
        obs, rew, term, trunc, infos = env.step({a: int(plan[t, i]) for i, a in enumerate(env.agents)})
        rewards.append(rew["uav_0"])
        ups.append([infos[a]["up"] for a in ("uav_0", "uav_1")])
        assert rew["uav_0"] == rew["uav_1"]  # the team reward
        assert not any(term.values())
        assert all(trunc.values()) == (t == QUICK.max_steps - 1)
    assert env.agents == []
    np.testing.assert_allclose(rewards, np.asarray(traj.reward), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ups, np.asarray(traj.up), rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(env._state.pos, np.asarray(traj.pos[-1]))
    np.testing.assert_allclose(obs["uav_1"], np.asarray(jax.jit(observe)(env._state, QUICK))[1], atol=1e-6)
    assert obs["uav_0"].dtype == np.float32 and isinstance(rew["uav_0"], float)


def test_reset_seed_is_reproducible_and_draws_the_training_distribution():
    env = ocpz.parallel_env("quick", target_spread=4)
    starts = []
    for seed in (0, 0, 1, 2, 3):
        obs, _ = env.reset(seed=seed)
        for _ in range(3):
            obs, *_ = env.step({a: 1 for a in env.agents})
        starts.append((tuple(env._target_start.tolist()), obs["uav_0"].copy()))
    assert starts[0][0] == starts[1][0]
    np.testing.assert_array_equal(starts[0][1], starts[1][1])
    assert len({s for s, _ in starts}) > 2  # different seeds, different target starts
    for (r, c), _ in starts:
        assert abs(r - 9) <= 4 and abs(c - 9) <= 4


def test_action_masks_in_infos_and_dict_observations():
    env = ocpz.parallel_env("quick", action_mask_in_obs=True, uav_headings=(4, 1))  # uav_0 faces west at col 0
    obs, infos = env.reset(seed=0)
    assert set(obs["uav_0"]) == {"observation", "action_mask"}
    np.testing.assert_array_equal(obs["uav_0"]["action_mask"], infos["uav_0"]["action_mask"])
    assert infos["uav_0"]["action_mask"].dtype == np.int8
    # facing west at (0, 0): left turns to SW (off grid), straight W (off grid), right to NW (off grid)
    # -> no move stays on the grid, so all three are allowed (the clipped move is what happens)
    np.testing.assert_array_equal(infos["uav_0"]["action_mask"], [1, 1, 1])
    np.testing.assert_array_equal(infos["uav_1"]["action_mask"], [1, 1, 1])
    env2 = ocpz.parallel_env("quick", uav_starts=((0, 5), (0, 9)), uav_headings=(0, 0))  # facing east on row 0
    _, infos = env2.reset(seed=0)
    np.testing.assert_array_equal(infos["uav_0"]["action_mask"], [1, 1, 0])  # a right turn (SE) leaves


def test_render_and_state():
    env = ocpz.parallel_env("quick", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    s = frame.shape[0] // QUICK.height
    # UAV 0 sits at (0, 0): row 0 is drawn at the bottom, its cell filled in UAV 0's colour
    assert tuple(frame[-s // 2, s // 2]) == (255, 89, 51)
    state = env.state()
    assert state.shape == (16, 16, 5) and env.state_space.contains(state)


def test_bad_input_reads_well():
    env = ocpz.parallel_env("quick")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"no action for \['uav_1'\]"):
        env.step({"uav_0": 1})
    with pytest.raises(ValueError, match="action of uav_0 must be an int in 0..2, got 3"):
        env.step({"uav_0": 3, "uav_1": 1})
    with pytest.raises(ValueError, match="unknown EnvParams field"):
        ocpz.parallel_env("quick", heigth=8)
    with pytest.raises(ValueError, match="unknown preset"):
        ocpz.parallel_env("nope")
    with pytest.raises(ValueError, match="EnvParams.p_detect"):
        ocpz.parallel_env("quick", p_detect=2.0)
    with pytest.raises(ValueError, match="render_mode"):
        ocpz.parallel_env("quick", render_mode="ansi")
    env = ocpz.parallel_env("quick", max_cycles=2)
    env.reset(seed=0)
    env.step({a: 1 for a in env.agents})
    env.step({a: 1 for a in env.agents})
    with pytest.raises(ValueError, match="episode is over"):
        env.step({"uav_0": 1, "uav_1": 1})

"""One fleet policy trained over several sizes (TrainConfig.train_cells, `--preset fleet`): every
reset draws a (side, fleet) cell and pads it into one static shape. On tiny cells (5x5 with 2 UAVs,
8x8 with 2, 10x10 with 3, padded into 10x10 with 3): the fleet networks read a padded env as the
native one, the draw gives every cell and its padded episode scores what the native env scores for
the same actions, one jitted trainer trains across them, and the configs and the checks around
them say what they accept."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.agents.config import TrainConfig, default_config
from oc_mappo_jax.agents.mappo import make_policy_fns, make_trainer
from oc_mappo_jax.env import (EnvParams, detection_probability, envelope, fleet_params, get_preset, pad_params, reset,
                              rollout, sample_cells, step_state)
from oc_mappo_jax.evaluate import ActorMaker, evaluate_policy
from oc_mappo_jax.scenarios import apply_overrides, check_network_fields, padded_selection, stack
from oc_mappo_jax.training.checkpoint import Checkpoints

CELLS = ((8, 2), (10, 3))
STATIC = envelope(CELLS, get_preset("fleet").env)  # 10x10, 3 UAVs, fleet_horizon(10) = 19 steps
TINY = dict(network="fleet", hidden=16, conv_features=(8, 8), conv_patches=(2, 2), ego_radius=2)


def native_of(padded: EnvParams, side: int, u: int) -> EnvParams:
    """The scenario a padded one stands for, at its own sizes."""
    starts = np.asarray(padded.uav_starts)[:u]
    return fleet_params(side, u, STATIC).replace(
        target_start=tuple(np.asarray(padded.target_start).tolist()), time_since_lost=int(padded.time_since_lost),
        uav_starts=tuple(map(tuple, starts.tolist())), uav_headings=tuple(np.asarray(padded.uav_headings)[:u].tolist()))


def test_the_fleet_policy_flies_a_padded_env_as_the_native_one():
    """5x5 with 2 UAVs inside 10x10 with 3 (5 -> 3 -> 2 patches: each conv reads a patch half in the
    padding): the same logits and value at every step of an episode, and the same P per scenario from
    the evaluation, which counts the padded episode to its horizon (9 of the 19 steps)."""
    config = TrainConfig(env=fleet_params(5, 2, STATIC), **TINY)
    _, _, logits_fn, value_fn = make_policy_fns(config)
    natives = [fleet_params(5, 2, STATIC).replace(target_start=t, time_since_lost=s)
               for t, s in (((3, 4), 2), ((1, 3), 0))]
    pads = [pad_params(n, STATIC) for n in natives]
    trainer = make_trainer(config)
    actor, critic = jax.jit(trainer.init)(jax.random.PRNGKey(3)).params
    actor = jax.tree.map(lambda x: x + 0.05 * jnp.sin(jnp.arange(x.size, dtype=jnp.float32)).reshape(x.shape), actor)

    @jax.jit
    def both(actor, critic, native, pad, actions):
        def episode(env, a_all):
            _, s = reset(jax.random.PRNGKey(0), env)

            def body(s, a):
                out = logits_fn(actor, s, env), value_fn(critic, s, env)
                return step_state(jax.random.PRNGKey(0), s, a, env)[0], out

            return jax.lax.scan(body, s, a_all)[1]

        return episode(native, actions[:, :2]), episode(pad, actions)

    actions = jnp.asarray(np.random.default_rng(0).integers(0, 3, (9, 3)), jnp.int32)
    (lg_n, v_n), (lg_p, v_p) = both(actor, critic, natives[0], pads[0], actions)
    np.testing.assert_allclose(np.asarray(lg_p)[:, :2], np.asarray(lg_n), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(np.asarray(v_p), np.asarray(v_n), rtol=1e-4, atol=1e-5)
    assert np.ptp(np.asarray(lg_n)[:, :, 1] - np.asarray(lg_n)[:, :, 0]) > 1e-3  # the logits move: a real test

    maker = ActorMaker(logits_fn)
    ev = {k: evaluate_policy(s, maker, actor, num_episodes=1, num_walks=1, key=jax.random.PRNGKey(0), with_mc=False)
          for k, s in (("native", natives), ("padded", pads))}
    np.testing.assert_allclose(ev["padded"].predicted, ev["native"].predicted, rtol=0, atol=1e-6)
    assert np.all(ev["native"].predicted > 0.05)


@functools.partial(jax.jit, static_argnums=1)
def draws(keys, cells):
    return jax.vmap(lambda k: sample_cells(k, STATIC, cells, "fleet"))(keys)


def test_the_reset_draws_every_cell_and_a_padded_episode_scores_the_native_one():
    drawn = draws(jax.random.split(jax.random.PRNGKey(0), 32), CELLS)
    side, fleet = np.asarray(drawn.valid_height), np.asarray(drawn.active).sum(-1)
    assert set(zip(side.tolist(), fleet.tolist())) == set(CELLS)  # every cell, each with its own fleet
    np.testing.assert_array_equal(np.asarray(drawn.valid_width), side)
    np.testing.assert_array_equal(np.asarray(drawn.horizon), np.where(side == 8, 15, 19))
    rng = np.random.default_rng(1)
    pads, natives, plans = [], [], []
    for i in (int(np.argmax(side == 8)), int(np.argmax(side == 10))):
        pad = jax.tree.map(lambda x: x[i], drawn)
        s, u = int(side[i]), int(fleet[i])
        pads.append(pad)
        natives.append(native_of(pad, s, u))
        plans.append(rng.integers(0, 3, (STATIC.max_steps, 3)))
    for pad, native, plan in zip(pads, natives, plans):
        t, u = native.max_steps, native.num_uavs
        p_nat = detection_probability(rollout(native, jnp.asarray(plan[:t, :u], jnp.int32)).up)
        p_pad = detection_probability(rollout(pad, jnp.asarray(plan, jnp.int32)).up[:t])
        np.testing.assert_allclose(float(p_pad), float(p_nat), rtol=0, atol=1e-6)
        assert float(p_nat) > 0.0


def test_one_jitted_trainer_trains_across_the_cells(tmp_path):
    config = TrainConfig(env=STATIC, scenario_space="fleet", train_cells=CELLS, num_envs=8, rollout_steps=16,
                         num_minibatches=2, update_epochs=1, **TINY)
    trainer = make_trainer(config)
    ls = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    before = ls.params.actor
    ls, m = jax.jit(trainer.update)(ls)
    assert set(np.asarray(ls.envs["valid_height"]).tolist()) <= {8, 10}
    assert float(m["episodes"]) >= 1  # the 8x8 episodes end at their 15-step horizon inside the rollout
    assert all(np.isfinite(float(v)) for v in m.values())
    moved = jax.tree.map(lambda a, b: float(jnp.max(jnp.abs(a - b))), ls.params.actor, before)
    assert max(jax.tree.leaves(moved)) > 0
    # the environments' own leaves are checkpointed and restored with the rest of the state
    ckpt = Checkpoints(tmp_path / "checkpoints")
    try:
        ckpt.save(1, ls, {"update": 1, "wall_s": 0.0})
        back, _ = ckpt.restore(jax.eval_shape(lambda: ls))
    finally:
        ckpt.close()
    for k in ("active", "valid_height", "horizon", "uav_starts"):
        np.testing.assert_array_equal(np.asarray(back.envs[k]), np.asarray(ls.envs[k]))


def test_the_best_checkpoint_is_chosen_on_the_validation_cells_padded():
    """fleet_valid.json holds (20, 2) and (24, 3): their scenarios padded into 24x24 with 3 UAVs; a
    cell the set lacks is its base scenario alone."""
    static = envelope(((20, 2), (24, 3)), get_preset("fleet").env)
    scen, where = padded_selection(static, ((20, 2), (24, 3)), "fleet")
    assert len(scen) == 32 and "fleet_valid.json" in where and "eval" not in where
    assert [int(s.valid_height) for s in scen] == [20] * 16 + [24] * 16
    one = stack(scen)  # the size leaves traced: one program for both cells
    assert np.asarray(one.active).shape == (32, 3) and np.asarray(one.active)[:16, 2].sum() == 0
    scen, where = padded_selection(STATIC, CELLS, "fleet")
    assert len(scen) == 2 and "base scenario" in where


def test_preset_fleet_pads_its_cells_and_refuses_the_fixed_networks():
    config = default_config("fleet", network="fleet")
    assert (config.env.height, config.env.width, config.env.num_uavs, config.env.max_steps) == (40, 40, 4, 75)
    assert len(config.train_cells) == 12 and (20, 2) in config.train_cells
    assert TrainConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="needs --network fleet") as e:
        default_config("fleet")
    assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="--height"):
        default_config("fleet", network="fleet", env=get_preset("fleet").env.replace(height=36, width=36))
    with pytest.raises(ValueError, match=r"cell \(12, 3\)"):
        TrainConfig(env=STATIC, scenario_space="fleet", train_cells=((12, 3),), **TINY)


def test_size_leaves_are_per_scenario_and_fleet_networks_fly_any_size():
    pad = pad_params(fleet_params(8, 2, STATIC), STATIC)
    entry = {"active": [True, True, False], "valid_height": 8, "valid_width": 8, "horizon": 15}
    got = apply_overrides(STATIC, {**entry, "uav_starts": np.asarray(pad.uav_starts).tolist()}, "test")
    assert int(got.valid_height) == 8
    mixed = stack([got, STATIC])  # a padded scenario beside an unpadded one: the latter's leaves pad nothing
    np.testing.assert_array_equal(np.asarray(mixed.valid_height), [8, 10])
    np.testing.assert_array_equal(np.asarray(mixed.active), [[1, 1, 0], [1, 1, 1]])
    jax.tree.map(lambda _: None, pad)  # JAX's placeholder rebuild (shardings of LearnerState.envs) is no scenario
    check_network_fields(STATIC, fleet_params(20, 2), "fleet")
    with pytest.raises(ValueError, match="cannot change"):
        check_network_fields(STATIC, fleet_params(20, 2))


def test_the_cli_trains_over_sizes_with_the_fleet_network_and_one_cell_with_cell(tmp_path, capsys):
    from oc_mappo_jax.cli.main import build_parser, main
    from oc_mappo_jax.cli.train_cmd import config_from_args

    def config(*argv):
        return config_from_args(build_parser().parse_args(["train", "--out", str(tmp_path / "run"), *argv]))

    assert len(config("--preset", "fleet", "--network", "fleet").train_cells) == 12
    assert main(["train", "--preset", "fleet", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip()
    assert "needs --network fleet" in err and len(err.splitlines()) == 1 and not (tmp_path / "run").exists()
    one = config("--preset", "fleet", "--cell", "24,3")
    assert (one.env.height, one.env.num_uavs, one.env.max_steps, one.train_cells) == (24, 3, 45, ())
    assert one.env.uav_starts == fleet_params(24, 3).uav_starts and one.scenario_space == "fleet"
    with pytest.raises(ValueError, match="--cell: .*--max-steps"):
        config("--preset", "fleet", "--cell", "24,3", "--max-steps", "50")

"""The fleet networks (TrainConfig.network "fleet"): one set of weights for any grid and any fleet.
The actor equals a direct computation on the image it stands for, permuting the UAVs permutes its
logits, masked (padding) UAVs change nothing, and a run trains, checkpoints and flies with it; an old
run's config reads as today's networks."""

import dataclasses
import functools
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.agents.config import TrainConfig, default_config
from oc_mappo_jax.agents.features import ego_view
from oc_mappo_jax.agents.mappo import make_policy_fns, network_inputs
from oc_mappo_jax.agents.nets import (POOLED, Board, FleetActorNet, FleetCriticNet, PatchConvStack, PooledDense,
                                      adaptive_avg_pool, pad_to_multiple, patchify, pool_matrix)
from oc_mappo_jax.env import EnvParams, reset
from oc_mappo_jax.env.observe import uav_planes

SMALL = dict(features=(8, 8), patches=(2, 2), hidden=16)
RADIUS = 2


ACTOR = FleetActorNet(**SMALL, ego_features=8, team_features=8)
CRITIC = FleetCriticNet(**SMALL, team_features=8)


@functools.partial(jax.jit, static_argnums=1)
def fleet_state(key, params):
    _, state = reset(key, params)
    return state.replace(heading=jnp.array((1, 2, 6, 3)[:params.num_uavs]), t=jnp.array(3))


def fleet_params(side, uavs):
    cells = ((1, 2), (3, 0), (2, 5), (side - 2, side - 3))[:uavs]
    return EnvParams(height=side, width=side, num_uavs=uavs, max_steps=10, target_start=(side // 2, side // 2),
                     time_since_lost=2, uav_starts=cells, uav_headings=(1,) * uavs)


def fleet_case(side, uavs):
    """(state, params) of a side x side grid with `uavs` UAVs apart at several headings, 3 steps in.
    (Placed by hand, and every helper here one jitted program: op-by-op env steps and crops would
    compile dozens of small programs that the persistent cache does not keep.)"""
    params = fleet_params(side, uavs)
    return fleet_state(jax.random.PRNGKey(0), params), params


def perturbed(variables):
    return jax.tree.map(lambda x: x + 0.01 * jnp.arange(x.size).reshape(x.shape) / x.size, variables)


@functools.partial(jax.jit, static_argnums=1)
def init_nets(key, params):
    state = fleet_state(key, params)
    board = Board.of(state, params)
    k_a, k_c = jax.random.split(key)
    return (perturbed(ACTOR.init(k_a, board, ego_view(state, params, RADIUS))),
            perturbed(CRITIC.init(k_c, board)))


@pytest.fixture(scope="module")
def nets():
    """Actor and critic weights made on a 12x12 grid with 3 UAVs, read everywhere below."""
    return init_nets(jax.random.PRNGKey(1), fleet_params(12, 3))


@functools.partial(jax.jit, static_argnums=2)
def _actor(a, state, params, active):
    return ACTOR.apply(a, Board.of(state, params), ego_view(state, params, RADIUS, active), active)


@functools.partial(jax.jit, static_argnums=2)
def _critic(c, state, params, active):
    return CRITIC.apply(c, Board.of(state, params), active)


def run_actor(nets, state, params, active=None):
    return _actor(nets[0], state, params, active)


def run_critic(nets, state, params, active=None):
    return _critic(nets[1], state, params, active)


def direct_actor(net, p, state, params, active):
    """The fleet actor written out: a plain patch conv over each UAV's image (belief, the active UAVs'
    summed planes, time left, its own planes), the teammates' features in NumPy, mean / max pooled."""
    u = params.num_uavs
    planes = np.asarray(uav_planes(state, params))  # [U, H, W, 3]
    belief = np.asarray(state.tpm) / np.asarray(state.tpm).max()
    left = 1.0 - float(state.t) / params.max_steps
    summed = (planes * active[:, None, None, None]).sum(0)
    image = np.stack([np.concatenate([belief[..., None], summed, np.full(belief.shape + (1,), left), planes[i]], -1)
                      for i in range(u)])
    p0 = net.patches[0]
    x = jax.nn.relu(patchify(pad_to_multiple(jnp.asarray(image), p0), p0) @ p["first_kernel"] + p["first_bias"])
    pos, hd = np.asarray(state.pos, float), np.asarray(state.heading)
    team = []
    for i in range(u):
        th = hd[i] * np.pi / 4
        rows = []
        for j in range(u):
            dr, dc = pos[j] - pos[i]
            dist = max(abs(dr), abs(dc))
            f = np.array([dr * np.sin(th) + dc * np.cos(th), dr * np.cos(th) - dc * np.sin(th), dist, 0, 0, 0]) / 16
            f[3:] = 1 / (1 + dist), np.cos((hd[j] - hd[i]) * np.pi / 4), np.sin((hd[j] - hd[i]) * np.pi / 4)
            rows.append(f)
        h = np.maximum(np.array(rows) @ p["team"]["Dense_0"]["kernel"] + p["team"]["Dense_0"]["bias"], 0)
        h = np.maximum(h @ p["team"]["Dense_1"]["kernel"] + p["team"]["Dense_1"]["bias"], 0)
        mates = [j for j in range(u) if j != i and active[j]]
        team.append(np.concatenate([h[mates].mean(0), h[mates].max(0)]) if mates else np.zeros(2 * h.shape[1]))
    crops, scalars = jax.jit(ego_view, static_argnums=(1, 2))(state, params, RADIUS, jnp.asarray(active))
    e = jax.nn.relu(crops.reshape(u, -1) @ p["ego"]["kernel"] + p["ego"]["bias"])
    extra = jnp.concatenate([jnp.asarray(np.array(team), jnp.float32), e, scalars], -1)
    stack = PatchConvStack(net.features[1:], net.patches[1:], net.hidden, net.activation, pool=POOLED)
    x = jax.jit(stack.apply)({"params": p["PatchConvStack_0"]}, x, extra)
    return x @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"]


def test_pooling_averages_bins_and_is_the_identity_at_its_own_size():
    assert np.array_equal(pool_matrix(4, 4), np.eye(4))
    x = jax.random.normal(jax.random.PRNGKey(0), (5, 3, 2))
    got = np.asarray(adaptive_avg_pool(x, 4))
    rows, cols = [(0, 2), (1, 3), (2, 4), (3, 5)], [(0, 1), (0, 2), (1, 3), (2, 3)]  # 5 -> 4 and 3 -> 4 bins
    want = np.array([[np.asarray(x)[a:b, c:d].mean((0, 1)) for c, d in cols] for a, b in rows])
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)
    square = jax.random.normal(jax.random.PRNGKey(1), (4, 4, 2))
    np.testing.assert_array_equal(np.asarray(adaptive_avg_pool(square, 4)), np.asarray(square))


@pytest.mark.parametrize("side", [2, 5])  # fewer cells than pooled (the pooling folded into the kernel), more
def test_the_pooled_dense_layer_is_a_dense_layer_on_the_pooled_map(side):
    x = jax.random.normal(jax.random.PRNGKey(0), (3, side, side, 4))
    extra = jax.random.normal(jax.random.PRNGKey(1), (3, 5))
    layer = PooledDense(POOLED, 6)
    v = perturbed(jax.jit(layer.init)(jax.random.PRNGKey(2), x, extra))
    k, b = v["params"]["Dense_0"]["kernel"], v["params"]["Dense_0"]["bias"]
    flat = jnp.concatenate([adaptive_avg_pool(x, POOLED).reshape(3, -1), extra], -1)
    got = jax.jit(layer.apply)(v, x, extra)
    np.testing.assert_allclose(np.asarray(got), np.asarray(flat @ k + b), rtol=1e-5, atol=1e-5)


def test_at_32x32_the_conv_stack_leaves_4x4_so_the_pooling_is_the_identity():
    """The paper's grid and convs: the fleet trunk reads as many map features as today's flattened one."""
    widths = {}
    for network in ("fixed", "fleet"):
        config = TrainConfig(**{**default_config("paper").__dict__, "network": network})
        actor, _, _, _ = make_policy_fns(config)
        actor_inputs, _ = network_inputs(config)
        shapes = jax.eval_shape(lambda k: actor.init(k, *actor_inputs(reset(k, config.env)[1])), jax.random.PRNGKey(0))
        stack = shapes["params"]["PatchConvStack_0"]
        first = stack["PooledDense_0"]["Dense_0"] if network == "fleet" else stack["Dense_1"]
        widths[network] = first["kernel"].shape[0]
    assert widths["fleet"] - widths["fixed"] == 2 * 32  # the same 4x4x32 map features, plus the teammates


@pytest.mark.parametrize("active", [(1, 1, 1), (1, 0, 1)])
def test_fleet_actor_equals_the_direct_computation(nets, active):
    state, params = fleet_case(12, 3)
    active = np.array(active, bool)
    got = run_actor(nets, state, params, jnp.asarray(active))
    want = direct_actor(ACTOR, nets[0]["params"], state, params, active)
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-4, atol=1e-5)


def test_permuting_the_uavs_permutes_the_logits_and_keeps_the_value(nets):
    state, params = fleet_case(12, 3)
    perm = np.array([2, 0, 1])
    swapped = state.replace(pos=state.pos[perm], heading=state.heading[perm])
    active = jnp.array([True, True, False])
    np.testing.assert_allclose(np.asarray(run_actor(nets, swapped, params, active[perm])),
                               np.asarray(run_actor(nets, state, params, active))[perm], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(float(run_critic(nets, swapped, params, active[perm])),
                               float(run_critic(nets, state, params, active)), rtol=1e-5)
    logits = np.asarray(run_actor(nets, state, params))
    assert not np.allclose(logits[0], logits[1])  # the UAVs differ in what they see: a real permutation


def test_a_masked_uav_changes_nothing_the_active_ones_read(nets):
    """A fleet of 3 with UAV 2 masked flies as the fleet of its 2 active UAVs, wherever UAV 2 is."""
    state, params = fleet_case(12, 3)
    active = jnp.array([True, True, False])
    moved = state.replace(pos=state.pos.at[2].set(jnp.array([6, 7])), heading=state.heading.at[2].set(5))
    base = np.asarray(run_actor(nets, state, params, active))
    np.testing.assert_allclose(np.asarray(run_actor(nets, moved, params, active))[:2], base[:2], rtol=1e-5, atol=1e-6)
    two = dataclasses.replace(params, num_uavs=2, uav_starts=params.uav_starts[:2],
                              uav_headings=params.uav_headings[:2])
    alone = state.replace(pos=state.pos[:2], heading=state.heading[:2])
    np.testing.assert_allclose(np.asarray(run_actor(nets, alone, two)), base[:2], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(float(run_critic(nets, moved, params, active)), float(run_critic(nets, alone, two)),
                               rtol=1e-5)
    assert not np.allclose(np.asarray(run_actor(nets, moved, params))[:2], base[:2])  # unmasked, it is seen


def test_one_set_of_weights_flies_grids_and_fleets_of_several_sizes(nets):
    """The weights made on 12x12 with 3 UAVs (the fixture's), on 8x8 with 2 and 16x16 with 4."""
    seen = {}
    for side, uavs in ((8, 2), (12, 3), (16, 4)):
        state, params = fleet_case(side, uavs)
        lg, v = run_actor(nets, state, params), run_critic(nets, state, params)
        assert lg.shape == (uavs, 3) and np.all(np.isfinite(np.asarray(lg))) and np.isfinite(float(v))
        seen[side] = np.asarray(lg)[:2]
    assert not np.allclose(seen[8], seen[16])


def test_an_old_runs_config_reads_as_todays_networks():
    saved = json.loads((Path(__file__).parent.parent / "pretrained" / "paper" / "config.json").read_text())
    assert "network" not in saved["train"]
    config = TrainConfig.from_dict(saved["train"])
    assert config.network == "fixed"
    with pytest.raises(ValueError, match="network"):
        TrainConfig(network="fleet", algo="d3qn")


def test_train_network_fleet_trains_checkpoints_and_flies(tmp_path):
    from helpers import TINY_FLAGS
    from oc_mappo_jax import load_policy
    from oc_mappo_jax.cli.main import main

    out = tmp_path / "run"
    # (no crop, summed critic planes: the branches the networks' tests above do not take, and less to compile)
    assert main(["train", *TINY_FLAGS, "--network", "fleet", "--ego-radius", "0", "--critic-input", "global",
                 "--num-updates", "1", "--out", str(out)]) == 0
    assert json.loads((out / "config.json").read_text())["train"]["network"] == "fleet"
    policy = load_policy(out)
    config = TrainConfig.from_dict(json.loads((out / "config.json").read_text())["train"])
    _, state = reset(jax.random.PRNGKey(0), config.env)
    actions = jax.jit(policy)(jax.random.PRNGKey(1), state, config.env)
    assert actions.shape == (config.env.num_uavs,)
    summary = json.loads((out / "summary.json").read_text())
    assert 0.0 <= summary["detection_prob_predicted"] <= 1.0
    # the trained actor (8x8, 2 UAVs) on a 12x12 grid with 3, through the trainer's own logits_fn
    from oc_mappo_jax.training.loop import load_run

    _, algo, (ls, _), _ = load_run(out)
    _, _, logits_fn, _ = make_policy_fns(config)
    state, params = fleet_case(12, 3)
    actor = jax.tree.map(lambda x: x[0], algo.policy_params(ls))
    lg = jax.jit(lambda a, s: logits_fn(a, s, params))(actor, state)
    assert lg.shape == (3, 3) and np.all(np.isfinite(np.asarray(lg)))
    # and load_policy's policy flies that size too: the actor is told the env it flies
    flown = jax.jit(policy)(jax.random.PRNGKey(1), state, params)
    np.testing.assert_array_equal(np.asarray(flown), np.argmax(np.asarray(lg), -1))

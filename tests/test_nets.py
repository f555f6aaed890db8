"""The factored networks equal plain patch-conv networks on the image channels they stand for: the
actor on each UAV's observation `observe(state)` (and a plain Dense on its flattened egocentric
crop), the critic on `critic_state` (per_uav) or `global_state` (global), with the same parameters."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.agents.features import critic_state, ego_view
from oc_mappo_jax.agents.nets import ActorNet, Board, CriticNet, PatchConvStack, pad_to_multiple, patchify
from oc_mappo_jax.env import EnvParams, global_state, observe, reset, step


def plain_net(net, p, image, first_kernel, first_bias, head, ego=None):
    """The unfactored network: a patch conv over the full image [..., H, W, C], then the rest (with
    the actor's egocentric crop: a plain Dense on the flattened crop)."""
    p0 = net.patches[0]
    # first_kernel [p0*p0*C, f0], patch-major then channel, as patchify lays it out
    x = jax.nn.relu(patchify(pad_to_multiple(image, p0), p0) @ first_kernel + first_bias)
    extra = None
    if ego is not None:
        crops, scalars = ego
        e = jax.nn.relu(crops.reshape(crops.shape[0], -1) @ p["ego"]["kernel"] + p["ego"]["bias"])
        extra = jnp.concatenate([e, scalars], -1)
    stack = PatchConvStack(net.features[1:], net.patches[1:], net.hidden, net.activation)
    x = stack.apply({"params": p["PatchConvStack_0"]}, x, extra)
    return x @ head["kernel"] + head["bias"]


def moved_state(grid, uavs):
    h, w = grid
    starts = ((0, 0), (0, 2), (2, 0))[:uavs]
    params = EnvParams(height=h, width=w, num_uavs=uavs, max_steps=10, target_start=(h // 2, w // 2),
                       time_since_lost=2, uav_starts=starts, uav_headings=(1,) * uavs)

    def moved(key):
        _, state = reset(key, params)
        for t in range(3):  # move off the start so positions sit at different patch offsets, time left < 1
            _, state, *_ = step(jax.random.PRNGKey(t), state, jnp.array([0, 1, 2][:uavs]), params)
        return state

    return jax.jit(moved)(jax.random.PRNGKey(0)), params  # one program (op by op: seconds a grid)


def perturbed(variables):
    """Non-trivial biases (the bias path is checked too) and no two weights alike."""
    return jax.tree.map(lambda x: x + 0.01 * jnp.arange(x.size).reshape(x.shape) / x.size, variables)


CASES = [((16, 16), (4, 2), 2), ((10, 9), (4, 2), 3), ((8, 8), (2, 2), 1)]


# every grid without the egocentric crop, and the padded one with it
@pytest.mark.parametrize("grid,patches,uavs,ego_radius", [(*c, 0) for c in CASES] + [(*CASES[1], 2)])
def test_factored_actor_equals_conv_on_observation(grid, patches, uavs, ego_radius):
    state, params = moved_state(grid, uavs)
    net = ActorNet(num_uavs=uavs, features=(8, 16), patches=patches, hidden=32, ego_features=8)

    def inputs(state):
        return Board.of(state, params), ego_view(state, params, ego_radius) if ego_radius else None

    def both(variables, state):  # one program (op by op: seconds a case)
        board, ego = inputs(state)
        p = variables["params"]
        return (net.apply(variables, board, ego),
                plain_net(net, p, observe(state, params), p["first_kernel"], p["first_bias"], p["Dense_0"], ego))

    variables = perturbed(jax.jit(lambda k, s: net.init(k, *inputs(s)))(jax.random.PRNGKey(1), state))
    got, want = jax.jit(both)(variables, state)
    assert got.shape == (uavs, 3)
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("critic_input", ["per_uav", "global"])
@pytest.mark.parametrize("grid,patches,uavs", CASES[:2])  # 2 and 3 UAVs (the per-UAV planes' order), padding
def test_factored_critic_equals_conv_on_its_state(grid, patches, uavs, critic_input):
    state, params = moved_state(grid, uavs)
    net = CriticNet(features=(8, 16), patches=patches, hidden=32, critic_input=critic_input)
    image_of = critic_state if critic_input == "per_uav" else global_state

    def both(variables, state):  # one program (op by op: seconds a case)
        p = variables["params"]
        want = plain_net(net, p, image_of(state, params), p["Dense_0"]["kernel"], p["Dense_0"]["bias"], p["Dense_1"])
        return net.apply(variables, Board.of(state, params)), want[..., 0]

    variables = perturbed(jax.jit(lambda k, s: net.init(k, Board.of(s, params)))(jax.random.PRNGKey(1), state))
    p = variables["params"]
    image = jax.eval_shape(image_of, state, params)
    assert p["Dense_0"]["kernel"].shape[0] == patches[0] ** 2 * image.shape[-1]  # the plain conv's parameters
    got, want = jax.jit(both)(variables, state)
    assert got.shape == ()
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-4, atol=1e-5)


def test_two_uavs_in_one_cell_add_up_like_their_planes():
    """The summed planes of the global state count a shared cell twice: so does the factored sum."""
    state, params = moved_state((8, 8), 2)
    state = state.replace(pos=jnp.array([[3, 5], [3, 5]]), heading=jnp.array([2, 5]))
    net = CriticNet(features=(8, 16), patches=(2, 2), hidden=32, critic_input="global")
    variables = perturbed(jax.jit(lambda k, s: net.init(k, Board.of(s, params)))(jax.random.PRNGKey(2), state))

    def both(variables, state):  # one program (op by op: seconds)
        p = variables["params"]
        want = plain_net(net, p, global_state(state, params), p["Dense_0"]["kernel"], p["Dense_0"]["bias"],
                         p["Dense_1"])[..., 0]
        return net.apply(variables, Board.of(state, params)), want

    got, want = jax.jit(both)(variables, state)
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-4, atol=1e-5)

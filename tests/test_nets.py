"""The factored actor equals a plain patch-conv network applied to each UAV's observation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax.agents.nets import ActorNet, PatchConvStack, pad_to_multiple, patchify
from oc_mappo_jax.env import EnvParams, global_state, observe, reset, step


def dense_reference(net: ActorNet, variables, obs):
    """The unfactored network: conv over the full observation image [U, H, W, C]."""
    p = variables["params"]
    p0 = net.patches[0]
    kernel = p["first_kernel"]  # [p0*p0*C, f0], patch-major then channel, as patchify lays it out
    x = patchify(pad_to_multiple(obs, p0), p0) @ kernel + p["first_bias"]
    x = jax.nn.relu(x)
    stack = PatchConvStack(net.features[1:], net.patches[1:], net.hidden, net.activation)
    x = stack.apply({"params": p["PatchConvStack_0"]}, x)
    head = p["Dense_0"]
    return x @ head["kernel"] + head["bias"]


@pytest.mark.parametrize("grid,patches,uavs", [((16, 16), (4, 2), 2), ((10, 9), (4, 2), 3), ((8, 8), (2, 2), 1)])
def test_factored_actor_equals_conv_on_observation(grid, patches, uavs):
    h, w = grid
    starts = ((0, 0), (0, 2), (2, 0))[:uavs]
    params = EnvParams(height=h, width=w, num_uavs=uavs, max_steps=10, target_start=(h // 2, w // 2),
                       time_since_lost=2, uav_starts=starts, uav_headings=(1,) * uavs)
    _, state = reset(jax.random.PRNGKey(0), params)
    for t in range(3):  # move off the start so positions sit at different patch offsets
        _, state, *_ = step(jax.random.PRNGKey(t), state, jnp.array([0, 1, 2][:uavs]), params)
    net = ActorNet(num_uavs=uavs, features=(8, 16), patches=patches, hidden=32)
    g = global_state(state, params)
    variables = net.init(jax.random.PRNGKey(1), g, state.pos, state.heading)
    # non-trivial biases, so the bias path is checked too
    variables = jax.tree.map(lambda x: x + 0.01 * jnp.arange(x.size).reshape(x.shape) / x.size, variables)
    got = net.apply(variables, g, state.pos, state.heading)
    want = dense_reference(net, variables, observe(state, params))
    assert got.shape == (uavs, 3)
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-4, atol=1e-5)

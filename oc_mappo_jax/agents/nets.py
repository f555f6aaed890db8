"""Actor and critic networks (paper Fig. 4, 5.3): conv layers -> flatten -> 3 dense layers of 128.

Why patch convolutions: every conv here has stride equal to its kernel ("patchify"), so it is a
reshape plus one matmul. On XLA CPU a general convolution's backward pass inside `lax.scan` keeps
slow layouts (measured 15-20x slower than the same maths as a matmul), and downsampling in the
first layer cuts the FLOPs per sample by the square of the patch size.

Why the actor's first layer is factored: the actor observation (env/observe.py) is the global
state plus per-UAV planes (own position, own heading at that cell, constant one-hot ID planes).
A convolution is linear, so conv(obs_u) = conv(shared) + conv(own_u) + conv(id_u): the shared
part is computed once per environment instead of once per UAV, the own planes are non-zero in a
single patch, and a constant plane contributes the same vector to every patch. `ActorNet` computes
exactly the patch conv of `observe(state)` (a test checks it against the dense computation) at
about 1/U of the cost.
"""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from ..env.observe import _ANGLES

ACTIVATIONS = {"tanh": nn.tanh, "relu": nn.relu}


def orthogonal(scale: float = np.sqrt(2)):
    """Orthogonal initialisation that stays safe under `jax.vmap` on XLA:CPU.

    Flax's initializer draws a QR decomposition. Vmapped (seeds, sweep settings), that becomes a
    batched LAPACK call, and jaxlib's CPU kernel for it (`lapack_sorgqr_ffi` -> `ParallelBatchMap`)
    splits the batch over the same thread pool that runs XLA's thunks, then blocks waiting: two such
    calls in flight on a 2-thread pool wait for each other forever. Bisected: jaxlib 0.10.0 to
    0.10.2 hang, 0.9.2 and older do not; with batch 2 on 2 threads it needs width >= 54, where
    jaxlib's chunking rule first splits the batch. So a batch of draws is done one after another
    with `lax.map`, each an unbatched QR: the same numbers as unbatched calls, at a cost paid once
    per run.
    """
    base = nn.initializers.orthogonal(scale)

    def init(key, shape, dtype=jnp.float32):
        @jax.custom_batching.custom_vmap
        def draw(k):
            return base(k, shape, dtype)

        @draw.def_vmap
        def _draw_batched(axis_size, in_batched, k):
            return jax.lax.map(draw, k), True

        return draw(key)

    return init


def patchify(x: jax.Array, p: int) -> jax.Array:
    """[..., H, W, C] -> [..., H/p, W/p, p*p*C] (non-overlapping p x p patches, row-major)."""
    *lead, h, w, c = x.shape
    x = x.reshape(*lead, h // p, p, w // p, p, c)
    x = jnp.swapaxes(x, -4, -3)
    return x.reshape(*lead, h // p, w // p, p * p * c)


def pad_to_multiple(x: jax.Array, m: int) -> jax.Array:
    """Zero-pad the H and W axes of [..., H, W, C] up to multiples of m."""
    h, w = x.shape[-3], x.shape[-2]
    ph, pw = (-h) % m, (-w) % m
    if ph == 0 and pw == 0:
        return x
    pad = [(0, 0)] * (x.ndim - 3) + [(0, ph), (0, pw), (0, 0)]
    return jnp.pad(x, pad)


class PatchConvStack(nn.Module):
    """Patch convs after the first one, then flatten and the dense head trunk."""

    features: Sequence[int]
    patches: Sequence[int]
    hidden: int
    activation: str

    @nn.compact
    def __call__(self, x, extra=None):  # x: [..., h, w, c] after the first layer; extra: [..., E]
        for f, p in zip(self.features, self.patches):
            x = pad_to_multiple(x, p)
            x = nn.relu(nn.Dense(f, kernel_init=orthogonal())(patchify(x, p)))
        x = x.reshape(*x.shape[:-3], -1)
        if extra is not None:  # per-sample features beside the map's (the actor's egocentric view)
            x = jnp.concatenate([x, extra], -1)
        act = ACTIVATIONS[self.activation]
        for _ in range(3):  # three dense layers of `hidden` (paper 5.3)
            x = act(nn.Dense(self.hidden, kernel_init=orthogonal())(x))
        return x


class CriticNet(nn.Module):
    """V(global state): [..., H, W, GLOBAL_CHANNELS] -> [...]."""

    features: Sequence[int] = (16, 32)
    patches: Sequence[int] = (4, 2)
    hidden: int = 128
    activation: str = "tanh"

    @nn.compact
    def __call__(self, g):
        p0 = self.patches[0]
        x = patchify(pad_to_multiple(g, p0), p0)
        x = nn.relu(nn.Dense(self.features[0], kernel_init=orthogonal())(x))
        x = PatchConvStack(self.features[1:], self.patches[1:], self.hidden, self.activation)(x)
        return nn.Dense(1, kernel_init=orthogonal(1.0))(x)[..., 0]


class ActorNet(nn.Module):
    """Shared policy: (global state [H, W, Cg], pos [U, 2], heading [U]) -> logits [U, 3].

    Equal to a patch-conv network applied to each UAV's observation `observe(state)`; see the
    module docstring for the factoring. With `ego` = (crops [U, s, s, C], scalars [U, S]) from
    agents/features.py, a dense layer of `ego_features` reads each UAV's egocentric crop, and it
    and the scalars join the map features before the dense trunk. Works on one environment; vmap
    for batches.
    """

    num_uavs: int
    features: Sequence[int] = (16, 32)
    patches: Sequence[int] = (4, 2)
    hidden: int = 128
    activation: str = "tanh"
    num_actions: int = 3
    ego_features: int = 64

    @nn.compact
    def __call__(self, g, pos, heading, ego=None):
        u, p0, f0 = self.num_uavs, self.patches[0], self.features[0]
        h, w, cg = g.shape
        c_obs = cg + 3 + u  # observe(): global, own (pos, cos, sin), one-hot ID
        kernel = self.param("first_kernel", orthogonal(), (p0 * p0 * c_obs, f0)).reshape(p0, p0, c_obs, f0)
        bias = self.param("first_bias", nn.initializers.zeros, (f0,))

        # shared channels: once per environment
        gp = patchify(pad_to_multiple(g, p0), p0)  # [h', w', p0*p0*cg]
        shared = gp @ kernel[:, :, :cg].reshape(-1, f0)  # [h', w', f0]
        # constant ID planes: each patch gets the sum of the ID kernel over its in-grid pixels
        inside = pad_to_multiple(jnp.ones((h, w, 1)), p0)
        inside = patchify(inside, p0)  # [h', w', p0*p0]
        id_kernel = kernel[:, :, cg + 3 :].reshape(p0 * p0, u, f0)
        ids = jnp.einsum("ijk,kuf->uijf", inside, id_kernel)  # [U, h', w', f0]
        # own planes: non-zero in one pixel, so one kernel tap per UAV
        own_vals = jnp.stack(
            [jnp.ones(u), jnp.asarray(np.cos(_ANGLES))[heading], jnp.asarray(np.sin(_ANGLES))[heading]], -1
        )  # [U, 3]
        taps = kernel[pos[:, 0] % p0, pos[:, 1] % p0, cg : cg + 3]  # [U, 3, f0]
        own = jnp.einsum("uc,ucf->uf", own_vals, taps)
        hp, wp = shared.shape[:2]
        where = jax.nn.one_hot(pos[:, 0] // p0, hp)[:, :, None] * jax.nn.one_hot(pos[:, 1] // p0, wp)[:, None, :]
        x = shared[None] + ids + where[..., None] * own[:, None, None, :] + bias
        x = nn.relu(x)
        extra = None
        if ego is not None:
            crops, scalars = ego
            e = nn.relu(nn.Dense(self.ego_features, kernel_init=orthogonal(), name="ego")(crops.reshape(u, -1)))
            extra = jnp.concatenate([e, scalars], -1)
        x = PatchConvStack(self.features[1:], self.patches[1:], self.hidden, self.activation)(x, extra)
        return nn.Dense(self.num_actions, kernel_init=orthogonal(0.01))(x)


def masked_logits(logits: jax.Array, avail: jax.Array) -> jax.Array:
    """Unavailable actions get a logit so low they are never sampled (and carry no gradient)."""
    return jnp.where(avail, logits, -1e9)

"""Actor and critic networks (paper Fig. 4, 5.3): conv layers -> flatten -> 3 dense layers of 128.

Why patch convolutions: every conv here has stride equal to its kernel ("patchify"), so it is a
reshape plus one matmul. On XLA CPU a general convolution's backward pass inside `lax.scan` keeps
slow layouts (docs/performance.md, Training), and downsampling in the first layer cuts the FLOPs
per sample by the square of the patch size.

Why the first layers are factored: both networks read image channels that are mostly zero or
constant (env/observe.py, agents/features.py): the belief map, a constant plane (fraction of the
episode left; the actor's one-hot ID planes too), and UAV planes that are non-zero in one cell each
(position one-hot, cos and sin of the heading there). A convolution is linear, so its first layer
is the conv of the belief alone, plus each constant plane's kernel summed over the in-grid pixels
of a patch, plus one kernel tap per UAV plane added to that UAV's patch. `first_patch_conv`
computes exactly that from a `Board` (the few numbers the planes are made of), never building the
C-channel image: on the paper preset this cuts the critic's first layer from 176 to 16 inputs per
patch, and the actor's shared part is computed once per environment instead of once per UAV. The
parameters are those of the plain patch conv (same names and shapes), and tests check both
networks against the dense computation on `observe(state)`, `critic_state(state)` and
`global_state(state)`.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from ..env.dynamics import episode_length, valid_area
from ..env.observe import GLOBAL_CHANNELS, obs_channels, uav_plane_values
from .features import critic_channels

ACTIVATIONS = {"tanh": nn.tanh, "relu": nn.relu}


def orthogonal(scale: float = np.sqrt(2)):
    """Orthogonal initialisation that stays safe under `jax.vmap` on XLA:CPU.

    Flax's initializer draws a QR decomposition, which vmapped becomes a batched LAPACK call that
    deadlocks jaxlib 0.10's CPU thread pool (docs/known-issues.md). So a batch of draws is done one
    after another with `lax.map`, each an unbatched QR: the same numbers as unbatched calls.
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


class Board(NamedTuple):
    """What the networks' image channels are made of, for one environment."""

    tpm: jax.Array  # [H, W] the belief, unscaled (the networks see tpm / max(tpm))
    left: jax.Array  # [] fraction of the episode left
    pos: jax.Array  # [U, 2] int cells
    heading: jax.Array  # [U] int 0..7
    area: jax.Array | None = None  # int32 [2]: the valid (rows, cols) of a padded grid; None: the whole grid

    @classmethod
    def of(cls, state, params) -> "Board":
        left = 1.0 - state.t.astype(jnp.float32) / episode_length(params)
        return cls(state.tpm, left, state.pos, state.heading, valid_area(params))


def in_grid(h: int, w: int, p: int, area: jax.Array | None = None) -> jax.Array:
    """[h', w', p*p]: 1 where a patch's pixel lies on the grid (in the valid `area` of a padded
    one), 0 in the padding."""
    if area is None:
        return patchify(pad_to_multiple(jnp.ones((h, w, 1), jnp.float32), p), p)
    inside = (jnp.arange(h)[:, None] < area[0]) & (jnp.arange(w)[None, :] < area[1])
    return patchify(pad_to_multiple(inside[..., None].astype(jnp.float32), p), p)


def patches_of(area: jax.Array, p: int) -> jax.Array:
    """int32 [2]: the patches of side p that hold a cell of the valid `area` [2]: what is left of
    the valid part of a map after a patch conv (ceil(area / p))."""
    return -((-area) // p)


def mask_map(x: jax.Array, area: jax.Array | None) -> jax.Array:
    """x [..., h, w, c] zero outside its first area[0] rows and area[1] columns: a padded grid's
    feature map is what the native grid's map, zero-padded, would be (None: x itself)."""
    if area is None:
        return x
    h, w = x.shape[-3], x.shape[-2]
    inside = (jnp.arange(h)[:, None] < area[0]) & (jnp.arange(w)[None, :] < area[1])
    return x * inside[:, :, None].astype(x.dtype)


def point_taps(kernel: jax.Array, pos: jax.Array, values: jax.Array, channels: np.ndarray) -> jax.Array:
    """[P, f]: what P one-cell images add to the patch they fall in: image i is zero but for values[i]
    [K] on the channels channels[i] [K] at cell pos[i], so it meets one kernel tap (kernel [p, p, C, f])."""
    p, c, f = kernel.shape[0], kernel.shape[2], kernel.shape[3]
    # one-hot contractions, not a gather of kernel taps: a gather's gradient is a scatter-add into
    # the kernel, vmapped over the minibatch, which XLA:CPU runs far slower than these small matmuls
    pixel = jax.nn.one_hot((pos[:, 0] % p) * p + pos[:, 1] % p, p * p)  # [P, p*p]
    select = np.zeros((len(channels), channels.shape[1], c), np.float32)  # [P, K, C] which channel k is
    select[np.arange(len(channels))[:, None], np.arange(channels.shape[1])[None, :], channels] = 1.0
    planes = jnp.einsum("pk,pkc->pc", values, jnp.asarray(select))  # [P, C]: the point's values by channel
    return jnp.einsum("pi,pc,icf->pf", pixel, planes, kernel.reshape(p * p, c, f))


def patch_of(pos: jax.Array, p: int, hp: int, wp: int) -> jax.Array:
    """[P, h', w']: one-hot of the patch each cell pos [P, 2] lies in."""
    return jax.nn.one_hot(pos[:, 0] // p, hp)[:, :, None] * jax.nn.one_hot(pos[:, 1] // p, wp)[:, None, :]


def first_patch_conv(kernel: jax.Array, board: Board, left_channel: int, uav_channels: np.ndarray,
                     active: jax.Array | None = None) -> jax.Array:
    """[h', w', f]: the patch conv (no bias) of the image whose channel 0 is tpm / max(tpm), channel
    `left_channel` the constant `board.left`, UAV u's planes (position, cos, sin) the channels
    uav_channels[u] [3], and every other channel zero. kernel [p, p, C, f]. With `active` [U] bool,
    the planes of the UAVs it masks are left out (they are zero)."""
    p, f = kernel.shape[0], kernel.shape[-1]
    h, w = board.tpm.shape
    belief = patchify(pad_to_multiple(board.tpm[..., None], p), p) @ kernel[:, :, 0].reshape(p * p, f)
    x = belief / jnp.maximum(jnp.max(board.tpm), 1e-30)  # the map's scale, applied after the (linear) conv
    x = x + board.left * (in_grid(h, w, p, board.area) @ kernel[:, :, left_channel].reshape(p * p, f))
    taps = point_taps(kernel, board.pos, uav_plane_values(board.heading), uav_channels)  # [U, f]
    if active is not None:
        taps = taps * active.astype(taps.dtype)[:, None]
    return x + jnp.einsum("uij,uf->ijf", patch_of(board.pos, p, *x.shape[:2]), taps)  # summed over the UAVs


def global_channels(u: int) -> tuple[int, int, np.ndarray]:
    """(channels, left channel, UAV channels [U, 3]) of env.global_state: every UAV on the summed
    planes 1-3, time left last."""
    return GLOBAL_CHANNELS, GLOBAL_CHANNELS - 1, np.tile(np.arange(1, 4), (u, 1))


def per_uav_channels(u: int) -> tuple[int, int, np.ndarray]:
    """(channels, left channel, UAV channels [U, 3]) of features.critic_state: time left is channel
    1, UAV u's planes 2 + 3u .. 4 + 3u."""
    return critic_channels(u), 1, 2 + np.arange(3 * u).reshape(u, 3)


class _DenseParams(nn.Module):
    """The parameters of an nn.Dense (same names, shapes, init), for a layer computed another way."""

    inputs: int
    features: int

    @nn.compact
    def __call__(self):
        return (self.param("kernel", orthogonal(), (self.inputs, self.features)),
                self.param("bias", nn.initializers.zeros, (self.features,)))


def pool_matrix(n_in: int, n_out: int) -> np.ndarray:
    """[n_out, n_in]: adaptive average pooling of one axis, bin i the mean of the cells
    floor(i n_in / n_out) .. ceil((i + 1) n_in / n_out) - 1 (bins overlap or repeat cells where
    n_out does not divide n_in). The identity when n_in == n_out."""
    m = np.zeros((n_out, n_in), np.float32)
    for i in range(n_out):
        lo, hi = (i * n_in) // n_out, -((-(i + 1) * n_in) // n_out)
        m[i, lo:hi] = 1.0 / (hi - lo)
    return m


def pool_matrix_of(n_valid: jax.Array, n_in: int, n_out: int) -> jax.Array:
    """[n_out, n_in]: `pool_matrix(n_valid, n_out)` for a traced n_valid <= n_in, zero on the cells
    n_valid.. (the padding of a padded grid's map)."""
    i, j = jnp.arange(n_out)[:, None], jnp.arange(n_in)[None, :]
    lo, hi = (i * n_valid) // n_out, -((-(i + 1) * n_valid) // n_out)
    return jnp.where((j >= lo) & (j < hi), 1.0 / (hi - lo).astype(jnp.float32), 0.0)


def adaptive_avg_pool(x: jax.Array, size: int) -> jax.Array:
    """[..., h, w, c] -> [..., size, size, c] by `pool_matrix` on both axes (x itself at h = w = size)."""
    h, w = x.shape[-3], x.shape[-2]
    if h == size and w == size:
        return x
    return jnp.einsum("ah,bw,...hwc->...abc", jnp.asarray(pool_matrix(h, size)), jnp.asarray(pool_matrix(w, size)), x)


class PooledDense(nn.Module):
    """A dense layer on the map [..., h, w, c] average-pooled to pool x pool (`adaptive_avg_pool`),
    flattened, and `extra` [..., E] beside it. The pooling is linear: on a map of fewer than
    pool x pool cells it is folded into the kernel instead (the pool matrices times the kernel), so
    the matmul reads h w c inputs, not pool^2 c: the same numbers, less work on small grids.
    With `area` [2] (a padded grid), only the map's first area rows and columns are pooled."""

    pool: int
    features: int

    @nn.compact
    def __call__(self, x, extra=None, area=None):
        (h, w, c), n, f = x.shape[-3:], self.pool, self.features
        e = 0 if extra is None else extra.shape[-1]
        kernel, bias = _DenseParams(n * n * c + e, f, name="Dense_0")()
        k_map = kernel[: n * n * c].reshape(n, n, c, f)
        if area is not None:
            rows, cols = pool_matrix_of(area[0], h, n), pool_matrix_of(area[1], w, n)
        if area is None and h * w >= n * n:
            x = adaptive_avg_pool(x, n)
        elif area is None or h * w < n * n:
            if area is None:
                rows, cols = jnp.asarray(pool_matrix(h, n)), jnp.asarray(pool_matrix(w, n))
            k_map = jnp.einsum("ah,bw,abcf->hwcf", rows, cols, k_map)
        else:
            x = jnp.einsum("ah,bw,...hwc->...abc", rows, cols, x)
        y = x.reshape(*x.shape[:-3], -1) @ k_map.reshape(-1, f) + bias
        return y if extra is None else y + extra @ kernel[n * n * c:]


class PatchConvStack(nn.Module):
    """Patch convs after the first one, then flatten and the dense head trunk. With `pool`, the last
    feature map is average-pooled to pool x pool first (`PooledDense`, the trunk's first layer), so
    the trunk's input does not depend on the grid's size (the fleet networks)."""

    features: Sequence[int]
    patches: Sequence[int]
    hidden: int
    activation: str
    pool: int = 0  # 0: flatten the map as it is

    @nn.compact
    def __call__(self, x, extra=None, area=None):
        # x: [..., h, w, c] after the first layer; extra: [..., E]; area: x's valid part on a padded
        # grid (int32 [2]), each layer's output zero outside it, as the native grid's padding is
        for f, p in zip(self.features, self.patches):
            x = pad_to_multiple(x, p)
            x = nn.relu(nn.Dense(f, kernel_init=orthogonal())(patchify(x, p)))
            if area is not None:
                area = patches_of(area, p)
                x = mask_map(x, area)
        act = ACTIVATIONS[self.activation]
        if self.pool:
            x = act(PooledDense(self.pool, self.hidden)(x, extra, area))
        else:
            x = x.reshape(*x.shape[:-3], -1)
            if extra is not None:  # per-sample features beside the map's (the actor's egocentric view)
                x = jnp.concatenate([x, extra], -1)
        for _ in range(2 if self.pool else 3):  # three dense layers of `hidden` (paper 5.3)
            x = act(nn.Dense(self.hidden, kernel_init=orthogonal())(x))
        return x


class CriticNet(nn.Module):
    """V(global state) from a Board -> []. critic_input "per_uav": the image of features.critic_state
    (UAV planes in ID order); "global": of env.global_state (summed, paper)."""

    features: Sequence[int] = (16, 32)
    patches: Sequence[int] = (4, 2)
    hidden: int = 128
    activation: str = "tanh"
    critic_input: str = "per_uav"

    @nn.compact
    def __call__(self, board: Board):
        p0, f0, u = self.patches[0], self.features[0], board.pos.shape[0]
        c, left, uav = per_uav_channels(u) if self.critic_input == "per_uav" else global_channels(u)
        kernel, bias = _DenseParams(p0 * p0 * c, f0, name="Dense_0")()  # as the plain conv's first Dense
        x = nn.relu(first_patch_conv(kernel.reshape(p0, p0, c, f0), board, left, uav) + bias)
        x = PatchConvStack(self.features[1:], self.patches[1:], self.hidden, self.activation)(x)
        return nn.Dense(1, kernel_init=orthogonal(1.0), name="Dense_1")(x)[..., 0]


class ActorNet(nn.Module):
    """Shared policy: a Board -> logits [U, 3].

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
    def __call__(self, board: Board, ego=None):
        u, p0, f0 = self.num_uavs, self.patches[0], self.features[0]
        h, w = board.tpm.shape
        cg = GLOBAL_CHANNELS
        c_obs = obs_channels(u)  # observe(): global, own (pos, cos, sin), one-hot ID
        kernel = self.param("first_kernel", orthogonal(), (p0 * p0 * c_obs, f0)).reshape(p0, p0, c_obs, f0)
        bias = self.param("first_bias", nn.initializers.zeros, (f0,))

        # the global channels: once per environment
        _, left, uav = global_channels(u)
        shared = first_patch_conv(kernel, board, left, uav)  # [h', w', f0]
        hp, wp = shared.shape[:2]
        # constant ID planes: each patch gets the sum of the ID kernel over its in-grid pixels
        id_kernel = kernel[:, :, cg + 3 :].reshape(p0 * p0, u, f0)
        ids = jnp.einsum("ijk,kuf->uijf", in_grid(h, w, p0), id_kernel)  # [U, h', w', f0]
        # own planes: UAV u's own planes are the channels cg .. cg + 2 of its observation only
        own_channels = np.tile(np.arange(cg, cg + 3), (u, 1))
        own = point_taps(kernel, board.pos, uav_plane_values(board.heading), own_channels)  # [U, f0]
        x = shared[None] + ids + patch_of(board.pos, p0, hp, wp)[..., None] * own[:, None, None, :] + bias
        x = nn.relu(x)
        extra = None
        if ego is not None:
            crops, scalars = ego
            e = nn.relu(nn.Dense(self.ego_features, kernel_init=orthogonal(), name="ego")(crops.reshape(u, -1)))
            extra = jnp.concatenate([e, scalars], -1)
        x = PatchConvStack(self.features[1:], self.patches[1:], self.hidden, self.activation)(x, extra)
        return nn.Dense(self.num_actions, kernel_init=orthogonal(0.01))(x)


# ----------------------------------------------------------------------------- the fleet networks
# Networks that depend on neither the grid's size nor the fleet's (TrainConfig.network "fleet"): the
# map through the patch convs pooled to POOLED x POOLED, every UAV on summed planes, teammates as a
# set; no UAV-ID planes. An `active` mask [U] bool (None: every UAV flies) leaves masked (padding)
# UAVs out of everything an active UAV or the critic reads.

POOLED = 4  # the map features' side after pooling: what the conv stack leaves of a 32x32 grid (4, 2 patches)
FLEET_ACTOR_CHANNELS = GLOBAL_CHANNELS + 3  # observe()'s channels less the one-hot ID planes
TEAM_SCALE = 16.0  # cells: the teammates' offsets are read in units of this
TEAMMATE_FEATURES = 6  # ahead, across, Chebyshev distance (all / TEAM_SCALE), 1 / (1 + distance), relative cos, sin
UAV_FEATURES = 5  # row / (H - 1), col / (W - 1), cos, sin of the heading, 1


def teammate_features(pos: jax.Array, heading: jax.Array) -> jax.Array:
    """[U, U, TEAMMATE_FEATURES]: UAV j as UAV i sees it, in i's heading frame: the offset along and
    across i's heading, the Chebyshev distance, and j's heading relative to i's (cos, sin)."""
    angle = jnp.asarray(np.arange(8) * np.pi / 4, jnp.float32)[heading]  # heading k moves (sin, cos) k pi/4
    s, c = jnp.sin(angle)[:, None], jnp.cos(angle)[:, None]
    d = (pos[None, :, :] - pos[:, None, :]).astype(jnp.float32)  # [i, j, 2] offset of j from i
    ahead = d[..., 0] * s + d[..., 1] * c
    across = d[..., 0] * c - d[..., 1] * s
    dist = jnp.max(jnp.abs(d), -1)
    rel = angle[None, :] - angle[:, None]
    return jnp.stack([ahead / TEAM_SCALE, across / TEAM_SCALE, dist / TEAM_SCALE, 1.0 / (1.0 + dist),
                      jnp.cos(rel), jnp.sin(rel)], -1)


def uav_features(board: Board) -> jax.Array:
    """[U, UAV_FEATURES]: each UAV's cell as fractions of the grid (of its valid area) and its heading."""
    h, w = board.tpm.shape
    if board.area is None:
        last_r, last_c = max(h - 1, 1), max(w - 1, 1)
    else:
        last_r, last_c = (jnp.maximum(board.area[i] - 1, 1).astype(jnp.float32) for i in (0, 1))
    angle = jnp.asarray(np.arange(8) * np.pi / 4, jnp.float32)[board.heading]
    return jnp.stack([board.pos[:, 0].astype(jnp.float32) / last_r,
                      board.pos[:, 1].astype(jnp.float32) / last_c,
                      jnp.cos(angle), jnp.sin(angle), jnp.ones_like(angle)], -1)


def pool_set(x: jax.Array, member: jax.Array) -> jax.Array:
    """[..., N, F] (non-negative, after a ReLU), member [..., N] bool -> [..., 2F]: the members' mean
    and max, zeros where there are none; the others change nothing."""
    m = member.astype(x.dtype)[..., None]
    mean = jnp.sum(x * m, -2) / jnp.maximum(jnp.sum(m, -2), 1.0)
    return jnp.concatenate([mean, jnp.max(x * m, -2)], -1)


class SetEncoder(nn.Module):
    """Two dense ReLU layers on every member of a set, then `pool_set` over the members."""

    features: int

    @nn.compact
    def __call__(self, x, member):
        for _ in range(2):
            x = nn.relu(nn.Dense(self.features, kernel_init=orthogonal())(x))
        return pool_set(x, member)


def all_active(active: jax.Array | None, u: int) -> jax.Array:
    return jnp.ones((u,), bool) if active is None else active.astype(bool)


class FleetActorNet(nn.Module):
    """Shared policy of any fleet on any grid: a Board -> logits [U, 3], one UAV at a time with the
    same weights, so permuting the UAVs permutes the logits.

    UAV u reads: the image of `observe(state)` less its ID planes (belief, the active UAVs' summed
    planes, time left, its own planes) through the patch convs, pooled to POOLED x POOLED; its
    egocentric view `ego` (agents/features.py, as ActorNet reads it); and its active teammates as
    a set (`teammate_features`, encoded and mean/max pooled). Works on one environment.
    """

    features: Sequence[int] = (16, 32)
    patches: Sequence[int] = (4, 2)
    hidden: int = 128
    activation: str = "tanh"
    num_actions: int = 3
    ego_features: int = 64
    team_features: int = 32

    @nn.compact
    def __call__(self, board: Board, ego=None, active=None):
        u, p0, f0 = board.pos.shape[0], self.patches[0], self.features[0]
        cg, c = GLOBAL_CHANNELS, FLEET_ACTOR_CHANNELS
        active = all_active(active, u)
        kernel = self.param("first_kernel", orthogonal(), (p0 * p0 * c, f0)).reshape(p0, p0, c, f0)
        bias = self.param("first_bias", nn.initializers.zeros, (f0,))
        _, left, uav = global_channels(u)
        shared = first_patch_conv(kernel, board, left, uav, active)  # [h', w', f0], once per environment
        hp, wp = shared.shape[:2]
        own = point_taps(kernel, board.pos, uav_plane_values(board.heading), np.tile(np.arange(cg, c), (u, 1)))
        x = nn.relu(shared[None] + patch_of(board.pos, p0, hp, wp)[..., None] * own[:, None, None, :] + bias)
        area = None if board.area is None else patches_of(board.area, p0)
        x = mask_map(x, area)
        others = active[None, :] & ~jnp.eye(u, dtype=bool)  # [i, j]: j is an active teammate of i
        extra = [SetEncoder(self.team_features, name="team")(teammate_features(board.pos, board.heading), others)]
        if ego is not None:
            crops, scalars = ego
            extra += [nn.relu(nn.Dense(self.ego_features, kernel_init=orthogonal(), name="ego")(crops.reshape(u, -1))),
                      scalars]
        x = PatchConvStack(self.features[1:], self.patches[1:], self.hidden, self.activation, pool=POOLED)(
            x, jnp.concatenate(extra, -1), area)
        return nn.Dense(self.num_actions, kernel_init=orthogonal(0.01))(x)


class FleetCriticNet(nn.Module):
    """V of any fleet on any grid: a Board -> []. It reads the image of `global_state(state)` (the
    active UAVs' planes summed, so any order of the UAVs gives the same V) through the patch convs,
    pooled to POOLED x POOLED; with critic_input "per_uav", beside it the active UAVs as a set
    (`uav_features`, encoded and mean/max pooled), which tells apart UAVs that the summed planes
    blur together."""

    features: Sequence[int] = (16, 32)
    patches: Sequence[int] = (4, 2)
    hidden: int = 128
    activation: str = "tanh"
    critic_input: str = "per_uav"
    team_features: int = 32

    @nn.compact
    def __call__(self, board: Board, active=None):
        p0, f0, u = self.patches[0], self.features[0], board.pos.shape[0]
        active = all_active(active, u)
        c, left, uav = global_channels(u)
        kernel, bias = _DenseParams(p0 * p0 * c, f0, name="Dense_0")()
        x = nn.relu(first_patch_conv(kernel.reshape(p0, p0, c, f0), board, left, uav, active) + bias)
        area = None if board.area is None else patches_of(board.area, p0)
        x = mask_map(x, area)
        extra = SetEncoder(self.team_features, name="team")(uav_features(board), active) \
            if self.critic_input == "per_uav" else None
        x = PatchConvStack(self.features[1:], self.patches[1:], self.hidden, self.activation, pool=POOLED)(
            x, extra, area)
        return nn.Dense(1, kernel_init=orthogonal(1.0), name="Dense_1")(x)[..., 0]


def masked_logits(logits: jax.Array, avail: jax.Array) -> jax.Array:
    """Unavailable actions get a logit so low they are never sampled (and carry no gradient)."""
    return jnp.where(avail, logits, -1e9)

"""Data-parallel layout of a trainer's state: a 1-D device mesh over the environment batch.

Every member's environment states (and their running episode totals) are split along their
environment axis over the mesh's "envs" axis; parameters, optimiser states, RNG keys and settings
are replicated. The jitted block is the same program for one device or many: XLA's SPMD
partitioner splits the rollout over the devices and reduces the gradients across them, so N
devices compute what one does, to float rounding (the reduction order differs). One device is the
1-device mesh, the same code path.

With several processes (jax.distributed), `jax.devices()` lists every process's devices and the
mesh spans them all.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

ENV_AXIS = "envs"


def resolve_devices(requested: int | str | None, num_envs: int, per_env_fields: tuple) -> int:
    """The device count of the mesh: `requested` (an int, "all", or None: 1 in one process, every
    device with several processes), checked against what exists and the env batch it splits."""
    available = jax.device_count()
    if requested is None:
        requested = available if jax.process_count() > 1 else 1
    elif requested == "all":
        requested = available
    n = int(requested)
    if not 1 <= n <= available:
        raise ValueError(f"--devices {n}: this machine has {available} JAX device(s) "
                         f"({jax.default_backend()}); give 1..{available}")
    if jax.process_count() > 1 and n != available:
        raise ValueError(f"--devices {n}: with {jax.process_count()} processes the mesh takes every device "
                         f"({available}); give --devices {available} or leave it out")
    if n > 1 and not per_env_fields:
        raise ValueError(f"--devices {n}: this algorithm trains on one device (no environment batch to split)")
    if num_envs % n:
        raise ValueError(f"--devices {n}: num_envs {num_envs} must be a multiple of the device count")
    return n


def make_mesh(num_devices: int) -> Mesh:
    return Mesh(np.asarray(jax.devices()[:num_devices]), (ENV_AXIS,))


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, P())


def state_shardings(mesh: Mesh, tree, per_env_fields: tuple):
    """A NamedSharding for each leaf of `tree` (a trainer state batched over members, or a tuple or
    dict holding one): leaves under a field named in `per_env_fields` split along axis 1 (the
    environments of each member), every other leaf replicated."""
    split, rep = NamedSharding(mesh, P(None, ENV_AXIS)), replicated(mesh)

    def one(path, _leaf):
        names = {getattr(k, "name", None) for k in path}
        return split if names & set(per_env_fields) else rep

    return jax.tree_util.tree_map_with_path(one, tree)


def to_host(tree):
    """numpy copies of the leaves; a leaf spread over other processes' devices must be replicated
    (every process holds all of it) and is read from this process's first shard."""
    def one(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return np.asarray(x.addressable_data(0))
        return np.asarray(x)

    return jax.tree.map(one, tree)

"""Batched simulation, sharded over every available device.

The batch axis (parameter sets, gains or trials) is laid along a 1-D device mesh with
`jax.sharding.NamedSharding`; XLA partitions the vmapped scan, so each device simulates its
slice and nothing is gathered until the caller asks. On one device this is plain `vmap`. With
`jax.distributed.initialize()` called first, `jax.devices()` spans every host and the same
code shards across hosts.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ._simulate import simulate

BATCH = "batch"


def batch_mesh(devices=None) -> Mesh:
    """A 1-D mesh named "batch" over `devices` (all of them by default)."""
    devices = jax.devices() if devices is None else devices
    return Mesh(np.asarray(devices), (BATCH,))


def shard_batch(tree, mesh: Mesh):
    """Place every leaf's leading axis along the mesh (it must divide evenly)."""
    sharding = NamedSharding(mesh, PartitionSpec(BATCH))
    size = mesh.devices.size
    for leaf in jax.tree.leaves(tree):
        if np.shape(leaf)[0] % size:
            raise ValueError(f"batch of {np.shape(leaf)[0]} does not divide over {size} devices")
    return jax.device_put(tree, sharding)


def pad_batch(tree, multiple: int):
    """(tree, n): every leaf's leading axis of n rows padded to a multiple of `multiple` by
    repeating its last row (finite values, so a zero weight on them is an exact zero)."""
    n = int(np.shape(jax.tree.leaves(tree)[0])[0])
    pad = -n % multiple
    if pad:
        tree = jax.tree.map(
            lambda leaf: jnp.concatenate([leaf, jnp.repeat(leaf[-1:], pad, 0)]), tree
        )
    return tree, n


def shard_padded(tree, mesh: Mesh | None = None):
    """(sharded tree, n): `pad_batch` to a multiple of the mesh's devices, then `shard_batch`.
    Rows past n are padding: the caller weighs them zero or slices them off."""
    mesh = batch_mesh() if mesh is None else mesh
    padded, n = pad_batch(tree, mesh.devices.size)
    return shard_batch(padded, mesh), n


def gather(array) -> np.ndarray:
    """A (maybe sharded) array on the host, whole: across hosts (after
    `jax.distributed.initialize()`) through `multihost_utils.process_allgather`."""
    if getattr(array, "is_fully_addressable", True):
        return np.asarray(array)
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(array, tiled=True))


@functools.partial(jax.jit, static_argnames=("substeps", "axes"))
def _vmapped(joint, controller, inputs, substeps, axes):
    run = lambda j, c, i: simulate(j, c, i, substeps=substeps)
    return jax.vmap(run, in_axes=axes)(joint, controller, inputs)


def simulate_batch(
    joint, controller, inputs, *, substeps: int = 10, batched=(True, False, False), mesh=None
):
    """Simulate a batch, sharded over `mesh` (default: all devices).

    Args:
        joint, controller, inputs: as `simulate`; those flagged in `batched` carry a leading
            batch axis on every leaf, the others are shared by the whole batch.
        substeps: plant substeps per controller tick.
        batched: which of (joint, controller, inputs) are batched.
        mesh: the device mesh; `batch_mesh()` by default.

    Returns:
        A `Trajectory` whose leaves have the batch axis first, sharded like the inputs.
    """
    mesh = batch_mesh() if mesh is None else mesh
    args = [
        shard_batch(a, mesh) if b else a
        for a, b in zip((joint, controller, inputs), batched, strict=True)
    ]
    axes = tuple(0 if b else None for b in batched)
    return _vmapped(*args, substeps, axes)

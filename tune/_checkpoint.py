"""Checkpoints of the gain optimiser: its iterate and solver state in one `.npz`, atomically.

`fingerprint(...)` digests everything the optimisation depends on (the start, the plant
samples, the task, the bounds, the static options), so a checkpoint is only ever continued by
the problem that wrote it. `write_checkpoint` goes through `diffsim._files.atomic_open`
(temporary sibling, fsync, rename): a kill at any moment leaves the previous checkpoint or the
new one, never half of one. `read_checkpoint` rebuilds the pytree from a template of the
state (`jax.eval_shape` of the start, or the start itself), checking every leaf's shape and
dtype; an `AnyLength` leaf takes a 1-D array of any length (a record that grows per iteration).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from diffsim import InputError
from diffsim._files import atomic_open, read_npz
from diffsim._fingerprint import fingerprint as fingerprint  # tune._optimise's key


class AnyLength:
    """A template leaf: a 1-D array of `dtype` and any length."""

    def __init__(self, dtype):
        self.dtype, self.shape = np.dtype(dtype), None


def _fits(leaf: np.ndarray, template) -> bool:
    if template.shape is None:  # AnyLength
        return leaf.ndim == 1 and leaf.dtype == template.dtype
    return leaf.shape == template.shape and leaf.dtype == template.dtype


def checkpoint_path(output: str | os.PathLike) -> Path:
    """GAINS.json -> GAINS.tune-checkpoint.npz (beside it)."""
    path = Path(output)
    return path.with_name(path.stem + ".tune-checkpoint.npz")


def write_checkpoint(path: str | os.PathLike, tree: Any, key: str) -> None:
    """The leaves of `tree` (any pytree of arrays) and the problem's `key`, atomically."""
    leaves = {f"leaf_{i}": np.asarray(leaf) for i, leaf in enumerate(jax.tree.leaves(tree))}
    with atomic_open(path, "wb", force=True, immediate=True) as f:
        np.savez(f, fingerprint=np.array(key), **leaves)


def read_checkpoint(path: str | os.PathLike, template: Any, key: str) -> Any:
    """The pytree of `template` (arrays or `jax.ShapeDtypeStruct`s) with the checkpoint's
    values; `InputError` if it is missing, unreadable, or of another problem."""
    path = Path(path)
    if not path.exists():
        raise InputError("resume: no checkpoint to continue", path=path, parameter="resume")
    data = read_npz(path, "checkpoint")
    if str(data.get("fingerprint", "")) != key:
        raise InputError(
            "the checkpoint was written for another tuning problem (model, posterior, task, "
            "bounds or options differ); drop resume to start anew",
            path=path,
            parameter="resume",
        )
    shapes, treedef = jax.tree.flatten(template)
    leaves = []
    for i, shape in enumerate(shapes):
        leaf = data.get(f"leaf_{i}")
        if leaf is None or not _fits(leaf, shape):
            raise InputError(f"not a readable checkpoint (state leaf {i} is wrong)", path=path)
        if leaf.dtype.kind == "f" and np.any(np.isnan(leaf)):  # inf is a solver's "not yet"
            raise InputError(f"not a usable checkpoint (state leaf {i} holds NaN)", path=path)
        leaves.append(jnp.asarray(leaf))
    return jax.tree.unflatten(treedef, leaves)

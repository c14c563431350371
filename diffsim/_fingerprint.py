"""A digest of everything a long computation depends on, kept in its checkpoint.

A checkpoint is continued only by the problem that wrote it: `--resume` with another
recording of the same trial name and length, another model or other options would otherwise
continue a chain (or an optimisation) that belongs to different data, and report it.
"""

from __future__ import annotations

import hashlib
from typing import Any

import jax
import numpy as np


def fingerprint(*trees: Any, structure: bool = True) -> str:
    """A sha256 of every array leaf's dtype, shape and bytes of `trees` (and, by default, of
    their structure, static fields included). `structure=False` digests the array leaves only:
    for pytrees whose static fields hold functions or other values whose text is not stable
    from one process to the next."""
    digest = hashlib.sha256()
    for tree in trees:
        leaves, treedef = jax.tree.flatten(tree)
        if structure:
            digest.update(str(treedef).encode())
        for leaf in leaves:
            if not structure and not isinstance(leaf, np.ndarray | jax.Array | int | float | str):
                continue
            array = np.asarray(leaf)
            digest.update(f"{array.dtype}{array.shape}".encode())
            digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()

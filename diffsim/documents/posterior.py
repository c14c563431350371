"""POSTERIOR: the `.npz` of parameter samples beside a MODEL.json (MODEL.posterior.npz).

Written by `identify`'s MCMC (`write_samples`): `samples` [n, p] and `names` [p] in SI units,
`units`, `log_prob` [n], `thetas` [n, theta], `trace` [steps, walkers, p], `trace_steps`,
`burn_in`; MODEL.json's "mcmc" key names the file (`samples_file`). Read whole by the report
(`read_samples`) and, as [n, p] joint parameters, by tune (`load_posterior`).

Two layouts are read by `load_posterior`:

- `samples` [n, p] with `names` [p] (strings), as `identify`'s MCMC writes (`write_samples`;
  its `noise_std.*` columns are dropped);
- one array [n] per parameter, keyed by the parameter's name (`damping`, `inertia`, ...).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

import diffsim

from .._files import atomic_open
from .model import _NONNEGATIVE, _POSITIVE, PARAMETER_NAMES

# The columns of the noise of each channel ("noise_std.position") that the MCMC samples
# beside the joint parameters.
NOISE_PREFIX = "noise_std."


def load_posterior(path: str | Path) -> tuple[np.ndarray, tuple[str, ...]]:
    """(samples [n, p] float64, names); `InputError` naming the file, parameter and sample."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: np.asarray(data[k]) for k in data.files}
    except FileNotFoundError:
        raise diffsim.InputError("no such file", path=path) from None
    except (OSError, ValueError) as e:
        raise diffsim.InputError(f"not a readable .npz file ({e})", path=path) from None
    if "samples" in arrays:
        samples = arrays["samples"]
        names = tuple(str(n) for n in np.atleast_1d(arrays.get("names", np.array([]))))
        if samples.ndim != 2 or samples.shape[1] != len(names):
            raise diffsim.InputError(
                f"'samples' must be [n, p] with p = len('names') = {len(names)}, got shape "
                f"{samples.shape}",
                path=path,
            )
    else:
        names = tuple(k for k in arrays if k in PARAMETER_NAMES)
        if not names:
            raise diffsim.InputError(
                "holds neither 'samples' + 'names' nor arrays named after parameters", path=path
            )
        lengths = {arrays[n].shape for n in names}
        if len(lengths) != 1 or len(next(iter(lengths))) != 1:
            raise diffsim.InputError(
                f"parameter arrays must be 1-D of one length, got {lengths}", path=path
            )
        samples = np.stack([arrays[n] for n in names], axis=1)
    # identify's MCMC also samples the noise of each channel ("noise_std.position"): not a
    # joint parameter, so not part of the plant the gains must be safe for.
    keep = [j for j, n in enumerate(names) if not n.startswith(NOISE_PREFIX)]
    samples, names = samples[:, keep], tuple(names[j] for j in keep)
    if not names:
        raise diffsim.InputError("holds no joint parameters to be robust over", path=path)
    return _checked(samples, names, path), names


def _checked(samples, names, path) -> np.ndarray:
    if samples.shape[0] < 1:
        raise diffsim.InputError("holds no samples", path=path)
    try:
        samples = samples.astype(np.float64)
    except (TypeError, ValueError):
        raise diffsim.InputError(
            f"samples of dtype {samples.dtype} are not numbers", path=path
        ) from None
    for j, name in enumerate(names):
        if name not in PARAMETER_NAMES:
            raise diffsim.InputError(f"unknown parameter {name!r}", path=path)
        if name == "delay":
            raise diffsim.InputError("parameter 'delay' cannot vary across samples", path=path)
        column = samples[:, j]
        bad = ~np.isfinite(column)
        if name in _POSITIVE:
            bad |= ~(column > 0)
        elif name in _NONNEGATIVE:
            bad |= column < 0
        if bad.any():
            k = int(np.argmax(bad))
            raise diffsim.InputError(
                f"parameter {name!r}, sample {k}: value {column[k]} is not physical", path=path
            )
    return samples


def samples_path(model_path: str | os.PathLike) -> Path:
    """MODEL.json -> MODEL.posterior.npz (beside it)."""
    path = Path(model_path)
    return path.with_name(path.stem + ".posterior.npz")


def write_samples(path: str | os.PathLike, posterior, *, force: bool = False) -> None:
    """The compressed `.npz` of samples, atomically: `samples` [n, p] and `names` [p] (SI
    units), `units`, `log_prob` [n], `thetas` [n, theta] and `trace` [steps, walkers, p].
    `posterior`: an `identify.Posterior` (read by attribute)."""
    with atomic_open(path, "wb", force=force) as f:
        np.savez_compressed(
            f,
            samples=posterior.samples,
            names=np.array(posterior.names),
            units=np.array([posterior.units[n] for n in posterior.names]),
            log_prob=posterior.log_prob,
            thetas=posterior.thetas,
            trace=posterior.trace,
            trace_steps=posterior.trace_steps,
            burn_in=np.array(posterior.chain.burn),
        )


def read_samples(model_path, document: Mapping[str, Any]) -> dict[str, np.ndarray] | None:
    """Every array of the posterior `.npz` named in MODEL.json's "mcmc" key, beside it; None if
    the model names none or the file is absent."""
    name = document.get("mcmc", {}).get("samples_file")
    if not name:
        return None
    path = Path(model_path).with_name(name)
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except (OSError, ValueError) as e:
        raise diffsim.InputError(f"not a readable samples file ({e})", path=path) from None

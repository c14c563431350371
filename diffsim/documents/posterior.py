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
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any

import numpy as np

import diffsim

from .._files import atomic_open, read_npz
from .model import _NONNEGATIVE, _POSITIVE, PARAMETER_NAMES

# The columns of the noise of each channel ("noise_std.position") that the MCMC samples
# beside the joint parameters.
NOISE_PREFIX = "noise_std."

# Tuning simulates every sample each iteration: a posterior beyond this many is thinned by
# its writer (identify keeps a few thousand), not given to the optimiser whole.
MAX_SAMPLES = 100_000


def load_posterior(
    path: str | Path, parameters: Collection[str] | None = None
) -> tuple[np.ndarray, tuple[str, ...]]:
    """(samples [n, p] float64, names); `InputError` naming the file, parameter and sample.

    `parameters`: the model's parameter names; a column naming another (gravity samples for
    a model without gravity) would be silently ignored by the plant, so it is refused."""
    path = Path(path)
    arrays = read_npz(path, ".npz file")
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
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise diffsim.InputError(f"parameter {twice[0]!r} names more than one column", path=path)
    if parameters is not None and (extra := [n for n in names if n not in parameters]):
        raise diffsim.InputError(
            f"parameter {extra[0]!r} is not a parameter of the model "
            f"({', '.join(parameters)}): its samples would be ignored",
            path=path,
        )
    if samples.shape[0] > MAX_SAMPLES:
        raise diffsim.InputError(
            f"holds {samples.shape[0]} samples; tuning takes at most {MAX_SAMPLES} "
            "(thin the chain: every k-th sample)",
            path=path,
        )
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
    name = (document.get("mcmc") or {}).get("samples_file")  # checked: a bare file name
    if not name:
        return None
    path = Path(model_path).with_name(name)
    if not path.exists():
        return None
    arrays = read_npz(path, ".npz file")
    return _checked_samples(arrays, path)


# The arrays the report draws, with their dimensions (n samples, p names, steps, walkers).
_REPORTED = {"samples": 2, "names": 1, "trace": 3, "trace_steps": 1}


def _checked_samples(arrays: dict, path: Path) -> dict:
    """The posterior's arrays if those the report draws are there, of consistent shapes and
    finite; `InputError` naming the file and the array otherwise."""
    for key, ndim in _REPORTED.items():
        if key not in arrays or arrays[key].ndim != ndim:
            raise diffsim.InputError(f"{key!r} is missing or not {ndim}-D", path=path)
    samples, names, trace = arrays["samples"], arrays["names"], arrays["trace"]
    if arrays["names"].dtype.kind != "U" or samples.dtype.kind not in "fiu":
        raise diffsim.InputError("'names' must be strings and 'samples' numbers", path=path)
    if samples.shape[1] != names.size or trace.shape[2] != names.size or samples.shape[0] < 1:
        raise diffsim.InputError(
            f"'samples' {samples.shape} and 'trace' {trace.shape} do not match the "
            f"{names.size} names",
            path=path,
        )
    if trace.shape[0] != arrays["trace_steps"].size:
        raise diffsim.InputError("'trace' and 'trace_steps' differ in length", path=path)
    for key in ("samples", "trace"):
        bad = np.flatnonzero(
            ~np.isfinite(np.asarray(arrays[key], dtype=np.float64)).all(-1).reshape(-1)
        )
        if bad.size:
            raise diffsim.InputError(f"{key!r}, row {bad[0]}: not finite", path=path)
    return arrays

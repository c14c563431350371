"""Parameter samples (a posterior) from an .npz file, validated, as [n, p] and p names.

Two layouts are read:

- `samples` [n, p] with `names` [p] (strings), as `identify`'s MCMC writes (`write_samples`;
  its `noise_std.*` columns are dropped);
- one array [n] per parameter, keyed by the parameter's name (`damping`, `inertia`, ...).
"""

from __future__ import annotations

from collections.abc import Collection
from pathlib import Path

import numpy as np

import diffsim
from diffsim._files import read_npz
from diffsim._model import _NONNEGATIVE, _POSITIVE, PARAMETER_NAMES
from identify._priors import NOISE_PREFIX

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
    arrays = read_npz(path, "posterior samples file")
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

"""The controller rate a gains command works at: `--rate`, else the model file's."""

from __future__ import annotations


def controller_rate(model, rate: float | None, path) -> float:
    """`rate` [Hz] if given, else the model's controller rate; `InputError` if neither is a
    rate diffsim can simulate."""
    from .._errors import InputError
    from .._units import MAX_SAMPLE_RATE, MIN_SAMPLE_RATE

    rate = model.sample_rate if rate is None else rate
    if rate is None or not 0 < rate <= MAX_SAMPLE_RATE:
        raise InputError(
            f"--rate must be a number of Hz > 0 and at most {MAX_SAMPLE_RATE:g} (got {rate})",
            path=path,
        )
    if rate < MIN_SAMPLE_RATE:
        raise InputError(
            f"--rate {rate:g} Hz is below {MIN_SAMPLE_RATE:g} Hz (a period given as a rate?)",
            path=path,
        )
    return rate


def check_seed(seed: int) -> None:
    """--seed seeds numpy and emcee, which take 0 to 2^32 - 1: refused before any work, not
    after the fit."""
    from .._errors import InputError

    if not 0 <= seed < 2**32:
        raise InputError(f"--seed {seed} must be a whole number from 0 to 2^32 - 1")

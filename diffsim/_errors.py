"""User-facing failures.

A user mistake (a bad file, a missing channel, a non-physical value) is an `InputError`: the CLI
prints its message on one line and exits with code 2, never a traceback.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input from the user: the message names the file, the channel and the sample."""

    def __init__(self, message: str, *, path: str | None = None):
        self.path = None if path is None else str(path)
        super().__init__(f"{path}: {message}" if path is not None else message)


def found(value, limit: int = 60) -> str:
    """A short repr of a bad value for an error line (a 1 MB list is not repeated back)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 4] + " ..."


class SimulationError(RuntimeError):
    """A simulation diverged (NaN or inf); the message gives the time and the parameters."""

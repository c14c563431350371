"""User-facing failures.

A user mistake (a bad file, a missing channel, a non-physical value) is an `InputError`: the CLI
prints its message on one line and exits with code 2, never a traceback.

The library speaks in its own terms: an error about a setting names the *parameter*
(`InputError("window '3:1': START must be before END", parameter="window")`), never a
command-line flag, which the library cannot know. The CLI maps parameters to flags in one place
(`diffsim/_cli/__init__.py`) and prints the message through `render`, which writes the flag
where the message names the parameter, or adds "(see --flag)" where it does not.
"""

from __future__ import annotations

import re
from collections.abc import Mapping


class _NamesParameters(Exception):
    """An error whose message may name the parameters it is about (`parameter=`)."""

    def __init__(self, message: str, *, path=None, parameter: str | tuple[str, ...] = ()):
        self.message = message
        self.path = None if path is None else str(path)
        self.parameters = (parameter,) if isinstance(parameter, str) else tuple(parameter)
        super().__init__(self._join(message))

    def _join(self, message: str) -> str:
        return f"{self.path}: {message}" if self.path is not None else message

    def render(self, flags: Mapping[str, str]) -> str:
        """The message with each parameter that `flags` knows shown as its flag: its first
        mention (a whole word) becomes the flag; a parameter not mentioned adds "(see FLAG)"."""
        message, unnamed = self.message, []
        for name in self.parameters:
            flag = flags.get(name)
            if flag is None or flag in message:
                continue
            word = re.search(rf"(?<![\w-]){re.escape(name)}(?!\w)", message)
            if word:
                message = message[: word.start()] + flag + message[word.end() :]
            else:
                unnamed.append(flag)
        if unnamed:
            message += f" (see {', '.join(unnamed)})"
        return self._join(message)


def found(value, limit: int = 60) -> str:
    """A short repr of a bad value for an error line (a 1 MB list is not repeated back)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 4] + " ..."


class InputError(_NamesParameters, ValueError):
    """Bad input from the user: the message names the file, the channel and the sample, and
    `parameter` the setting (a keyword of the library's functions) it is about, if any."""


class SimulationError(_NamesParameters, RuntimeError):
    """A simulation diverged (NaN or inf); the message gives the time and the parameters."""

"""Command-line strings into the typed values the library takes.

Only the syntax is checked here (a number where one is needed, a name given twice); whether a
value can be used is the library's to say (`identify._parameters.check_physical`,
`identify._data.check_window`, `identify.SamplerOptions`), so a Python caller meets the same
checks. Errors name the parameter the string is for (`InputError(parameter=...)`), which the
CLI shows as its flag (`diffsim._cli.main`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from .._errors import InputError


def parse_assignments(items: Iterable[str] | None, parameter: str) -> dict[str, float]:
    """`NAME=VALUE` strings (from a repeatable option) into {name: value}."""
    out: dict[str, float] = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        name = name.strip()
        try:
            if not sep:
                raise ValueError
            number = float(value)
        except ValueError:
            raise InputError(
                f"{parameter} {item!r} is not NAME=VALUE with a number", parameter=parameter
            ) from None
        if not math.isfinite(number):
            raise InputError(f"{parameter} {item!r}: the value is not finite", parameter=parameter)
        if name in out:
            raise InputError(
                f"{parameter} {name} is given twice ({out[name]:g} and {number:g})",
                parameter=parameter,
            )
        out[name] = number
    return out


def parse_bounds(
    items: Iterable[str] | None, parameter: str = "bounds"
) -> dict[str, tuple[float, float]]:
    """`NAME=LO:HI` strings into {name: (lo, hi)}."""
    out: dict[str, tuple[float, float]] = {}
    for item in items or ():
        name, sep, rest = item.partition("=")
        name = name.strip()
        lo, colon, hi = rest.partition(":")
        try:
            if not (sep and colon):
                raise ValueError
            pair = (float(lo), float(hi))
        except ValueError:
            raise InputError(
                f"{parameter} {item!r} is not NAME=LO:HI with numbers", parameter=parameter
            ) from None
        if name in out:
            raise InputError(f"{parameter} {name} is given twice", parameter=parameter)
        out[name] = pair
    return out


def parse_window(
    text: str | None, parameter: str = "window"
) -> tuple[float | None, float | None] | None:
    """`START:END` [s], either side optional (`0.72:`, `:10`), into (start, end)."""
    if text is None:
        return None
    head, colon, tail = text.partition(":")
    try:
        if not colon:
            raise ValueError
        start = float(head) if head.strip() else None
        end = float(tail) if tail.strip() else None
    except ValueError:
        raise InputError(
            f"{parameter} {text!r} is not START:END in seconds (e.g. 0.72:)", parameter=parameter
        ) from None
    return start, end


def parse_steps(text: str, parameter: str = "steps") -> int | str:
    """A whole number of steps, or "auto"."""
    word = str(text).strip().lower()
    if word == "auto":
        return "auto"
    try:
        return int(word)
    except ValueError:
        raise InputError(
            f"{parameter} {text!r} is not a whole number or 'auto'", parameter=parameter
        ) from None

"""A tiny schema language for the documents diffsim reads, checked before anything uses them.

A schema is a tree of specs: `Number`, `String`, `Boolean`, `ListOf(spec)`, `MapOf(spec)`
(an object with any keys), `Obj({key: spec})` (known keys; others are kept but unchecked),
`Maybe(spec)` (null or absent allowed) and `ANY`. `check(document, schema, path=...)` raises
an `InputError` naming the file, the field path (`mcmc.samples_file`, `trials[2].metrics`) and
what was found, so a mutated file is one line, never a KeyError or a TypeError deep in a
report. Small on purpose: a few types cover every document, and the message is ours.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from .._errors import InputError, found


class Spec:
    """A spec: `problem(value)` is None if `value` fits, else what was expected."""

    def problem(self, value: Any, where: str, path) -> str | None:
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class Number(Spec):
    """A JSON number (not a bool), finite, in [low, high]; `integer`: a whole number."""

    low: float = -math.inf
    high: float = math.inf
    integer: bool = False

    def problem(self, value, where, path):
        if isinstance(value, bool) or not isinstance(value, int | float):
            return "a number"
        if not math.isfinite(value):
            return "a finite number"
        if self.integer and value != int(value):
            return "a whole number"
        if not self.low <= value <= self.high:
            return f"a number from {self.low:g} to {self.high:g}"
        return None


@dataclasses.dataclass(frozen=True)
class String(Spec):
    """A string; `file_name`: a bare file name (no directory part, not '..')."""

    file_name: bool = False

    def problem(self, value, where, path):
        if not isinstance(value, str):
            return "a string"
        if self.file_name and (not value or "/" in value or "\\" in value or value in (".", "..")):
            return "a file name beside this file (no directory)"
        return None


@dataclasses.dataclass(frozen=True)
class Boolean(Spec):
    def problem(self, value, where, path):
        return None if isinstance(value, bool) else "true or false"


@dataclasses.dataclass(frozen=True)
class Anything(Spec):
    def problem(self, value, where, path):
        return None


ANY = Anything()


@dataclasses.dataclass(frozen=True)
class Maybe(Spec):
    """`spec`, or null."""

    spec: Spec

    def problem(self, value, where, path):
        return None if value is None else self.spec.problem(value, where, path)


@dataclasses.dataclass(frozen=True)
class ListOf(Spec):
    item: Spec

    def problem(self, value, where, path):
        if not isinstance(value, list):
            return "a list"
        for k, item in enumerate(value):
            check(item, self.item, path=path, where=f"{where}[{k}]")
        return None


@dataclasses.dataclass(frozen=True)
class MapOf(Spec):
    """An object whose values all fit `value` (its keys are names: trials, parameters)."""

    value: Spec

    def problem(self, value, where, path):
        if not isinstance(value, Mapping):
            return "an object"
        for key, item in value.items():
            check(item, self.value, path=path, where=f"{where}.{key}" if where else str(key))
        return None


@dataclasses.dataclass(frozen=True)
class Obj(Spec):
    """An object with `fields` (absent ones allowed unless in `required`); other keys pass."""

    fields: Mapping[str, Spec]
    required: tuple[str, ...] = ()

    def problem(self, value, where, path):
        if not isinstance(value, Mapping):
            return "an object"
        for key in self.required:
            if key not in value:
                raise InputError(f"{_join(where, key)}: missing", path=path)
        for key, spec in self.fields.items():
            if key in value:
                check(value[key], spec, path=path, where=_join(where, key))
        return None


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def check(value: Any, spec: Spec, *, path=None, where: str = "") -> Any:
    """`value` if it fits `spec`; else `InputError` naming the file, the field and what was
    found."""
    expected = spec.problem(value, where, path)
    if expected is not None:
        raise InputError(
            f"{where or 'the document'}: expected {expected}, found {found(value)}", path=path
        )
    return value


@dataclasses.dataclass(frozen=True)
class Columns(Spec):
    """An object holding `keys`: lists of numbers of one length (a plotted trace), and
    `others`: any further fields."""

    keys: tuple[str, ...]
    others: Mapping[str, Spec] = dataclasses.field(default_factory=dict)

    def problem(self, value, where, path):
        Obj({k: ListOf(Number()) for k in self.keys} | dict(self.others), self.keys).problem(
            value, where, path
        )
        lengths = {k: len(value[k]) for k in self.keys}
        if len(set(lengths.values())) > 1:
            return f"lists of one length ({', '.join(self.keys)}), got lengths {lengths}"
        return None

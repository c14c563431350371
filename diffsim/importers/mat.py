"""MATLAB files (v4 to v7.2, as `scipy.io.loadmat` reads them), each variable a vector, read
in an isolated child process."""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from .sources import finite_scale, parse_source


class MatSource:
    """A MATLAB file (v4 to v7.2, as `scipy.io.loadmat` reads): each variable a vector."""

    def __init__(self, path: Path):
        self.path = path
        self.variables = _load_mat(path)
        if not self.variables:
            raise InputError("no variables in the MAT file", path=path)

    def describe(self, source: str) -> str:
        return f"variable {source!r}"

    def locate(self, k: int) -> str:
        return f"sample {k}"

    def column(self, source: str) -> np.ndarray:
        """The variable (a vector; a struct's field `log.q`; a column `data[1]` of a 2-D
        variable) as float64 [samples]; `InputError` if absent, not numeric, not finite."""
        where = parse_source(source)
        if where.name not in self.variables:
            raise InputError(
                f"no variable {where.name!r} (variables: {', '.join(sorted(self.variables))})",
                path=self.path,
            )
        value = self.variables[where.name]
        for depth, field in enumerate(where.fields):
            value = _mat_field(value, field, ".".join((where.name, *where.fields[:depth])), self)
        value = np.asarray(value)
        base = source if where.key is None else source[: source.rindex("[")]
        if value.dtype.kind not in "biuf":
            raise InputError(
                f"variable {base!r} is {value.dtype}, not a numeric vector", path=self.path
            )
        if where.key is not None:
            value = _mat_column(value, where, base, self)
        if value.squeeze().ndim > 1:
            columns = f"{base}[0] .. {base}[{value.shape[1] - 1}]"
            raise InputError(
                f"variable {base!r} has shape {value.shape}, not a numeric vector: pick a "
                f"column, {columns}",
                path=self.path,
            )
        out = value.astype(np.float64).reshape(-1)
        bad = np.flatnonzero(~np.isfinite(out))
        if bad.size:
            k = int(bad[0])
            raise InputError(
                f"variable {source!r}, {self.locate(k)}: {out[k]} is not finite", path=self.path
            )
        return out

    def scale(self, text: str, role: str) -> float:
        try:
            return finite_scale(float(text), text, role, self.path)
        except ValueError:
            pass
        constants = self.constants()
        if text not in constants:
            raise InputError(
                f"{role}: scale {text!r} is neither a number nor a scalar variable "
                f"(scalars: {', '.join(sorted(constants)) or 'none'})",
                path=self.path,
            )
        return finite_scale(constants[text], text, role, self.path)

    def constants(self) -> dict[str, float]:
        """Every numeric variable holding one value (gains, drive constants) [their units]."""
        return {
            k: float(np.asarray(v).reshape(-1)[0])
            for k, v in self.variables.items()
            if np.asarray(v).dtype.kind in "biuf" and np.asarray(v).size == 1
        }

    def extra_metadata(self) -> dict[str, Any]:
        return {"constants": self.constants()}


# scipy raises ValueError, TypeError, NotImplementedError (v7.3), MatReadError, ... for a file
# that is not a MAT file it can read; to the user they are all "cannot read".
_LOADMAT = """
import pickle, sys
import scipy.io
try:
    variables = scipy.io.loadmat(sys.argv[1])
except Exception as e:
    sys.stderr.write("\\n" + (str(e) or type(e).__name__).replace("\\n", " "))
    sys.exit(1)
out = {k: v for k, v in variables.items() if not k.startswith("__")}
sys.stdout.buffer.write(pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL))
"""


def _load_mat(path: Path) -> dict[str, Any]:
    """The variables of a MAT file, read by `scipy.io.loadmat` in a child process.

    scipy's MAT v5 reader is C code that some corrupt headers crash (a segmentation fault on a
    flipped type or complex flag, found by tests/test_reader_properties.py); in a child the
    crash is an `InputError`, not the end of diffsim. Costs a few tenths of a second.

    The child runs isolated (`-I`: no current directory, script directory, user site or
    PYTHON* variables on its path) from the interpreter's own directory: a `pickle.py` or
    `scipy/` planted beside the data or in the working directory is never imported.
    """
    child = subprocess.run(
        [sys.executable, "-I", "-c", _LOADMAT, os.path.abspath(path)],
        capture_output=True,
        check=False,
        cwd=os.path.dirname(os.path.abspath(sys.executable)),
    )
    if child.returncode < 0:
        name = signal.Signals(-child.returncode).name
        raise InputError(
            f"not a MAT file scipy can read: its reader crashed ({name}): a corrupt file?",
            path=path,
        )
    if child.returncode != 0:
        lines = child.stderr.decode(errors="replace").strip().splitlines() or ["no reason"]
        raise InputError(f"not a MAT file scipy can read: {lines[-1]}", path=path)
    return pickle.loads(child.stdout)  # our own child's pickle of scipy's arrays


def _mat_field(value, field: str, parent: str, source: MatSource):
    """Field `field` of the MAT struct `value` (scipy's 1 x 1 structured array)."""
    value = np.asarray(value)
    names = value.dtype.names or ()
    if field not in names:
        have = f"fields: {', '.join(names)}" if names else f"a {value.dtype} array, not a struct"
        raise InputError(f"{parent!r} has no field {field!r} ({have})", path=source.path)
    inner = value[field].reshape(-1)
    return inner[0] if inner.dtype == object and inner.size == 1 else value[field]


def _mat_column(value: np.ndarray, where, base: str, source: MatSource) -> np.ndarray:
    """Column `where.key` (0-based) of a samples x columns variable."""
    if where.index is None:
        raise InputError(
            f"{where.text!r}: [{where.key}] is not a column index (0-based number)",
            path=source.path,
        )
    if value.ndim != 2:
        raise InputError(
            f"{where.text!r}: {base!r} has shape {value.shape}, not samples x columns",
            path=source.path,
        )
    if where.index >= value.shape[1]:
        raise InputError(
            f"{where.text!r}: column {where.index} is out of range: {base!r} is "
            f"{value.shape[0]} x {value.shape[1]} (columns 0 to {value.shape[1] - 1})",
            path=source.path,
        )
    return value[:, where.index]

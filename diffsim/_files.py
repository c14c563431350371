"""Atomic output files: written to a temporary sibling, then renamed into place.

A crash or a kill mid-write leaves either the old file or none, never half of a new one; an
existing output is replaced only when the caller says `force`.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from ._errors import InputError


def check_writable(path: str | os.PathLike, *, force: bool) -> Path:
    """Refuse, before any work is done, to overwrite `path` unless `force`."""
    path = Path(path)
    if path.exists() and not force:
        raise InputError("exists; pass --force to replace it", path=path)
    if not path.parent.exists():
        raise InputError(f"directory {path.parent} does not exist", path=path)
    return path


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", *, force: bool = False) -> Iterator[IO]:
    """Open a temporary file beside `path`; rename it onto `path` only if the block succeeds."""
    path = check_writable(path, force=force)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        # mkstemp makes the file 0600; give it the mode an ordinary open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_json(path: str | os.PathLike, document: Any, *, force: bool = False) -> None:
    """Write `document` as indented JSON, atomically."""
    with atomic_open(path, "w", force=force) as f:
        json.dump(document, f, indent=2, allow_nan=False)
        f.write("\n")

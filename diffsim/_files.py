"""Atomic output files: written to a temporary sibling, then renamed into place.

A crash or a kill mid-write leaves either the old file or none, never half of a new one; an
existing output is replaced only when the caller says `force`.
"""

from __future__ import annotations

import contextlib
import errno
import glob
import json
import math
import os
import tempfile
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

from ._errors import InputError

# A temporary sibling untouched this long belongs to a writer that was killed (SIGKILL leaves no
# chance to unlink it), not to one still writing: checkpoints are rewritten every few seconds.
_STALE_S = 60.0

# OS errors that mean "this output cannot be written here": said in one line, not a traceback.
_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG, errno.EACCES, errno.EPERM}


def check_writable(path: str | os.PathLike, *, force: bool) -> Path:
    """Refuse, before any work is done, to overwrite `path` unless `force`."""
    path = Path(path)
    if path.is_dir():
        raise InputError("is a directory; give a file name", path=path)
    if path.exists() and not force:
        raise InputError("exists; pass force to replace it", path=path, parameter="force")
    if not path.parent.exists():
        raise InputError(f"directory {path.parent} does not exist", path=path)
    if not path.parent.is_dir():
        raise InputError(f"{path.parent} is not a directory", path=path)
    if not os.access(path.parent, os.W_OK | os.X_OK):
        raise InputError(f"directory {path.parent} is not writable", path=path)
    return path


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", *, force: bool = False) -> Iterator[IO]:
    """Open a temporary file beside `path`; rename it onto `path` only if the block succeeds."""
    path = check_writable(path, force=force)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as e:  # a read-only file system, a full disk, a directory root cannot write
        raise InputError(f"cannot write in {path.parent}: {e.strerror}", path=path) from None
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
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(e, OSError) and e.errno in _WRITE_ERRNOS:
            raise InputError(f"cannot write: {e.strerror}", path=path) from None
        raise
    _remove_stale_temporaries(path)


def _remove_stale_temporaries(path: Path) -> None:
    """Remove what killed writers of `path` left behind, once a write of it has succeeded."""
    now = time.time()
    for leftover in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
        with contextlib.suppress(OSError):  # another process may be removing it too
            if now - leftover.stat().st_mtime > _STALE_S:
                leftover.unlink()


def jsonable(value: Any) -> Any:
    """Plain JSON types (numpy scalars unwrapped); non-finite floats become None (JSON has
    neither NaN nor inf)."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    return value


def write_json(path: str | os.PathLike, document: Any, *, force: bool = False) -> None:
    """Write `document` as indented JSON, atomically."""
    with atomic_open(path, "w", force=force) as f:
        json.dump(document, f, indent=2, allow_nan=False)
        f.write("\n")


def read_json(path: str | os.PathLike, what: str) -> dict:
    """Read a JSON object from `path`; `InputError` naming the file if it cannot be read, is
    not JSON, or holds something other than an object (`what` names the file's kind)."""
    path = Path(path)
    try:
        document = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError("no such file", path=path) from None
    except OSError as e:  # a directory, no permission
        raise InputError(f"cannot read: {e.strerror}", path=path) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"not valid JSON ({e})", path=path) from None
    if not isinstance(document, dict):
        raise InputError(f"a {what} file must hold a JSON object", path=path)
    return document

"""Atomic output files: written to a temporary sibling, then renamed into place.

A crash or a kill mid-write leaves either the old file or none, never half of a new one; an
existing output is replaced only when the caller says `force`.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import glob
import json
import math
import os
import stat
import tempfile
import time
import warnings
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


class OutputLinkWarning(UserWarning):
    """An output path is a symbolic link: the file it points to is what gets replaced."""


def check_writable(path: str | os.PathLike, *, force: bool) -> Path:
    """Refuse, before any work is done, to overwrite `path` unless `force`; return the path
    that will be written: `path`, or the regular file a symbolic link `path` points to.

    Only regular files are ever replaced: an output onto a device (`/dev/null`), a FIFO, a
    socket or a directory is refused with or without `force`, since renaming a new file onto
    it would replace the node itself; a link is followed, and refused unless it leads to a
    regular file or to nothing in an existing directory.
    """
    given = path = Path(path)
    if path.is_symlink():
        path = Path(os.path.realpath(path))
        if path.exists() and not stat.S_ISREG(path.stat().st_mode):
            raise InputError(
                f"is a symbolic link to {path}, {_kind(path)}; give a regular file", path=given
            )
    if path.is_dir():
        raise InputError("is a directory; give a file name", path=given)
    if path.exists() and not stat.S_ISREG(path.stat().st_mode):
        raise InputError(f"is {_kind(path)}, not a regular file; give a file name", path=given)
    if path.exists() and not force:
        raise InputError("exists; pass force to replace it", path=given, parameter="force")
    if not path.parent.exists():
        raise InputError(f"directory {path.parent} does not exist", path=given)
    if not path.parent.is_dir():
        raise InputError(f"{path.parent} is not a directory", path=given)
    if not os.access(path.parent, os.W_OK | os.X_OK):
        raise InputError(f"directory {path.parent} is not writable", path=given)
    if path != given:
        warnings.warn(
            f"{given} is a symbolic link: writing the file it points to, {path}",
            OutputLinkWarning,
            stacklevel=2,
        )
    return path


def _kind(path: Path) -> str:
    mode = path.stat().st_mode
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


# The temporaries of the output set being written (`output_set`), or None outside one.
_PENDING: contextvars.ContextVar[list[tuple[str, Path]] | None] = contextvars.ContextVar(
    "diffsim_output_set", default=None
)


@contextlib.contextmanager
def output_set() -> Iterator[None]:
    """The outputs of one run as one transaction: every `atomic_open` in the block (but an
    `immediate` one, a checkpoint) writes its temporary, and only when the whole block has
    succeeded are they renamed into place, in the order they were opened. The last one (the
    MODEL.json or GAINS.json that names the others) is the commit mark: a kill between the
    renames leaves the earlier files without it, a set `--resume` knows to complete."""
    pending: list[tuple[str, Path]] = []
    token = _PENDING.set(pending)
    try:
        yield
    except BaseException:
        for tmp, _ in pending:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        raise
    finally:
        _PENDING.reset(token)
    for tmp, path in pending:
        os.replace(tmp, path)
    for _, path in pending:
        _remove_stale_temporaries(path)


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike, mode: str = "w", *, force: bool = False, immediate: bool = False
) -> Iterator[IO]:
    """Open a temporary file beside `path`; rename it onto `path` only if the block succeeds
    (inside an `output_set`, when the set succeeds, unless `immediate`)."""
    with warnings.catch_warnings():  # said once, by the check before any work
        warnings.simplefilter("ignore", OutputLinkWarning)
        path = check_writable(path, force=force)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as e:  # a read-only file system, a full disk, a directory root cannot write
        raise InputError(f"cannot write in {path.parent}: {e.strerror}", path=path) from None
    pending = None if immediate else _PENDING.get()
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        # mkstemp makes the file 0600; give it the mode an ordinary open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        if pending is not None:
            pending.append((tmp, path))
            return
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


def jsonable(value: Any, *, strict: bool = False) -> Any:
    """Plain JSON types (numpy scalars unwrapped). Non-finite floats become None (JSON has
    neither NaN nor inf), unless `strict`: then they stay floats, for `write_json` to refuse
    naming the field, so that a number gone wrong is never written as a silent null."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v, strict=strict) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v, strict=strict) for v in value]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value) if strict or math.isfinite(value) else None
    return value


OUT_OF_RANGE = (
    "an input is out of the range this computes in (a value near 1e300 or 1e-300, an extreme rate?)"
)


def check_finite(document: Any, what: str, *, path=None, hint: str = "", where: str = "") -> None:
    """`InputError` naming the first field of `document` (dicts, lists, numbers) that is NaN
    or infinite: every number diffsim writes or prints is finite, or the command says why it
    is not. `what` says what was being done ("cannot write", "--controller"); `hint` why."""
    if isinstance(document, Mapping):
        for key, value in document.items():
            field = f"{where}.{key}" if where else str(key)
            check_finite(value, what, path=path, hint=hint, where=field)
    elif isinstance(document, list | tuple):
        for k, value in enumerate(document):
            check_finite(value, what, path=path, hint=hint, where=f"{where}[{k}]")
    elif isinstance(document, float | np.floating) and not math.isfinite(document):
        raise InputError(
            f"{what}: {where or 'the value'} is {document}, not a finite number"
            + (f"; {hint}" if hint else ""),
            path=path,
        )


def write_json(path: str | os.PathLike, document: Any, *, force: bool = False) -> None:
    """Write `document` as indented JSON, atomically; `InputError` naming the field if a
    number in it is not finite (JSON has no NaN; null would hide it)."""
    check_finite(document, "cannot write", path=path, hint=OUT_OF_RANGE)
    with atomic_open(path, "w", force=force) as f:
        json.dump(document, f, indent=2, allow_nan=False)
        f.write("\n")


def parse_json(text: str | bytes) -> Any:
    """`json.loads`, hardened for documents from anywhere: an integer literal of more digits
    than a float carries is read as that float (inf past 1e308, which the schemas then name),
    not a 400-digit int that overflows later; nesting deeper than any document of ours is a
    ValueError, not a RecursionError. Raises ValueError (json.JSONDecodeError included)."""
    try:
        return json.loads(text, parse_int=_parse_int)
    except RecursionError:
        raise ValueError("nested too deeply (deeper than Python's recursion limit)") from None


def _parse_int(digits: str) -> int | float:
    return int(digits) if len(digits.lstrip("-")) <= 18 else float(digits)


def read_json(path: str | os.PathLike, what: str) -> dict:
    """Read a JSON object from `path`; `InputError` naming the file if it cannot be read, is
    not JSON, or holds something other than an object (`what` names the file's kind)."""
    path = Path(path)
    try:
        document = parse_json(path.read_text())
    except FileNotFoundError:
        raise InputError("no such file", path=path) from None
    except OSError as e:  # a directory, no permission
        raise InputError(f"cannot read: {e.strerror}", path=path) from None
    except (ValueError, UnicodeDecodeError) as e:
        raise InputError(f"not valid JSON ({e})", path=path) from None
    if not isinstance(document, dict):
        raise InputError(f"a {what} file must hold a JSON object", path=path)
    return document


# What one .npz member may decompress to: far above any posterior or checkpoint of ours (a
# 1 M-step chain of 64 walkers in 10 dimensions is 5 GB, past any sensible run), far below
# what a zip bomb asks for. Checked from the zip directory before anything is inflated.
MAX_NPZ_BYTES = 2 * 1024**3


def read_npz(path: str | os.PathLike, what: str, *, max_bytes: int = MAX_NPZ_BYTES) -> dict:
    """The arrays of an `.npz` file, name -> array; `InputError` naming the file if it is
    missing, not an .npz, holds a pickle (object arrays are never unpickled: a pickle runs
    code) or would inflate past `max_bytes` (`what` names the file's kind)."""
    import zipfile

    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            total = sum(info.file_size for info in archive.infolist())
    except FileNotFoundError:
        raise InputError("no such file", path=path) from None
    except (OSError, zipfile.BadZipFile, zipfile.LargeZipFile) as e:
        raise InputError(f"not a readable {what} ({e})", path=path) from None
    if total > max_bytes:
        raise InputError(
            f"would inflate to {total / 1e9:.3g} GB, more than the {max_bytes / 1e9:.3g} GB "
            f"a {what} may hold (a zip bomb?)",
            path=path,
        )
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise InputError("no such file", path=path) from None
    except IsADirectoryError:
        raise InputError("is a directory; give an .npz file", path=path) from None
    except ValueError as e:
        if "pickle" in str(e):
            raise InputError(
                f"not a {what}: it holds Python objects (a pickle), which are never loaded",
                path=path,
            ) from None
        raise InputError(f"not a readable {what} ({e})", path=path) from None
    except (OSError, EOFError, KeyError, zipfile.BadZipFile, zipfile.LargeZipFile) as e:
        raise InputError(f"not a readable {what} ({e})", path=path) from None

"""`mjx`, imported without MJX's notices that its optional Warp backend is absent.

`mujoco.mjx` prints "Failed to import warp: No module named 'warp'" (and the same for
`mujoco_warp`) on stdout at import when the optional NVIDIA Warp backend is not installed.
diffsim never uses that backend, so exactly those notices are dropped; anything else the
import prints (Warp installed but failing, say) is news, passed on as a warning (the library
prints nothing: the CLI shows a warning as one `diffsim CMD: warning:` line on stderr, away from
the tables and data the commands write on stdout).
"""

from __future__ import annotations

import contextlib
import io
import re
import warnings

# Warp (or mujoco_warp, which needs it) not installed: the one case that is no news.
_ABSENT = re.compile(
    r"Failed to import (?:mujoco_)?warp: No module named '(?:mujoco_)?warp(?:\.\S*)?'"
)


def news(printed: str) -> list[str]:
    """The lines of what the import printed that are not the absent-Warp notices."""
    return [line for line in printed.splitlines() if not _ABSENT.fullmatch(line.strip())]


def warn_news(printed: str) -> None:
    """A warning for each line of `news(printed)`."""
    for line in news(printed):
        warnings.warn(f"mujoco.mjx at import: {line}", UserWarning, stacklevel=2)


def _quiet_import():
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        from mujoco import mjx
    warn_news(printed.getvalue())
    return mjx


mjx = _quiet_import()

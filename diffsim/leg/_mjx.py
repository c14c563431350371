"""`mjx`, imported without MJX's notices that its optional Warp backend is absent.

`mujoco.mjx` prints "Failed to import warp: No module named 'warp'" (and the same for
`mujoco_warp`) on stdout at import when the optional NVIDIA Warp backend is not installed.
diffsim never uses that backend, so exactly those notices are dropped; anything else the
import prints (Warp installed but failing, say) goes on to stderr, since stdout is where the
commands write their tables and data.
"""

from __future__ import annotations

import contextlib
import io
import re
import sys

# Warp (or mujoco_warp, which needs it) not installed: the one case that is no news.
_ABSENT = re.compile(
    r"Failed to import (?:mujoco_)?warp: No module named '(?:mujoco_)?warp(?:\.\S*)?'"
)


def news(printed: str) -> list[str]:
    """The lines of what the import printed that are not the absent-Warp notices."""
    return [line for line in printed.splitlines() if not _ABSENT.fullmatch(line.strip())]


def _quiet_import():
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        from mujoco import mjx
    for line in news(printed.getvalue()):
        print(line, file=sys.stderr)
    return mjx


mjx = _quiet_import()

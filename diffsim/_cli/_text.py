"""User-controlled text (trial names, metadata, file names, messages) made safe to print.

A recording's trial name or a file name can hold terminal escape sequences (ESC [ ... that
move the cursor, retitle the window, or hide what follows) and rich markup (`[/]` closes a
tag that was never opened: a MarkupError). Everything the CLI prints that came from a user's
file or argument goes through `printable` (plain prints) or `markup` (rich prints).
"""

from __future__ import annotations

import re
from typing import Any

# C0 and C1 control characters (ESC, BEL, CR, backspace, CSI ...) and the bidirectional
# overrides and isolates that make a terminal show text in an order other than its bytes'.
# Lone surrogates are bytes of a file name that is not UTF-8 (Python's surrogateescape):
# printed raw they are a UnicodeEncodeError.
_UNSAFE = re.compile("[\x00-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069\ud800-\udfff]")


def printable(value: Any, *, newlines: bool = False) -> str:
    """`str(value)` with every control character shown as an escape (`\\x1b`), so that the
    terminal displays it instead of obeying it; `newlines` keeps line breaks (and tabs)."""

    def shown(match: re.Match) -> str:
        c = match.group()
        if newlines and c in "\n\t":
            return c
        return f"\\x{ord(c):02x}" if ord(c) < 0x100 else f"\\u{ord(c):04x}"

    return _UNSAFE.sub(shown, str(value))


def markup(value: Any) -> str:
    """`printable(value)` with rich markup escaped: for text inside a rich `print` or table."""
    from rich.markup import escape

    return escape(printable(value))

"""How a report writes a number in a table cell and embeds a figure."""

from __future__ import annotations

import math

from . import _figures as F
from ._html import Image


def cell(value, digits: int = 4) -> str:
    """A number to `digits` significant digits; "-" for a missing or non-finite one."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}g}"


def image(figure, caption: str) -> Image:
    """A matplotlib figure as an embedded PNG with its caption."""
    return Image(F.png(figure), caption=caption)

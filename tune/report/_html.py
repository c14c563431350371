"""render(title, sections) -> one self-contained HTML page (Jinja2, autoescaped).

Blocks of a section, in order: `Paragraph` (text), `Image` (PNG bytes, embedded as a base64 data
URI), `Table` (header and rows of cells), `Warnings` (highlighted list). Text is escaped; no
markup from the data reaches the page. A short script in the page counts the images the
browser decoded and writes the count into `#render-check` (what the browser test reads).
"""

from __future__ import annotations

import base64
import dataclasses
import datetime
from collections.abc import Sequence

import jinja2

from ._template import TEMPLATE


@dataclasses.dataclass(frozen=True)
class Paragraph:
    text: str
    kind: str = dataclasses.field(default="paragraph", init=False)


@dataclasses.dataclass(frozen=True)
class Image:
    """A PNG figure; `png` the encoded bytes."""

    png: bytes
    caption: str = ""
    alt: str = ""
    kind: str = dataclasses.field(default="image", init=False)

    @property
    def data_uri(self) -> str:
        return "data:image/png;base64," + base64.b64encode(self.png).decode("ascii")


@dataclasses.dataclass(frozen=True)
class Table:
    header: Sequence[str]
    rows: Sequence[Sequence]
    caption: str = ""
    kind: str = dataclasses.field(default="table", init=False)


@dataclasses.dataclass(frozen=True)
class Warnings:
    items: Sequence[str]
    kind: str = dataclasses.field(default="warnings", init=False)


@dataclasses.dataclass(frozen=True)
class Section:
    title: str
    blocks: Sequence[Paragraph | Image | Table | Warnings]

    @property
    def anchor(self) -> str:
        return "".join(c if c.isalnum() else "-" for c in self.title.lower()).strip("-")


_ENVIRONMENT = jinja2.Environment(
    loader=jinja2.DictLoader({"report.html": TEMPLATE}),
    autoescape=True,
    undefined=jinja2.StrictUndefined,
    trim_blocks=True,
    lstrip_blocks=True,
)


def render(title: str, sections: Sequence[Section], *, subtitle: str = "") -> str:
    """The page as a string."""
    generated = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    images = sum(1 for s in sections for b in s.blocks if b.kind == "image")
    return _ENVIRONMENT.get_template("report.html").render(
        title=title, subtitle=subtitle, sections=sections, generated=generated, images=images
    )

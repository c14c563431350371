"""Self-contained HTML reports: sections of text, figures (PNG embedded as base64) and tables.

Generic: it knows nothing of models or gains. `identify` and `tune` build the sections; the
`diffsim report` command writes the page. One file, no external resources, readable offline.
"""

from ._html import Image as Image
from ._html import Paragraph as Paragraph
from ._html import Section as Section
from ._html import Table as Table
from ._html import Warnings as Warnings
from ._html import render as render

"""The report: documents (MODEL.json, its posterior samples, GAINS.json) rendered as one
self-contained HTML page of sections of text, figures (PNG embedded as base64) and tables.

`_html` (the page, generic: it knows nothing of models or gains), `_sections` (the sections of
a model), `_gains` (the section of its tuned gains), `_format` (a table cell, an embedded
figure), `_figures` and `_regions` (matplotlib figures), `_cli` (the `diffsim report`
subcommand). It reads documents only, so it needs neither the recordings nor
a fit; it sits in tune, the top layer, because it draws both identify's and tune's results.
One file, no external resources, readable offline.

Names are loaded on first use (PEP 562): Jinja2 and matplotlib only when a page is drawn.
"""

from diffsim._lazy import lazy_exports

_EXPORTS = {
    "Image": "._html",
    "Paragraph": "._html",
    "Section": "._html",
    "Table": "._html",
    "Warnings": "._html",
    "render": "._html",
    "model_report": "._sections",
    "gains_section": "._gains",
    "regions_figure": "._regions",
    "stability_boundary": "._regions",
}

__all__ = sorted(_EXPORTS)


__getattr__ = lazy_exports(__name__, _EXPORTS, globals())


def __dir__():
    return __all__

"""`jaxopt`, imported without its deprecation notice.

JAXopt warns at import that it is no longer maintained. tune keeps it on purpose (its
ProjectedGradient keeps the gains inside their box, and the release installed works),
so that one DeprecationWarning, and only it, is filtered here, where tune imports it.
"""

from __future__ import annotations

import warnings

with warnings.catch_warnings():
    warnings.filterwarnings(
        "ignore", message="JAXopt is no longer maintained", category=DeprecationWarning
    )
    import jaxopt

__all__ = ["jaxopt"]

"""README's `knee.json`, the model file its synthetic-data example writes by hand, read from
README itself: the benchmarks, the tests and `.ci/main-job` simulate the model a reader sees,
written once (main-job takes the same block with sed)."""

from __future__ import annotations

import json
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
_KNEE = re.compile(r"^cat > knee\.json <<'JSON'\n(.*?)^JSON$", re.MULTILINE | re.DOTALL)


def knee_model(readme: Path = README) -> dict:
    """The JSON of README's `cat > knee.json <<'JSON'` block."""
    found = _KNEE.search(readme.read_text())
    if found is None:
        raise LookupError(f"{readme}: no `cat > knee.json <<'JSON'` block")
    return json.loads(found.group(1))

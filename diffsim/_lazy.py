"""Names a package loads on first use (PEP 562), so importing it stays cheap: `diffsim --help`
imports no JAX, and `import identify` does not pull in the sampler or the report."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(package: str, exports: Mapping[str, str], namespace: dict) -> Callable:
    """The package's `__getattr__`: `name` from the module `exports[name]` (relative to
    `package`), or that module itself where it is named after `name`; kept in `namespace` once
    loaded."""

    def __getattr__(name: str) -> Any:
        try:
            module_name = exports[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        module = importlib.import_module(module_name, package)
        value = module if module_name.lstrip(".") == name else getattr(module, name)
        namespace[name] = value
        return value

    return __getattr__

"""Package namespaces that import their modules on first use.

The command line builds its parser from a few light modules (registration methods, realism
presets); a package ``__init__`` that imported everything would load Warp and torch on every call.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable


def lazy_exports(package: str, where: dict[str, str]) -> tuple[Callable[[str], object], list[str]]:
    """(``__getattr__``, ``__all__``) of ``package``: each name in ``where`` is read from the
    submodule ``where[name]`` of ``package`` when first asked for."""

    def attribute(name: str):
        if name not in where:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(f"{package}.{where[name]}"), name)

    return attribute, sorted(where)

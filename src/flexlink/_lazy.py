"""Package attributes loaded on first use (PEP 562), so that importing a light submodule of a package does
not import every heavy one its ``__init__`` re-exports (the `flexlink` command starts in a fraction of the
time: no scipy, numba or matplotlib for `flexlink param` or `flexlink topic`)."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any


def exports(package: str, table: Mapping[str, Sequence[str]]) -> tuple[list[str], Callable[[str], Any]]:
    """(``__all__``, ``__getattr__``) for ``package`` re-exporting ``table``: module -> its names."""
    where = {name: module for module, names in table.items() for name in names}

    def getattr_(name: str) -> Any:
        if name not in where:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(where[name]), name)

    return sorted(where), getattr_

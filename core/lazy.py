"""A package's names imported on first use (PEP 562): what ``taqs.flightlog`` and
``taqs.controller`` keep off their import (pandas-free paths, the compiled kernels)."""

from __future__ import annotations

import importlib
from collections.abc import Mapping, MutableMapping
from typing import Any

__all__ = ["lazy_attribute"]


def lazy_attribute(package: str, table: Mapping[str, str], namespace: MutableMapping[str, Any],
                   name: str) -> Any:
    """The attribute ``name`` of ``package``, imported from the module ``table[name]`` names and
    kept in the package's ``namespace`` (its ``globals()``) so the next access is plain.

    Raises
    ------
    AttributeError
        ``name`` is not in ``table``.
    """
    module = table.get(name)
    if module is None:
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    namespace[name] = value
    return value

"""Import the stages' libraries without SciPy's docstring rewriting.

SciPy (1.15 on) decorates each of its array-API-aware functions, when its module is imported,
with ``scipy._lib._array_api.xp_capabilities``, which parses the function's numpydoc docstring
(``scipy._lib._docscrape.FunctionDoc``) to append a table of the supported array backends to
its Notes. The replay needs ``scipy.signal`` (the equivalent disturbance's Savitzky-Golay
derivative, the noise model's filter and spectra; identification no longer does:
``sysid._signal``), which imports ``scipy.stats``: 657 docstrings parsed, about 0.3 s of CPU of
every batch before its first log starts (``import scipy.signal`` after numpy, pandas, numba,
``scipy.linalg`` and ``scipy.optimize``: 0.56 s, 0.29 s without the parsing, on this 2-core
machine).

:func:`import_without_doc_notes` imports modules with that parsing replaced by a stand-in
that keeps each docstring as written (only the backend table is not appended to it); SciPy's
capability table and every function are as before, only ``__doc__`` differs. The private
name is replaced only when SciPy has it, and put back afterwards.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["import_without_doc_notes"]


class _DocAsWritten:
    """Stands in for ``FunctionDoc`` inside ``xp_capabilities``: ``str()`` gives the docstring
    as written (after the one signature line ``FunctionDoc`` starts with); what is appended
    to a section is dropped."""

    def __init__(self, func: Any, *args: Any, **kwargs: Any) -> None:
        self._doc = getattr(func, "__doc__", None) or ""
        self._sections: dict[str, list[str]] = {}

    def __getitem__(self, key: str) -> list[str]:
        return self._sections.setdefault(key, [])

    def __setitem__(self, key: str, value: Any) -> None:
        self._sections[key] = value

    def __str__(self) -> str:
        return "\n" + self._doc


@contextmanager
def _doc_notes_off() -> Iterator[bool]:
    """Within: SciPy's ``xp_capabilities`` leaves docstrings as written; yields whether it
    could be arranged (False: an unknown SciPy, imports as usual)."""
    try:
        xp_api = importlib.import_module("scipy._lib._array_api")
    except ImportError:
        yield False
        return
    real = getattr(xp_api, "FunctionDoc", None)
    if real is None or not callable(getattr(xp_api, "xp_capabilities", None)):
        yield False
        return
    setattr(xp_api, "FunctionDoc", _DocAsWritten)  # noqa: B010 - a module's attribute
    try:
        yield True
    finally:
        setattr(xp_api, "FunctionDoc", real)  # noqa: B010


def import_without_doc_notes(names: Iterable[str]) -> None:
    """Import the modules ``names`` (in order), SciPy's without its docstring rewriting."""
    with _doc_notes_off():
        for name in names:
            importlib.import_module(name)

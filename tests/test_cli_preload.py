"""``cli._common.preload``: modules imported in a background thread, failures left to the
real import.

identify-params loads scipy this way while the EKF's compiled passes run (they release the
GIL); nothing is computed in the thread, so a result cannot depend on its timing (the
command's params.json is compared byte for byte with the sequential one's in
``benchmarks/bench_identify_cmd.py``).
"""

from __future__ import annotations

import importlib
import sys

import pytest

from taqs.cli._common import preload


def test_preload_imports_in_a_daemon_thread() -> None:
    name = "taqs.cli._cmd_crop"  # a module nothing here imported yet
    sys.modules.pop(name, None)
    thread = preload(name)
    assert thread.daemon and thread.name == "taqs-preload"
    thread.join(timeout=60)
    assert not thread.is_alive() and name in sys.modules


def test_a_failed_preload_is_raised_by_the_later_import() -> None:
    # the missing module ends the thread quietly (no exception escapes it)
    thread = preload("taqs_no_such_module")
    thread.join(timeout=60)
    assert not thread.is_alive()
    with pytest.raises(ModuleNotFoundError, match="taqs_no_such_module"):
        importlib.import_module("taqs_no_such_module")

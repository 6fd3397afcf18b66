"""The runnable examples in the docstrings of the pipeline's entry points run and hold.

Each example is a doctest (exact output); they read the bundled sample flight, so they run
from the repository root.
"""

from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import pytest

import taqs.flightlog._reader
import taqs.flightlog._records
import taqs.flightlog._toolkit_types
import taqs.pipeline._ekf
import taqs.pipeline._read
import taqs.pipeline._run
import taqs.pipeline._state
import taqs.report._pipeline

ROOT = Path(__file__).resolve().parent.parent

#: module -> the entry points whose docstring must hold a runnable example
ENTRY_POINTS = {
    taqs.pipeline._read: ("read_input",),
    taqs.pipeline._ekf: ("ekf_config_for",),
    taqs.pipeline._state: ("choose_state_source",),
    taqs.pipeline._run: ("run_flight",),
    taqs.report._pipeline: ("prepare_inputs",),
    taqs.flightlog._reader: ("read_flight",),
    taqs.flightlog._toolkit_types: ("default_message_types",),
}


@pytest.mark.parametrize("module", list(ENTRY_POINTS), ids=lambda m: m.__name__)
def test_docstring_examples_run(module: object, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    mod = importlib.import_module(module.__name__)  # type: ignore[attr-defined]
    finder = doctest.DocTestFinder()
    tests = {t.name.rsplit(".", 1)[-1]: t for t in finder.find(mod) if t.examples}
    for name in ENTRY_POINTS[module]:  # type: ignore[index]
        assert name in tests, f"{mod.__name__}.{name}: no runnable example in its docstring"
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for t in tests.values():
        runner.run(t)
    res = runner.summarize(verbose=False)
    assert res.failed == 0, f"{mod.__name__}: {res.failed} of {res.attempted} examples failed"


def test_records_example() -> None:
    res = doctest.testmod(taqs.flightlog._records)
    assert res.attempted > 0 and res.failed == 0

"""The batch's pre-fork imports without SciPy's docstring rewriting (fleet._imports)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

_FILTER = """
import json, numpy as np
{imports}
import scipy.signal as s
sos = s.butter(2, 5.0, fs=100.0, output="sos")
x = np.sin(np.linspace(0.0, 20.0, 400)) + 0.1 * np.cos(np.linspace(0.0, 900.0, 400))
b, a = s.butter(2, 0.3)
out = {{"sos": sos.ravel().tolist(), "filtfilt": s.sosfiltfilt(sos, x).tolist(),
        "lfilter": s.lfilter(b, a, x).tolist(), "savgol": s.savgol_filter(x, 11, 2).tolist(),
        "note": "Array API Standard Support" in (s.butter.__doc__ or ""),
        "doc": (s.butter.__doc__ or "").strip().splitlines()[0]}}
import scipy._lib._array_api as xp_api, scipy._lib._docscrape as ds
out["restored"] = xp_api.FunctionDoc is ds.FunctionDoc
print(json.dumps(out))
"""


def _run(tmp_path: Path, imports: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = subprocess.run([sys.executable, "-c", _FILTER.format(imports=imports)], cwd=tmp_path,
                       env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_scipy_imported_without_doc_notes_computes_the_same(tmp_path: Path) -> None:
    """Every number of scipy.signal's filters the stages use is bit-equal (JSON floats
    compared exactly, tolerance 0) after the light import; only the docstring's backend note
    is missing, the docstring itself is kept, and SciPy's FunctionDoc is put back."""
    plain = _run(tmp_path, "")
    light = _run(tmp_path, "from taqs.fleet._imports import import_without_doc_notes\n"
                           "import_without_doc_notes(['scipy.signal'])")
    for key in ("sos", "filtfilt", "lfilter", "savgol"):
        assert light[key] == plain[key], key
    assert plain["note"] is True and light["note"] is False
    assert light["doc"] == plain["doc"] == "Butterworth digital and analog filter design."
    assert light["restored"] is True


def test_doc_notes_off_is_a_no_op_without_the_private_names(monkeypatch) -> None:
    """A SciPy without ``xp_capabilities`` (older, or renamed): nothing replaced, imports as
    usual."""
    import types

    from taqs.fleet import _imports

    fake = types.ModuleType("scipy._lib._array_api")
    monkeypatch.setitem(sys.modules, "scipy._lib._array_api", fake)
    with _imports._doc_notes_off() as on:
        assert on is False
    assert not hasattr(fake, "FunctionDoc")

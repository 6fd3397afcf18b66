"""The ``taqs`` pytest plugin (``testing``): its helpers, and the example of docs/testing.md."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from taqs import testing
from taqs.errors import ConfigError
from taqs.testing import assert_params_close, find_samples_dir, load_truth, param_table

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "data" / "samples"


def test_assert_params_close_passes_inside_and_names_what_is_outside():
    truth = {"b_phi": 10.0, "b_theta": 9.0, "tau_m": 0.035}
    ok = {"b_phi": (10.2, 0.1), "b_theta": {"value": 8.95, "std": 0.05}, "tau_m": (0.035, None)}
    assert_params_close(ok, truth, sigmas=3)          # 2 sigma and 1 sigma; tau_m has no std
    bad = {"b_phi": (10.5, 0.1), "b_theta": (8.95, 0.05)}
    with pytest.raises(AssertionError, match=r"(?s)1 of 2 .*b_phi: 10\.5 \+- 0\.1.*5\.0 sigma"):
        assert_params_close(bad, truth, sigmas=3)
    assert_params_close(bad, truth, sigmas=3, rtol=0.03)  # 0.5 <= 0.3 + 0.3
    with pytest.raises(AssertionError, match="not identified"):
        assert_params_close(ok, truth, names=["tau_m"])   # named, but no std
    with pytest.raises(AssertionError, match="no true value"):
        assert_params_close(ok, {"b_phi": 10.0}, names=["b_theta"])
    with pytest.raises(AssertionError, match="no parameter"):
        assert_params_close({"x": (1.0, 0.1)}, truth)
    with pytest.raises(ValueError, match="sigmas"):
        assert_params_close(ok, truth, sigmas=0)


def test_param_table_reads_a_params_document_and_the_truth_file():
    doc = {"parameters": {"b_phi": {"value": 10.4, "std": 0.1, "unit": "rad/s^2/N"},
                          "c_phi": {"value": None, "std": None}}}
    assert param_table(doc) == {"b_phi": (10.4, 0.1), "c_phi": (None, None)}
    truth = load_truth(SAMPLES / "excitation.truth.json")
    # the hard world's effective b_phi (rotor scatter: the mixer's differential thrust over the
    # scaled arms), as written in the truth file
    assert truth["b_phi"] == pytest.approx(10.4843, abs=1e-4)
    assert_params_close(doc, truth, sigmas=1)


def test_samples_dir_search_order(tmp_path, monkeypatch):
    monkeypatch.delenv("TAQS_SAMPLES", raising=False)
    assert find_samples_dir(None, rootdir=ROOT) == SAMPLES
    assert find_samples_dir(str(SAMPLES), rootdir=tmp_path) == SAMPLES
    with pytest.raises(ConfigError, match="holds no sample flights"):
        find_samples_dir(str(tmp_path), rootdir=ROOT)      # named explicitly: never skipped
    monkeypatch.setenv("TAQS_SAMPLES", str(tmp_path))
    with pytest.raises(ConfigError, match="TAQS_SAMPLES"):
        find_samples_dir(None, rootdir=ROOT)


def test_fixtures_give_the_samples(taqs_sample, taqs_sample_path, taqs_sample_truth):
    a = taqs_sample("hover_pd")
    a.topics.pop("/imu")                                   # a copy: the next call is whole
    assert "/imu" in taqs_sample("hover_pd").topics
    assert taqs_sample_path("square").name == "square.mcap"
    assert set(taqs_sample_truth("square")) >= {"b_phi", "b_theta", "b_psi"}


def _example() -> str:
    text = (ROOT / "docs" / "testing.md").read_text(encoding="utf-8")
    m = re.search(r"<!-- example:start -->\s*```python\n(.*?)```\s*<!-- example:end -->", text,
                  re.DOTALL)
    assert m, "docs/testing.md: the example block is missing"
    return m.group(1)


def test_the_documented_example_passes_in_a_fresh_folder(tmp_path):
    """The example of docs/testing.md, copied into an empty project, run by pytest with the
    plugin found through its entry point (nothing but --taqs-samples given)."""
    (tmp_path / "test_example.py").write_text(_example(), encoding="utf-8")
    env = {k: v for k, v in os.environ.items() if k != "TAQS_SAMPLES"}
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        "test_example.py", "--taqs-samples", str(SAMPLES)], cwd=tmp_path,
                       env=env, check=False, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "2 passed" in r.stdout
    assert testing.__name__.endswith("testing")


def test_a_missing_samples_folder_fails_not_skips(tmp_path):
    (tmp_path / "test_x.py").write_text("def test_x(taqs_sample):\n"
                                        "    taqs_sample('excitation')\n", encoding="utf-8")
    env = {**os.environ, "TAQS_SAMPLES": str(tmp_path)}
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        "test_x.py"], cwd=tmp_path, env=env, check=False, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 1 and "1 error" in r.stdout, r.stdout
    assert "holds no sample flights" in r.stdout and "skipped" not in r.stdout

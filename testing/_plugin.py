"""The pytest plugin ``taqs`` (entry point ``pytest11``): fixtures for tests on flight logs.

Options: ``--taqs-samples DIR`` (or the ini key ``taqs_samples``, or ``$TAQS_SAMPLES``) names
the folder of the sample flights; without it the plugin looks for ``data/samples`` under the
pytest root and in the source tree of an editable install (``testing.samples``).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from taqs.testing._samples import SAMPLE_NAMES, find_samples_dir, load_truth
from taqs.testing._synthetic import synthetic_flight

__all__ = ["pytest_addoption", "taqs_sample", "taqs_sample_path", "taqs_sample_truth",
           "taqs_samples_dir", "taqs_synthetic"]


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("taqs", "TAQS toolkit fixtures")
    group.addoption("--taqs-samples", metavar="DIR", default=None,
                    help="folder of the TAQS sample flights (data/samples of a checkout)")
    parser.addini("taqs_samples", "folder of the TAQS sample flights", default="")


@pytest.fixture(scope="session")
def taqs_samples_dir(pytestconfig: pytest.Config) -> Path:
    """The folder of the sample flights (``testing.find_samples_dir``)."""
    from taqs.errors import ConfigError

    named = pytestconfig.getoption("taqs_samples") or pytestconfig.getini("taqs_samples") or None
    try:
        return find_samples_dir(named, rootdir=pytestconfig.rootpath)
    except ConfigError as exc:
        pytest.fail(str(exc), pytrace=False)


def _check_name(name: str) -> None:
    if name not in SAMPLE_NAMES:
        pytest.fail(f"taqs sample {name!r} does not exist; the samples are "
                    f"{', '.join(SAMPLE_NAMES)}", pytrace=False)


@pytest.fixture(scope="session")
def taqs_sample_path(taqs_samples_dir: Path) -> Callable[[str], Path]:
    """``taqs_sample_path("excitation")`` -> the path of ``excitation.mcap``."""
    def path(name: str) -> Path:
        _check_name(name)
        return taqs_samples_dir / f"{name}.mcap"
    return path


@pytest.fixture(scope="session")
def _taqs_sample_cache() -> dict[str, Any]:
    return {}


@pytest.fixture
def taqs_sample(taqs_sample_path: Callable[[str], Path],
                _taqs_sample_cache: dict[str, Any]) -> Callable[[str], Any]:
    """``taqs_sample("excitation")`` -> the flight (``flightlog.Flight``), read strictly once
    per session; each call returns a deep copy, so a test may change it."""
    from taqs.flightlog import read_flight

    def get(name: str) -> Any:
        if name not in _taqs_sample_cache:
            _taqs_sample_cache[name] = read_flight(taqs_sample_path(name), strict=True)
        return copy.deepcopy(_taqs_sample_cache[name])
    return get


@pytest.fixture(scope="session")
def taqs_sample_truth(taqs_samples_dir: Path) -> Callable[[str], dict[str, float]]:
    """``taqs_sample_truth("excitation")`` -> the true parameters (PARAMS.json names)."""
    def get(name: str) -> dict[str, float]:
        _check_name(name)
        return load_truth(taqs_samples_dir / f"{name}.truth.json")
    return get


@pytest.fixture(scope="session")
def _taqs_synthetic_cache() -> dict[tuple[Any, ...], Any]:
    return {}


@pytest.fixture
def taqs_synthetic(_taqs_synthetic_cache: dict[tuple[Any, ...], Any]) -> Callable[..., Any]:
    """``taqs_synthetic(case, seed, duration_s=None, controller="robust")`` -> ``sim.SimResult``.

    Simulated once per session for each argument set (same seed, same flight); the flight is
    a deep copy per call.
    """
    def make(case: str, seed: int, duration_s: float | None = None,
             controller: str = "robust") -> Any:
        key = (case, int(seed), duration_s, controller)
        if key not in _taqs_synthetic_cache:
            _taqs_synthetic_cache[key] = synthetic_flight(case, seed, duration_s=duration_s,
                                                          controller=controller)
        res = _taqs_synthetic_cache[key]
        return dataclasses.replace(res, flight=copy.deepcopy(res.flight))
    return make

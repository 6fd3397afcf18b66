"""taqs.testing: pytest fixtures and assertions for tests built on flight logs.

Installed as a pytest plugin (entry point ``pytest11``: ``taqs``), so the fixtures are there in
any test of a project that has the toolkit installed; docs/testing.md has an example to copy.

Samples (the bundled simulated flights; where they are found: :func:`find_samples_dir`)
    SAMPLE_NAMES                                   excitation, hover_pd, hover_robust, ...
    find_samples_dir(option=None, rootdir=None) -> Path
    load_truth(path) -> dict[str, float]           the ``NAME.truth.json`` parameters

Synthetic flights
    synthetic_flight(case, seed, duration_s=None, controller="robust") -> sim.SimResult

Assertions
    assert_params_close(params, truth, sigmas=3.0, names=None, rtol=0.0)
    param_table(params) -> dict[str, (value, std)]

Fixtures (taqs.testing.plugin)
    taqs_samples_dir      the folder of the samples (session)
    taqs_sample           factory: taqs_sample("excitation") -> Flight (strict read, a copy)
    taqs_sample_path      factory: taqs_sample_path("excitation") -> Path
    taqs_sample_truth     factory: taqs_sample_truth("excitation") -> dict of true parameters
    taqs_synthetic        factory: taqs_synthetic("hover", seed=3, duration_s=10) -> SimResult
"""

from taqs.testing._assertions import assert_params_close, param_table
from taqs.testing._samples import SAMPLE_NAMES, SAMPLES_ENV, find_samples_dir, load_truth
from taqs.testing._synthetic import synthetic_flight

__all__ = [
    "SAMPLES_ENV",
    "SAMPLE_NAMES",
    "assert_params_close",
    "find_samples_dir",
    "load_truth",
    "param_table",
    "synthetic_flight",
]

"""Comparison metrics: closed-form cases, angle wrapping, time alignment."""

from __future__ import annotations

import numpy as np
import pytest

from taqs.replay import compare_trajectories, error_stats, wrap_angle
from taqs.errors import ConfigError


def test_constant_offset_gives_the_offset_for_every_statistic() -> None:
    t = np.linspace(0.0, 10.0, 1001)
    ref = np.column_stack([np.sin(t), np.cos(t)])
    comp = compare_trajectories(t, ref, t, ref + [0.3, -0.2], ["a", "b"], ["m", "m"])
    # exact arithmetic up to rounding: 1e-12
    assert comp["a"].rms == pytest.approx(0.3, abs=1e-12)
    assert comp["a"].max_abs == pytest.approx(0.3, abs=1e-12)
    assert comp["a"].p95_abs == pytest.approx(0.3, abs=1e-12)
    assert comp["b"].bias == pytest.approx(-0.2, abs=1e-12)
    assert comp["a"].n == 1001


def test_sinusoidal_error_has_rms_amplitude_over_root_two() -> None:
    t = np.linspace(0.0, 100.0, 100_001)  # 100 whole periods of 1 s
    err = 0.5 * np.sin(2 * np.pi * t)
    comp = compare_trajectories(t, np.zeros((t.size, 1)), t, err[:, None], ["x"], ["m"])
    # RMS of A sin over whole periods is A/sqrt(2); sampling error of the mean ~1e-5
    assert comp["x"].rms == pytest.approx(0.5 / np.sqrt(2), rel=1e-4)
    assert comp["x"].max_abs == pytest.approx(0.5, rel=1e-6)
    # 95th percentile of |A sin|: A sin(0.95 pi/2)
    assert comp["x"].p95_abs == pytest.approx(0.5 * np.sin(0.95 * np.pi / 2), rel=1e-3)


def test_angles_are_compared_on_the_circle() -> None:
    t = np.arange(5.0)
    ref = np.full((5, 1), np.deg2rad(179.0))
    test = np.full((5, 1), np.deg2rad(-179.0))
    comp = compare_trajectories(t, ref, t, test, ["psi"], ["rad"], angle_channels=["psi"])
    assert comp["psi"].max_abs == pytest.approx(np.deg2rad(2.0), abs=1e-12)
    plain = compare_trajectories(t, ref, t, test, ["psi"], ["rad"])
    assert plain["psi"].max_abs == pytest.approx(np.deg2rad(358.0), abs=1e-12)


def test_test_is_interpolated_onto_the_reference_time_base_without_extrapolation() -> None:
    t_ref = np.linspace(0.0, 10.0, 101)
    t_test = np.linspace(2.0, 8.0, 7)       # coarse and shorter
    ramp = lambda t: 2.0 * t + 1.0
    comp = compare_trajectories(t_ref, ramp(t_ref)[:, None], t_test, ramp(t_test)[:, None],
                                ["x"], ["m"])
    assert comp.t_s[0] == pytest.approx(2.0) and comp.t_s[-1] == pytest.approx(8.0)
    assert comp["x"].n == 61
    assert comp["x"].max_abs < 1e-12


def test_a_known_lag_is_removed() -> None:
    t = np.linspace(0.0, 20.0, 2001)
    ref = np.sin(t)[:, None]
    lagged = np.sin(t - 0.25)[:, None]       # the test trails the reference by 0.25 s
    raw = compare_trajectories(t, ref, t, lagged, ["x"], ["m"])
    fixed = compare_trajectories(t, ref, t, lagged, ["x"], ["m"], lag_s=0.25)
    assert raw["x"].rms > 0.15
    assert fixed["x"].rms < 1e-12
    assert fixed["x"].n == 2001 - 25      # the last 0.25 s has no lagged sample


def test_window_and_nan_handling() -> None:
    t = np.linspace(0.0, 10.0, 11)
    ref = np.zeros((11, 1))
    test = np.ones((11, 1))
    test[3] = np.nan
    comp = compare_trajectories(t, ref, t, test, ["x"], ["m"], window_s=(2.0, 6.0))
    assert comp["x"].n == 4                 # 2, 4, 5, 6: 3 is NaN (and its neighbours interp)
    assert error_stats("x", "m", np.array([np.nan])).n == 0
    assert np.isnan(error_stats("x", "m", np.array([])).rms)


def test_mismatched_shapes_are_config_errors() -> None:
    t = np.arange(3.0)
    with pytest.raises(ConfigError, match="2 names"):
        compare_trajectories(t, np.zeros((3, 1)), t, np.zeros((3, 1)), ["a", "b"], ["m", "m"])


def test_wrap_angle_range() -> None:
    a = wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi + 0.1, 0.0]))
    assert np.all(a >= -np.pi) and np.all(a < np.pi)
    assert a[2] == pytest.approx(-np.pi + 0.1)


def test_empty_trajectories_give_empty_statistics() -> None:
    e = np.empty(0)
    comp = compare_trajectories(e, np.empty((0, 2)), e, np.empty((0, 2)), ["a", "b"], ["m", "m"])
    assert comp["a"].n == 0 and np.isnan(comp["b"].rms)
    comp2 = compare_trajectories(np.arange(3.0), np.zeros((3, 1)), e, np.empty((0, 1)), ["a"],
                                 ["m"])
    assert comp2["a"].n == 0

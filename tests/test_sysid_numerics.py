"""Closed-form checks of the identification numerics (first rungs of the ladder)."""

from __future__ import annotations

import numpy as np
import pytest

from taqs.sysid import actuator_response, fit_metrics, hac_covariance, naive_covariance
from taqs.sysid._segments import runs
from taqs.sysid._translational import velocity_body
from taqs.sysid._uncertainty import _bartlett_meat, choose_bandwidth
from taqs.errors import ConfigError


def test_actuator_step_matches_first_order_closed_form() -> None:
    # a unit step through 1/(tau s + 1) sampled at the end of each held step: 1 - exp(-t/tau)
    dt, tau = 0.01, 0.035
    u = np.concatenate([np.zeros(5), np.ones(200)])
    y = actuator_response(u, dt, tau, 0.0)
    k = np.arange(1, 201)
    np.testing.assert_allclose(y[5:], 1.0 - np.exp(-k * dt / tau), atol=1e-12)  # exact


def test_actuator_delay_whole_and_fractional() -> None:
    dt = 0.01
    u = np.arange(20.0)
    np.testing.assert_allclose(actuator_response(u, dt, 0.0, 0.03)[3:], u[:-3], atol=1e-12)
    # half a sample: the mean of two neighbours (linear interpolation)
    np.testing.assert_allclose(actuator_response(u, dt, 0.0, 0.005)[1:], u[1:] - 0.5, atol=1e-12)
    with pytest.raises(ValueError):
        actuator_response(u, dt, -0.01, 0.0)


def test_actuator_interval_mean_is_mean_of_continuous_response() -> None:
    # the step mean of 1 - exp(-t/tau) over [k dt, (k+1) dt], integrated in closed form
    dt, tau = 0.01, 0.02
    u = np.concatenate([[0.0], np.ones(50)])
    y = actuator_response(u, dt, tau, 0.0, interval_mean=True)
    k = np.arange(50)
    mean = 1.0 - (tau / dt) * (np.exp(-k * dt / tau) - np.exp(-(k + 1) * dt / tau))
    np.testing.assert_allclose(y[1:], mean, atol=1e-12)


def test_bartlett_meat_equals_direct_lag_sum() -> None:
    rng = np.random.default_rng(0)
    S = rng.standard_normal((400, 3))
    L = 9
    ref = S.T @ S
    for lag in range(1, L + 1):
        g = S[lag:].T @ S[:-lag]
        ref += (1 - lag / (L + 1)) * (g + g.T)
    np.testing.assert_allclose(_bartlett_meat(S, L), ref, rtol=1e-10, atol=1e-9)


def test_hac_std_covers_ar1_residuals_where_white_bound_does_not() -> None:
    # regression of AR(1) noise (rho = 0.9) on a slowly varying regressor: the true
    # sampling std is ~sqrt((1 + rho)/(1 - rho)) = 4.4 times the white bound
    rng = np.random.default_rng(1)
    n, rho = 4000, 0.9
    x = np.sin(np.arange(n) * 0.01)
    est, se_hac, se_white = [], [], []
    for _ in range(200):
        e = np.empty(n)
        e[0] = rng.standard_normal()
        w = rng.standard_normal(n) * np.sqrt(1 - rho ** 2)
        for i in range(1, n):
            e[i] = rho * e[i - 1] + w[i]
        X = x[:, None]
        b = np.linalg.lstsq(X, e, rcond=None)[0]
        r = e - X @ b
        est.append(b[0])
        se_hac.append(np.sqrt(hac_covariance(X, r)[0][0, 0]))
        se_white.append(np.sqrt(naive_covariance(X, r)[0, 0]))
    true_sd = np.std(est)
    # HAC within 30 % of the Monte-Carlo spread (200 runs: ~5 % sampling error, plus the
    # Bartlett window's known small-sample downward bias); the white bound is 3x too small
    assert 0.7 < np.median(se_hac) / true_sd < 1.3
    assert np.median(se_white) / true_sd < 0.4


def test_choose_bandwidth_grows_with_correlation() -> None:
    rng = np.random.default_rng(2)
    white = rng.standard_normal(5000)
    smooth = np.convolve(white, np.ones(30) / 30, mode="same")
    assert choose_bandwidth(smooth) > 3 * choose_bandwidth(white)


def test_fit_metrics_closed_form() -> None:
    y = np.array([1.0, -1.0, 1.0, -1.0])
    m = fit_metrics(y, 0.5 * y)
    assert m.vaf_pct == pytest.approx(75.0)          # 1 - 0.25 var / var
    assert m.nrmse == pytest.approx(0.5)
    assert m.theil_u == pytest.approx(0.5 / 1.5)     # rms err / (1 + 0.5)
    assert fit_metrics(y, y).vaf_pct == pytest.approx(100.0)


def test_velocity_body_inverse_rotation() -> None:
    # a pure yaw of +90 deg: world +x is body -y
    v = velocity_body(np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, np.pi / 2]]))
    np.testing.assert_allclose(v, [[0.0, -1.0, 0.0]], atol=1e-12)
    # pitch +theta tilts thrust to +x: a world-up velocity has a body -x part... check norm
    rng = np.random.default_rng(3)
    vw = rng.standard_normal((50, 3))
    eul = rng.uniform(-1, 1, (50, 3))
    np.testing.assert_allclose(np.linalg.norm(velocity_body(vw, eul), axis=1),
                               np.linalg.norm(vw, axis=1), rtol=1e-12)


def test_runs() -> None:
    assert runs(np.array([0, 1, 1, 0, 1], bool)) == [(1, 3), (4, 5)]
    assert runs(np.zeros(3, bool)) == []


def test_config_checks() -> None:
    from taqs.sysid import IdentificationConfig, VehicleConstants
    with pytest.raises(ConfigError):
        IdentificationConfig(estimator="magic")
    with pytest.raises(ConfigError):
        VehicleConstants(arm_length_m=-1.0)
    v = VehicleConstants.from_metadata({"taqs.vehicle": {"arm_length_m": "0.3",
                                                         "control_units": "normalised"}})
    assert v.arm_length_m == 0.3 and v.control_units == "normalised"

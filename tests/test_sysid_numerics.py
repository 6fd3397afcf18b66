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


# sysid._signal: scipy.signal's filters without importing scipy.signal. The standard is bit
# equality with scipy.signal (np.array_equal, no tolerance): PARAMS.json must not change.

def test_signal_lfilter_iir_and_fir_equal_scipy_bit_for_bit() -> None:
    from scipy.signal import lfilter

    from taqs.sysid._signal import lfilter_fir, lfilter_iir

    rng = np.random.default_rng(3)
    x = rng.standard_normal((5000, 3))
    alpha = float(np.exp(-0.01 / 0.035))
    zi = (alpha * x[0])[None, :]
    got = lfilter_iir([1.0 - alpha], [1.0, -alpha], x, 0, zi)
    want = lfilter([1.0 - alpha], [1.0, -alpha], x, axis=0, zi=zi)
    assert all(np.array_equal(g, w) for g, w in zip(got, want))
    a = rng.standard_normal(4)
    for sig in (x, x[:, 0], x[::2, 1:]):   # 2-D, 1-D, a strided view
        assert np.array_equal(lfilter_fir(a, sig, axis=0), lfilter(a, [1.0], sig, axis=0))


def test_signal_butter_table_equals_scipy() -> None:
    from scipy.signal import butter, sosfilt_zi

    from taqs.sysid._signal import _BUTTER, butter_sos

    for (wn, order), (sos, zi) in _BUTTER.items():
        want = butter(order, wn, btype="low", output="sos")
        assert np.array_equal(butter_sos(order, wn), want), (wn, order)
        assert np.array_equal(np.array(zi), sosfilt_zi(want)), (wn, order)
    # a corner outside the table: scipy's own
    assert np.array_equal(butter_sos(3, 0.21), butter(3, 0.21, btype="low", output="sos"))


def test_signal_sosfiltfilt_equals_scipy_bit_for_bit() -> None:
    from scipy.signal import butter, sosfiltfilt as scipy_sosfiltfilt

    from taqs.sysid._signal import butter_sos, sosfiltfilt

    rng = np.random.default_rng(4)
    x = np.cumsum(rng.standard_normal((3000, 3)), axis=0)
    for order, wn, padlen in ((2, 0.3, 36), (4, 0.16, 60), (4, 0.16, 2999), (2, 0.3, 1)):
        sos = butter_sos(order, wn)
        for sig in (x, x[:, 1], x[::3, :2]):
            p = min(padlen, sig.shape[0] - 1)
            want = scipy_sosfiltfilt(sos, sig, axis=0, padlen=p)
            assert np.array_equal(sosfiltfilt(sos, sig, p), want), (order, wn, p, sig.shape)
    other = butter(3, 0.21, output="sos")   # not in the table: scipy.signal's path
    assert np.array_equal(sosfiltfilt(other, x, 30),
                          scipy_sosfiltfilt(other, x, axis=0, padlen=30))


def test_identification_filters_do_not_import_scipy_signal() -> None:
    import subprocess
    import sys

    code = ("import sys, numpy as np\n"
            "from taqs.sysid import actuator_response\n"
            "from taqs.sysid._filters import lowpass\n"
            "from taqs.sysid._signal import lfilter_fir\n"
            "x = np.cumsum(np.ones((500, 3)), axis=0)\n"
            "actuator_response(x, 0.01, 0.035, 0.012)\n"
            "lowpass(x, 100.0, 15.0, 2); lowpass(x, 100.0, 8.0, 4); lfilter_fir([1.0, -0.5], x)\n"
            "print('scipy.signal' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"


def test_reduced_ee_equals_the_projection_of_the_whole_system_bit_for_bit() -> None:
    """``AttitudeDesign.reduced(tau, delay, "ee")`` gathers only the input columns at a new
    (tau_m, delay); the result must be the projection ``Q'Y, Q'Z`` of ``system_all``'s whole
    system as it was computed before (input and static columns apart), bit for bit (np.array_equal: the grid search and PARAMS.json depend on it)."""
    from threadpoolctl import threadpool_limits

    from taqs.sysid import IdentificationConfig, SyntheticTruth, synthetic_flight
    from taqs.sysid._attitude import build_design

    data = synthetic_flight(SyntheticTruth(), np.random.default_rng(11), duration_s=20.0)
    mask = np.zeros(data.n, bool)
    mask[200:-200] = True
    design = build_design([(data, mask)], IdentificationConfig())
    assert design.Q is not None
    with threadpool_limits(limits=1, user_api="blas"):   # as sysid.identify runs
        for tau, dl in ((0.0, 0.0), (0.03, 0.007), (0.05, 0.014), (0.03, 0.007)):
            Yr, Zr = design.reduced(tau, dl, "ee")
            Y, Z = design.system_all(tau, dl, "ee")
            # the projection as it was computed before: input and static columns apart
            QZ = np.hstack([design.Q.T @ Z[:, :3], design.Q.T @ Z[:, 3:]])
            assert np.array_equal(Yr, design.Q.T @ Y), (tau, dl)
            assert np.array_equal(Zr, QZ), (tau, dl)

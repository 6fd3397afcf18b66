"""The structure-exploiting building blocks of the compiled kernels against dense formulas,
and the kernels written out on scalars against their readable twins (the models).

Tolerance 1e-12 relative to the entries' scale (order 1): the blocks differ from the dense
products only in summation order. The scalar kernels do the models' operations in the models'
order; against the twins run as plain Python they may differ only where numba's ``sin``,
``cos``, ``atan2`` and ``sqrt`` round differently from CPython's: 1e-14 relative.
"""

from __future__ import annotations

import numpy as np
import pytest

from taqs.estimation import EkfConfig
from taqs.estimation import _fastmath_kernels as fk
from taqs.estimation import _models as md
from taqs.estimation import _kernels as kn
from taqs.estimation._kernels import pack_params
from taqs.rotation import quaternion_from_euler_zyx


def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


def _state(rng: np.random.Generator) -> np.ndarray:
    x = np.zeros(md.NX)
    x[0:6] = rng.normal(0, 1, 6)
    x[2] = abs(x[2]) + 0.5  # above the ground: sonar and flow heights
    x[6:10] = quaternion_from_euler_zyx(rng.normal(0, 0.5, 3))
    x[10:16] = rng.normal(0, 0.05, 6)
    return x


@pytest.mark.parametrize("seed", range(4))
def test_predict_step_equals_the_models_dense(seed: int) -> None:
    """The shared IMU step ``kernels._predict`` (compiled) against ``models.propagate`` and the
    dense ``F P F^T + Q`` of ``models.propagation_jacobian`` / ``models.process_noise`` (plus
    the shock on the velocity block). Seed 3: a rate equal to the gyro bias (the small-angle
    branches of Exp and Jr)."""
    rng = np.random.default_rng(seed)
    x = _state(rng)
    t = np.array([0.0, 0.01])
    gyro, accel = rng.normal(0, 1, (2, 3)), rng.normal([0, 0, 9.8], 1, (2, 3))
    if seed == 3:
        gyro[:] = x[10:13] + 1e-9
    gm, am, dt = kn.imu_interval(t, gyro, accel, 0)
    P = _spd(rng, 15)
    params = pack_params(EkfConfig(), 0.0)
    F = md.propagation_jacobian(x, gm, am, dt)
    Qm = md.process_noise(dt, params[1], params[2], params[3], params[4])
    Qm[3:6, 3:6] += 0.25 * np.eye(3)
    want = F @ P @ F.T + Qm
    got, FP, Qd, xk = P.copy(), np.empty((15, 15)), np.zeros((15, 15)), x.copy()
    kn._predict(xk, got, FP, Qd, np.empty((18, 3)), t, gyro, accel, 0, 0.25, params)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    np.testing.assert_allclose(FP, F @ P, rtol=0, atol=1e-12 * np.abs(F @ P).max())
    np.testing.assert_allclose(Qd, Qm, rtol=1e-15, atol=0)
    np.testing.assert_allclose(xk, md.propagate(x, gm, am, dt, params[0]), rtol=1e-14,
                               atol=1e-14)


@pytest.mark.parametrize("seed", range(3))
def test_measurement_kernel_equals_its_twin(seed: int) -> None:
    """Every event type: the compiled ``kernels._measurement`` (scalar, into buffers) gives the
    innovation, Jacobian, noise and range verdict of ``kernels.measurement_twin`` (the models'
    ``h_*`` functions, plain Python) on a random state, event and parameter set."""
    rng = np.random.default_rng(100 + seed)
    cfg = EkfConfig(drag_learn=False, gnss_lever_x_m=0.1, gnss_lever_y_m=-0.05,
                    gnss_lever_z_m=0.2)
    params = pack_params(cfg, 0.2, mag_field_W_t=rng.normal(0, 3e-5, 3))
    params[kn._DRAGCX], params[kn._DRAGCY] = 0.01, -0.02
    y, H = np.empty(3), np.empty((3, 15))
    for etype in range(len(kn.SENSOR_NAMES)):
        x = _state(rng)
        z = rng.normal(0, 1, 3)
        z[2] = abs(z[2]) if etype != kn.FAKE_POSITION or seed else -1.0
        aux = rng.normal(0, 0.3, 3)
        want_y, want_H, want_r, want_ok = kn.measurement_twin(x, etype, z, aux, params)
        H[:] = 7.0  # the kernel clears it
        m, r, ok = kn._measurement(x, etype, z, aux, params, y, H)
        name = kn.SENSOR_NAMES[etype]
        assert m == want_y.shape[0] == kn.SENSOR_DOF[etype], name
        assert ok == want_ok, name
        np.testing.assert_allclose(r, want_r, rtol=1e-14, atol=0, err_msg=name)
        np.testing.assert_allclose(y[:m], want_y, rtol=1e-14, atol=1e-14, err_msg=name)
        np.testing.assert_allclose(H[:m], want_H, rtol=1e-14, atol=1e-14, err_msg=name)
        assert not H[m:].any(), name


@pytest.mark.parametrize("m", [1, 2, 3])
def test_joseph_update_equals_the_textbook_form(m: int) -> None:
    rng = np.random.default_rng(10 + m)
    P = _spd(rng, 15)
    H = rng.normal(size=(m, 15))
    Rm = _spd(rng, m)
    PHT = P @ H.T
    S = H @ PHT + Rm
    K = PHT @ np.linalg.inv(S) + rng.normal(0, 0.01, (15, m))  # any gain, not only optimal
    want = (np.eye(15) - K @ H) @ P @ (np.eye(15) - K @ H).T + K @ Rm @ K.T
    got = P.copy()
    fk.joseph_update(got, PHT, K, S, m, np.empty((15, m)))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    np.testing.assert_allclose(fk.small_inverse(S), np.linalg.inv(S), rtol=1e-12, atol=0)


def test_cholesky_solve_and_sandwich() -> None:
    rng = np.random.default_rng(20)
    A, B = _spd(rng, 15), rng.normal(size=(15, 15))
    X = B.copy()
    assert fk.cholesky_solve_inplace(A, X, np.zeros((15, 15)))
    np.testing.assert_allclose(X, np.linalg.solve(A, B), rtol=0, atol=1e-12)
    assert not fk.cholesky_solve_inplace(-A, B.copy(), np.zeros((15, 15)))  # not PD: False
    Pf, C, D = _spd(rng, 15), rng.normal(size=(15, 15)), _spd(rng, 15)
    out = np.empty((15, 15))
    fk.sym_sandwich(Pf, C, D, np.empty((15, 15)), out)
    want = Pf + C @ D @ C.T
    np.testing.assert_allclose(out, 0.5 * (want + want.T), rtol=0, atol=1e-12 * np.abs(want).max())


def test_lu_solve_equals_numpy_solve() -> None:
    """The RTS pass's fallback when Cholesky fails (not positive definite): partial-pivoting
    elimination against LAPACK's ``np.linalg.solve``, 1e-10 relative to the solution's scale
    (the same algorithm, rounding in a different order); a singular matrix reports False."""
    rng = np.random.default_rng(7)
    A = rng.normal(size=(15, 15))  # indefinite, well conditioned enough
    B = rng.normal(size=(15, 15))
    X = B.copy()
    assert fk.lu_solve_inplace(A.copy(), X)
    want = np.linalg.solve(A, B)
    np.testing.assert_allclose(X, want, rtol=0, atol=1e-10 * np.abs(want).max())
    S = np.ones((3, 3))
    Y = np.eye(3)
    assert not fk.lu_solve_inplace(S, Y) and np.isnan(Y).all()

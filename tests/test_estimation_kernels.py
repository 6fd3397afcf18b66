"""The structure-exploiting building blocks of the compiled kernels against dense formulas.

Tolerance 1e-12 relative to the entries' scale (order 1): the blocks differ from the dense
products only in summation order.
"""

from __future__ import annotations

import numpy as np
import pytest

from taqs.estimation import EkfConfig
from taqs.estimation import _fastmath_kernels as fk
from taqs.estimation import _models as md
from taqs.estimation._kernels import _blocks, _fill_process_noise, pack_params
from taqs.rotation import quaternion_from_euler_zyx


def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


@pytest.mark.parametrize("seed", range(3))
def test_predict_covariance_equals_dense_F_P_Ft(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = np.zeros(md.NX)
    x[6:10] = quaternion_from_euler_zyx(rng.normal(0, 0.5, 3))
    x[10:16] = rng.normal(0, 0.05, 6)
    gm, am, dt = rng.normal(0, 1, 3), rng.normal([0, 0, 9.8], 1, 3), 0.01
    P = _spd(rng, 15)
    F = md.propagation_jacobian(x, gm, am, dt)
    params = pack_params(EkfConfig(), 0.0)
    Qd = np.zeros((15, 15))
    _fill_process_noise(Qd, dt, params, 0.25)
    want = F @ P @ F.T + Qd
    R, A, E, J = _blocks(x, gm, am, dt)
    got, FP = P.copy(), np.empty((15, 15))
    fk.predict_covariance(got, FP, dt, A, R, E, J, Qd)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    np.testing.assert_allclose(FP, F @ P, rtol=0, atol=1e-12 * np.abs(F @ P).max())
    # the process noise matches models.process_noise plus the shock on the velocity block
    Qm = md.process_noise(dt, params[1], params[2], params[3], params[4])
    Qm[3:6, 3:6] += 0.25 * np.eye(3)
    np.testing.assert_allclose(Qd, Qm, rtol=1e-15, atol=0)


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
    fk.joseph_update(got, PHT, K, S)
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

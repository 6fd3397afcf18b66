"""Every hand-written Jacobian of the estimator against central finite differences.

Each function is differentiated with respect to the error state (``inject(x, dx)``) at random
states. Tolerance: central differences with step 1e-6 have truncation error ~1e-12 * f''' and
round-off ~1e-10 / 1e-6; 1e-6 absolute (on entries of order 1 to 100) sits above both and
far below any real Jacobian mistake (a wrong sign or term is >= 1e-3).
"""

from __future__ import annotations

import numpy as np
import pytest

from taqs.estimation import _models as md
from taqs.estimation import _rotation as rot
from taqs.rotation import quaternion_from_euler_zyx

STEP = 1e-6
TOL = 1e-6


def _random_state(rng: np.random.Generator) -> np.ndarray:
    x = np.zeros(md.NX)
    x[0:2] = rng.normal(0, 1, 2)
    x[2] = rng.uniform(0.3, 2.0)                     # height above ground
    x[3:6] = rng.normal(0, 0.5, 3)
    x[6:10] = quaternion_from_euler_zyx(rng.normal(0, [0.3, 0.3, 2.0]))
    x[10:13] = rng.normal(0, 0.02, 3)
    x[13:16] = rng.normal(0, 0.1, 3)
    return x


def _fd(fun, x: np.ndarray, out_of) -> np.ndarray:
    cols = []
    for j in range(md.NDX):
        d = np.zeros(md.NDX)
        d[j] = STEP
        cols.append((out_of(fun(md.inject(x, d))) - out_of(fun(md.inject(x, -d)))) / (2 * STEP))
    return np.array(cols).T


@pytest.mark.parametrize("seed", range(5))
def test_propagation_jacobian_matches_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = _random_state(rng)
    gyro, accel, dt = rng.normal(0, 1.0, 3), rng.normal([0, 0, 9.81], 1.0), 0.01
    x1 = md.propagate(x, gyro, accel, dt, 9.81)
    F = md.propagation_jacobian(x, gyro, accel, dt)
    Fd = _fd(lambda xx: md.propagate(xx, gyro, accel, dt, 9.81), x,
             lambda y: md.difference(y, x1))
    np.testing.assert_allclose(F, Fd, atol=TOL)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("name", ["h_sonar", "h_heading", "h_position_xy", "h_velocity", "h_height",
                                  "h_level"])
def test_measurement_jacobians_match_finite_differences(name: str, seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    x = _random_state(rng)
    fun = getattr(md, name)
    _, H = fun(x)
    Hd = _fd(lambda xx: fun(xx)[0], x, lambda y: y)
    np.testing.assert_allclose(H, Hd, atol=TOL)


@pytest.mark.parametrize("seed", range(5))
def test_flow_jacobian_matches_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    x = _random_state(rng)
    gm = rng.normal(0, 0.5, 3)
    _, H = md.h_flow(x, gm)
    Hd = _fd(lambda xx: md.h_flow(xx, gm)[0], x, lambda y: y)
    np.testing.assert_allclose(H, Hd, atol=TOL)


@pytest.mark.parametrize("seed", range(5))
def test_drag_jacobian_matches_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(300 + seed)
    x = _random_state(rng)
    x[3:6] = rng.normal(0, 5.0, 3)  # flight speeds: the attitude columns are then O(1)
    k = rng.uniform(0.05, 0.5)
    _, H = md.h_drag(x, k)
    Hd = _fd(lambda xx: md.h_drag(xx, k)[0], x, lambda y: y)
    np.testing.assert_allclose(H, Hd, atol=TOL)


@pytest.mark.parametrize("seed", range(5))
def test_mag_vector_jacobian_matches_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(400 + seed)
    x = _random_state(rng)
    mW = np.array([-5e-6, 18e-6, -47e-6]) * 1e5  # X500's field, scaled to O(1) entries
    _, H = md.h_mag_vector(x, mW)
    Hd = _fd(lambda xx: md.h_mag_vector(xx, mW)[0], x, lambda y: y)
    np.testing.assert_allclose(H, Hd, atol=TOL)


def test_drag_model_opposes_the_body_velocity() -> None:
    # yaw 90 deg, level, flying +y in W at 2 m/s: v_B = (2, 0, 0), f_xy = (-2 k, 0) + b_a,xy
    x = np.zeros(md.NX)
    x[4] = 2.0
    x[6:10] = quaternion_from_euler_zyx([0.0, 0.0, np.radians(90)])
    x[13:16] = [0.01, -0.02, 0.3]
    h, _ = md.h_drag(x, 0.25)
    np.testing.assert_allclose(h, [-0.5 + 0.01, -0.02], atol=1e-12)  # exact up to round-off


def test_flow_model_is_the_profile_formula() -> None:
    # level, yaw 30 deg, at 0.5 m: flow_x = -v_Bx / d + omega_y, flow_y = -v_By / d - omega_x
    x = np.zeros(md.NX)
    x[2] = 0.5
    x[3:6] = [0.2, -0.1, 0.0]
    x[6:10] = quaternion_from_euler_zyx([0.0, 0.0, np.radians(30)])
    gm = np.array([0.1, -0.2, 0.3])
    vB = rot.R_from_euler_zyx(0.0, 0.0, np.radians(30)).T @ x[3:6]
    h, _ = md.h_flow(x, gm)
    np.testing.assert_allclose(h, [-vB[0] / 0.5 - 0.2, -vB[1] / 0.5 - 0.1], atol=1e-15)


def test_sonar_is_tilt_corrected() -> None:
    x = np.zeros(md.NX)
    x[2] = 0.5
    x[6:10] = quaternion_from_euler_zyx([0.2, -0.1, 1.0])
    h, _ = md.h_sonar(x)
    assert h[0] == pytest.approx(0.5 / (np.cos(0.2) * np.cos(-0.1)), abs=1e-14)


@pytest.mark.parametrize("seed", range(3))
def test_inject_and_difference_are_inverse(seed: int) -> None:
    rng = np.random.default_rng(300 + seed)
    x = _random_state(rng)
    d = rng.normal(0, 0.3, md.NDX)
    np.testing.assert_allclose(md.difference(md.inject(x, d), x), d, atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_rotation_round_trips(seed: int) -> None:
    rng = np.random.default_rng(400 + seed)
    phi = rng.normal(0, 1.0, 3)
    R = rot.so3_exp(phi)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(rot.so3_log(R), phi, atol=1e-12)
    np.testing.assert_allclose(rot.quat_to_R(rot.quat_exp(phi)), R, atol=1e-14)
    e = np.array([rng.uniform(-1, 1), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)])
    np.testing.assert_allclose(rot.euler_zyx_from_quat(quaternion_from_euler_zyx(e)), e,
                               atol=1e-12)
    # right Jacobian: Exp(phi + d) = Exp(phi) Exp(Jr d) to second order in d
    d = rng.normal(0, 1e-5, 3)
    lhs = rot.so3_exp(phi + d)
    rhs = R @ rot.so3_exp(rot.so3_right_jacobian(phi) @ d)
    np.testing.assert_allclose(lhs, rhs, atol=1e-9)


def test_vectorised_euler_matches_scalar() -> None:
    rng = np.random.default_rng(9)
    q = np.array([quaternion_from_euler_zyx(rng.normal(0, [0.5, 0.5, 2.0])) for _ in range(20)])
    want = np.array([rot.euler_zyx_from_quat(qk) for qk in q])
    np.testing.assert_allclose(rot.euler_zyx_from_quaternions(q), want, atol=1e-14)


def test_euler_convention_matches_profile() -> None:
    # positive pitch tilts the thrust (body +z) towards +x; positive roll towards -y
    zb = rot.R_from_euler_zyx(0.0, 0.1, 0.0)[:, 2]
    assert zb[0] > 0
    zb = rot.R_from_euler_zyx(0.1, 0.0, 0.0)[:, 2]
    assert zb[1] < 0


def test_small_angle_branches_are_continuous() -> None:
    # the series branches below 1e-8 rad agree with the closed forms just above
    for f in (rot.so3_exp, rot.quat_exp, rot.so3_right_jacobian):
        a = f(np.array([0.0, 0.0, 0.9e-8]))
        b = f(np.array([0.0, 0.0, 1.1e-8]))
        assert np.max(np.abs(np.asarray(a) - np.asarray(b))) < 1e-8


@pytest.mark.parametrize("seed", range(3))
def test_tilt_compensated_heading_recovers_yaw(seed: int) -> None:
    # a field with declination and inclination, seen from a tilted, yawed body: the heading
    # from the state's roll and pitch plus the learned declination is the true yaw (1e-12 rad)
    rng = np.random.default_rng(500 + seed)
    decl, incl = rng.uniform(-np.pi, np.pi), rng.uniform(-1.2, 1.2)
    m_W = 5e-5 * np.array([np.cos(incl) * np.cos(decl), np.cos(incl) * np.sin(decl), -np.sin(incl)])
    phi, theta, psi = rng.normal(0, 0.3), rng.normal(0, 0.3), rng.uniform(-np.pi, np.pi)
    x = np.zeros(md.NX)
    x[6:10] = quaternion_from_euler_zyx([phi, theta, psi])
    m_B = rot.R_from_euler_zyx(phi, theta, psi).T @ m_W
    psi_m, horiz = md.heading_from_mag(x, m_B, decl)
    assert md.wrap_angle(psi_m - psi) == pytest.approx(0.0, abs=1e-12)
    assert horiz == pytest.approx(5e-5 * np.cos(incl), rel=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_gnss_lever_arm_jacobian_matches_finite_differences(seed: int) -> None:
    # the antenna position p + R l: the attitude columns are -R [l]x, exercised with a lever
    # arm of tens of centimetres in each axis
    rng = np.random.default_rng(400 + seed)
    x = _random_state(rng)
    lever = rng.normal(0, 0.3, 3)
    _, H = md.h_gnss(x, lever)
    Hd = _fd(lambda xx: md.h_gnss(xx, lever)[0], x, lambda y: y)
    np.testing.assert_allclose(H, Hd, atol=TOL)

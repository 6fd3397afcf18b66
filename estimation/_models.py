"""The estimator's models: IMU propagation, measurement functions and their Jacobians.

Nominal state ``x`` (16,): ``p_W`` (m), ``v_W`` (m/s), ``q_WB`` (w, x, y, z), gyro bias
``b_g`` (rad/s, B), accelerometer bias ``b_a`` (m/s^2, B). Error state ``dx`` (15,):
``dp, dv, dtheta, db_g, db_a`` with ``p = p_hat + dp``, ``R = R_hat Exp(dtheta)``
(multiplicative, body side), biases additive. The Jacobians are of the functions as written
(discrete propagation over one IMU interval, each measurement function) with respect to the
error state at ``dx = 0``; ``tests/test_estimation_jacobians.py`` checks each one against
finite differences.

All functions are pure functions of arrays, :func:`estimation._rotation.jitable` building blocks:
compiled inside the kernels, plain Python from Python (the filterpy reference path calls them
as ``f.py_func``, which is ``f``).
"""

from __future__ import annotations

import math

import numpy as np
from taqs.estimation._rotation import jitable

from taqs.estimation._rotation import (
    _mm3, _mv3, quat_exp, quat_multiply, quat_to_R, skew, so3_exp, so3_right_jacobian,
)
from taqs.rotation import wrap_angle_scalar

__all__ = [
    "BA",
    "BG",
    "BIAS",
    "DBA",
    "DBG",
    "DP",
    "DTH",
    "DV",
    "E_ATT",
    "E_BA",
    "E_BG",
    "E_BIAS",
    "E_NAV",
    "E_POS",
    "E_POS_VEL",
    "E_VEL",
    "NDX",
    "NX",
    "POS",
    "POS_VEL",
    "POS_XY",
    "POS_Z",
    "QUAT",
    "VEL",
    "difference",
    "h_drag",
    "h_flow",
    "h_gnss",
    "h_heading",
    "h_height",
    "h_level",
    "h_mag_vector",
    "h_position_xy",
    "h_sonar",
    "h_velocity",
    "heading_from_mag",
    "inject",
    "process_noise",
    "propagate",
    "propagation_jacobian",
    "wrap_angle",
]

NX = 16   #: nominal state size
NDX = 15  #: error state size
# The state layouts, one place: every index into x, dx, F, P, Q of the filter, its smoother and
# its reference is one of these names (numba freezes module-level slices and ints as
# compile-time constants: ``x[VEL]`` compiles as ``x[3:6]``).
#: slices of the nominal state x (16,): position m (W), velocity m/s (W), q_WB (w, x, y, z),
#: gyro bias rad/s (B), accelerometer bias m/s^2 (B); and their unions
POS, VEL, QUAT, BG, BA = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), slice(13, 16)
POS_XY, POS_Z, POS_VEL, BIAS = slice(0, 2), slice(2, 3), slice(0, 6), slice(10, 16)
#: slices of the error state dx (15,): dp, dv, dtheta (body side), db_g, db_a; and unions
E_POS, E_VEL, E_ATT, E_BG, E_BA = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12),
                                   slice(12, 15))
E_POS_VEL, E_NAV, E_BIAS = slice(0, 6), slice(0, 9), slice(9, 15)
#: offsets of the error state blocks (first index of each E_ slice)
DP, DV, DTH, DBG, DBA = 0, 3, 6, 9, 12


#: one angle wrapped to [-pi, pi) (the kernel's compiled ``taqs.rotation.wrap_angle_scalar``)
wrap_angle = jitable(wrap_angle_scalar)


@jitable
def propagate(x: np.ndarray, gyro: np.ndarray, accel: np.ndarray, dt: float,
              g: float) -> np.ndarray:
    """One IMU step of the nominal state.

    Parameters
    ----------
    x : (16,) nominal state.
    gyro : (3,) angular rate over the interval, rad/s, B (raw, bias not removed).
    accel : (3,) specific force over the interval, m/s^2, B (raw).
    dt : interval, s.
    g : gravity, m/s^2 (W is z up).

    Returns
    -------
    (16,) the state at the end of the interval: ``R+ = R Exp((gyro - b_g) dt)``,
    ``v+ = v + a dt``, ``p+ = p + v dt + a dt^2 / 2`` with ``a = R (accel - b_a) - g e_z``.
    """
    R = quat_to_R(x[QUAT])
    f = np.empty(3)
    wdt = np.empty(3)
    for i in range(3):  # scalar loops throughout: no array-expression kernels to compile
        f[i] = accel[i] - x[13 + i]
        wdt[i] = (gyro[i] - x[10 + i]) * dt
    a = _mv3(R, f)
    a[2] -= g
    out = x.copy()
    h = 0.5 * dt * dt
    for i in range(3):
        out[i] = x[i] + x[3 + i] * dt + h * a[i]
        out[3 + i] = x[3 + i] + a[i] * dt
    q = quat_multiply(x[QUAT], quat_exp(wdt))
    _set_unit_quat(out, q)
    return out


@jitable
def _set_unit_quat(out: np.ndarray, q: np.ndarray) -> None:
    """``out[QUAT] = q / |q|``."""
    nq = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for i in range(4):
        out[6 + i] = q[i] / nq


@jitable
def propagation_jacobian(x: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
                         dt: float) -> np.ndarray:
    """(15, 15) Jacobian of :func:`propagate` with respect to the error state, at ``x``."""
    R = quat_to_R(x[QUAT])
    f = accel - x[BA]
    w = gyro - x[BG]
    F = np.eye(NDX)
    A = -_mm3(R, skew(f))
    for i in range(3):
        F[i, 3 + i] = dt
    F[E_POS, E_ATT] = 0.5 * dt * dt * A
    F[E_VEL, E_ATT] = dt * A
    F[E_POS, E_BA] = -0.5 * dt * dt * R
    F[E_VEL, E_BA] = -dt * R
    F[E_ATT, E_ATT] = so3_exp(w * dt).T
    F[E_ATT, E_BG] = -dt * so3_right_jacobian(w * dt)
    return F


@jitable
def process_noise(dt: float, accel_nsd: float, gyro_nsd: float, accel_bias_rw: float,
                  gyro_bias_rw: float) -> np.ndarray:
    """(15, 15) discrete process noise of one IMU interval.

    White accelerometer noise (``accel_nsd``, m/s^2/sqrt(Hz)) enters velocity and position
    (the integrated-white-noise blocks ``dt^3/3``, ``dt^2/2``, ``dt``); white gyro noise
    (rad/s/sqrt(Hz)) the attitude; the biases are random walks (``*_rw`` per sqrt(s)).
    """
    Qd = np.zeros((NDX, NDX))
    qa = accel_nsd * accel_nsd
    for i in range(3):
        Qd[i, i] = qa * dt * dt * dt / 3.0
        Qd[i, 3 + i] = qa * dt * dt / 2.0
        Qd[3 + i, i] = qa * dt * dt / 2.0
        Qd[3 + i, 3 + i] = qa * dt
        Qd[6 + i, 6 + i] = gyro_nsd * gyro_nsd * dt
        Qd[9 + i, 9 + i] = gyro_bias_rw * gyro_bias_rw * dt
        Qd[12 + i, 12 + i] = accel_bias_rw * accel_bias_rw * dt
    return Qd


@jitable
def inject(x: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """Nominal state ``x (+) dx``: add the error state (attitude on the body side)."""
    out = x.copy()
    for i in range(6):
        out[i] = x[i] + dx[i]
        out[10 + i] = x[10 + i] + dx[9 + i]
    q = quat_multiply(x[QUAT], quat_exp(dx[E_ATT]))
    _set_unit_quat(out, q)
    return out


@jitable
def _quat_log_unit(q: np.ndarray) -> np.ndarray:
    """Rotation vector of a unit quaternion (shortest rotation)."""
    w = q[0]
    sgn = 1.0
    if w < 0.0:
        sgn = -1.0
        w = -w
    n = math.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    k = 2.0 / w if n < 1e-8 else 2.0 * math.atan2(n, w) / n
    out = np.empty(3)
    for i in range(3):
        out[i] = sgn * k * q[1 + i]
    return out


@jitable
def difference(xa: np.ndarray, xb: np.ndarray) -> np.ndarray:
    """Error state ``xa (-) xb`` (15,), the inverse of :func:`inject`: ``inject(xb, d) == xa``."""
    d = np.empty(NDX)
    qb = np.empty(4)  # the conjugate of q_b: R_b^T
    qb[0] = xb[6]
    for i in range(6):
        d[i] = xa[i] - xb[i]
        d[9 + i] = xa[10 + i] - xb[10 + i]
    for i in range(1, 4):
        qb[i] = -xb[6 + i]
    lg = _quat_log_unit(quat_multiply(qb, xa[QUAT]))
    for i in range(3):
        d[6 + i] = lg[i]
    return d


@jitable
def h_sonar(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sonar range (m) along body -z to flat ground at z = 0: ``p_z / R_22``; and (1, 15) H."""
    R = quat_to_R(x[QUAT])
    r22 = R[2, 2]
    pz = x[2]
    h = np.empty(1)
    h[0] = pz / r22
    H = np.zeros((1, NDX))
    H[0, 2] = 1.0 / r22
    # dR22/dtheta = e3 x (R^T e3) = (-R21, R20, 0)
    k = -pz / (r22 * r22)
    H[0, 6] = k * (-R[2, 1])
    H[0, 7] = k * R[2, 0]
    return h, H


@jitable
def h_flow(x: np.ndarray, gyro_mean: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Optical flow (rad/s) by the profile's model, and its (2, 15) H.

    ``flow_x = -v_Bx / d + omega_y``, ``flow_y = -v_By / d - omega_x`` with ``v_B = R^T v_W``,
    ``d = p_z / R_22`` and ``omega = gyro_mean - b_g``, ``gyro_mean`` (3,) the raw gyro averaged
    over the flow's integration window (rad/s, B).
    """
    R = quat_to_R(x[QUAT])
    v = x[VEL]
    vB = _mv3(R.T.copy(), v)
    pz = x[2]
    r22 = R[2, 2]
    c = r22 / pz  # 1 / d
    h = np.empty(2)
    h[0] = -vB[0] * c + (gyro_mean[1] - x[11])  # omega = gyro_mean - b_g
    h[1] = -vB[1] * c - (gyro_mean[0] - x[10])
    H = np.zeros((2, NDX))
    # d vB / d v = R^T ; d vB / d theta = [vB]x ; d c / d pz = -c / pz ; d c / d theta = dR22 / pz
    S = skew(vB)
    dr22 = np.zeros(3)
    dr22[0] = -R[2, 1]
    dr22[1] = R[2, 0]
    for i in range(2):
        H[i, 2] = vB[i] * c / pz
        for j in range(3):
            H[i, 3 + j] = -c * R[j, i]
            H[i, 6 + j] = -c * S[i, j] - vB[i] * dr22[j] / pz
    H[0, DBG + 1] = -1.0  # omega_y = gyro_y - b_gy
    H[1, DBG + 0] = 1.0   # -omega_x
    return h, H


@jitable
def h_drag(x: np.ndarray, k_drag: float) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal specific force (m/s^2, B) of a multicopter in flight, and its (2, 15) H.

    Rotor (momentum) drag: the rotors' horizontal force opposes the air-relative velocity,
    ``f_xy = -k_drag (R^T v_W)_xy`` (still air; ``k_drag`` 1/s, per unit mass), and the
    accelerometer reads it plus its bias: ``h = -k_drag v_B,xy + b_a,xy``. Thrust is along
    body z, so nothing else acts in x, y.
    """
    R = quat_to_R(x[QUAT])
    vB = _mv3(R.T.copy(), x[VEL])
    h = np.empty(2)
    h[0] = -k_drag * vB[0] + x[13]
    h[1] = -k_drag * vB[1] + x[14]
    H = np.zeros((2, NDX))
    S = skew(vB)  # d vB / d theta = [vB]x (R = R_hat Exp(dtheta))
    for i in range(2):
        for j in range(3):
            H[i, 3 + j] = -k_drag * R[j, i]
            H[i, 6 + j] = -k_drag * S[i, j]
        H[i, DBA + i] = 1.0
    return h, H


@jitable
def h_mag_vector(x: np.ndarray, mag_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Magnetometer (T, B) for a field ``mag_W`` (3,) (T, W): ``R^T m_W``, and its (3, 15) H.

    The three axes: the field's direction constrains yaw and, through its vertical part (the
    inclination), roll and pitch. ``d(R^T m)/dtheta = [R^T m]x`` (``R = R_hat Exp(dtheta)``).
    """
    R = quat_to_R(x[QUAT])
    h = _mv3(R.T.copy(), mag_W)
    S = skew(h)
    H = np.zeros((3, NDX))
    for i in range(3):
        for j in range(3):
            H[i, 6 + j] = S[i, j]
    return h, H


@jitable
def h_heading(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Yaw ``psi = atan2(R_10, R_00)`` (rad, ZYX) of the state, and its (1, 15) H."""
    R = quat_to_R(x[QUAT])
    h = np.empty(1)
    h[0] = math.atan2(R[1, 0], R[0, 0])
    n = R[0, 0] * R[0, 0] + R[1, 0] * R[1, 0]
    H = np.zeros((1, NDX))
    # dR10 = R11 dz - R12 dy ; dR00 = R01 dz - R02 dy
    H[0, 7] = (-R[0, 0] * R[1, 2] + R[1, 0] * R[0, 2]) / n
    H[0, 8] = (R[0, 0] * R[1, 1] - R[1, 0] * R[0, 1]) / n
    return h, H


@jitable
def h_position_xy(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal position (m, W) -- the camera fix -- and its (2, 15) H."""
    h = x[POS_XY].copy()
    H = np.zeros((2, NDX))
    H[0, 0] = 1.0
    H[1, 1] = 1.0
    return h, H


@jitable
def h_height(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Height ``p_z`` (m, W) -- a GNSS altitude of an imported log -- and its (1, 15) H."""
    h = x[POS_Z].copy()
    H = np.zeros((1, NDX))
    H[0, 2] = 1.0
    return h, H


@jitable
def h_gnss(x: np.ndarray, lever_B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Antenna position (m, W) ``p + R l`` for a lever arm ``l`` (3,) (m, B, from the IMU to
    the antenna), and its (3, 15) H: ``d/dp = I``, ``d(R Exp(dtheta) l)/dtheta = -R [l]x``."""
    R = quat_to_R(x[QUAT])
    h = _mv3(R, lever_B)
    for i in range(3):
        h[i] = x[i] + h[i]
    M = _mm3(R, skew(lever_B))
    H = np.zeros((3, NDX))
    for i in range(3):
        H[i, i] = 1.0
        for j in range(3):
            H[i, 6 + j] = -M[i, j]
    return h, H


@jitable
def h_velocity(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velocity (m/s, W) -- zero while landed -- and its (3, 15) H."""
    h = x[VEL].copy()
    H = np.zeros((3, NDX))
    for i in range(3):
        H[i, 3 + i] = 1.0
    return h, H


@jitable
def h_level(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal part of the up direction in B, ``(R^T e_z)_xy = (-sin theta, cos theta sin
    phi)`` -- zero while landed on the level floor -- and its (2, 15) H."""
    R = quat_to_R(x[QUAT])
    r = R[2, :].copy()  # R^T e3
    h = r[0:2].copy()
    S = skew(r)  # d(R^T e3)/dtheta = [R^T e3]x
    H = np.zeros((2, NDX))
    for i in range(2):
        for j in range(3):
            H[i, 6 + j] = S[i, j]
    return h, H


@jitable
def heading_from_mag(x: np.ndarray, mag_B: np.ndarray, declination: float) -> tuple[float, float]:
    """Tilt-compensated heading (rad) from a magnetometer sample and the state's roll and pitch.

    Returns ``(psi_m, horizontal_field)``: the yaw that puts the measured field's horizontal
    part at the learned ``declination`` (rad, its direction in W), and the horizontal field
    strength (tesla) that sets the heading noise.
    """
    R = quat_to_R(x[QUAT])
    psi = math.atan2(R[1, 0], R[0, 0])
    c, s = math.cos(psi), math.sin(psi)
    mW = _mv3(R, mag_B)
    # level frame: undo the yaw, m_L = Rz(-psi) m_W
    mlx = c * mW[0] + s * mW[1]
    mly = -s * mW[0] + c * mW[1]
    return wrap_angle(declination - math.atan2(mly, mlx)), math.sqrt(mlx * mlx + mly * mly)

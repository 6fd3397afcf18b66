"""The compiled hot loops: the error-state EKF forward pass and the RTS backward pass.

Both follow, operation for operation, the filterpy reference in :mod:`estimation.reference`
(``tests/test_estimation_equivalence.py`` holds them to 1e-9). The event arrays come from
:mod:`estimation.events`; ``params`` is :func:`pack_params` of the config.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from taqs.estimation._rotation import jitable
from taqs.rotation import rotation_scalars

from taqs.estimation._fastmath_kernels import (
    cholesky_solve_inplace, joseph_update, lu_solve_inplace, predict_covariance,
    small_inverse_into, sym_sandwich,
)
from taqs.estimation._models import (
    DBA, DBG, NDX, h_drag, h_flow, h_gnss, h_heading, h_height, h_level, h_mag_vector,
    h_position_xy, h_sonar, h_velocity, heading_from_mag, wrap_angle,
)
from taqs.estimation._rotation import _SMALL

#: R_WB of the unit quaternion (w, x, y, z) as 9 scalars (``taqs.rotation``'s one statement)
_rotation = jitable(rotation_scalars)

__all__ = [
    "ABSOLUTE",
    "BARO",
    "DRAG",
    "FAKE_POSITION",
    "FAKE_SLOT",
    "FLOW",
    "FORCED",
    "GNSS",
    "GNSS_Z",
    "LEVEL",
    "MAG",
    "MAG_VECTOR",
    "OUT_OF_RANGE",
    "POSITION",
    "POSITION_Z",
    "REJECTED",
    "SENSOR_DOF",
    "SENSOR_NAMES",
    "SONAR",
    "USED",
    "ZUPT",
    "backward_pass",
    "forward_pass",
    "imu_interval",
    "measurement_twin",
    "pack_params",
]

# event types (the order is the processing order within one IMU step)
SONAR, FLOW, MAG, POSITION, ZUPT, LEVEL, POSITION_Z, DRAG, MAG_VECTOR, BARO, GNSS, GNSS_Z, \
    FAKE_POSITION = range(13)
SENSOR_NAMES = ("sonar", "flow", "mag", "position", "zupt", "level", "position_z", "drag",
                "mag_vector", "baro", "gnss", "gnss_z", "fake_position")
SENSOR_DOF = (1, 2, 1, 2, 3, 2, 1, 2, 3, 1, 2, 1, 2)
#: sensors that hold the position absolutely: a run of rejections ends in a re-acquisition
ABSOLUTE = (SONAR, POSITION, ZUPT, POSITION_Z, BARO, GNSS, GNSS_Z)
# event outcomes
USED, REJECTED, OUT_OF_RANGE, FORCED = 0, 1, 2, 3

# params layout
_G, _ANSD, _GNSD, _BARW, _BGRW, _SON, _FLOW, _FMIN, _FMAX, _MAG, _POS, _ZUPT, _DECL, \
    _GATE1, _GATE2, _MAXREJ, _LEVEL, _GATE3, _POSZ, _DRAGK, _DRAG, _DRAGH, _DRAGCX, \
    _DRAGCY, _MW0, _MW1, _MW2, _BARO, _GNSH, _GNSV, _GLX, _GLY, _GLZ, _NOAID, _FAKEW = range(35)
N_PARAMS = 35
#: EKF2 (``updateIMUBiasInhibit``): under fake position an accelerometer-bias axis is
#: observable only within 15 deg of the vertical, |R_W<-B[2, i]| > cos(15 deg)
_BIAS_VERTICAL_COS = 0.966
#: ``consec[FAKE_SLOT]`` (when ``consec`` is that long) carries the time (s) of the last
#: in-flight fake-position event from one resumed call to the next
FAKE_SLOT = 13
#: the options of the passes' parts compiled as cached kernels of their own (below): no
#: C-callable wrapper, nothing calls them through one (a dict: numba's stubs omit the option)
_PART: dict[str, Any] = {"cache": True, "no_cfunc_wrapper": True}


def pack_params(cfg, declination_rad: float, mag_field_W_t=None) -> np.ndarray:
    """The config as the float array the kernels read (see the ``_G ...`` layout);
    ``mag_field_W_t`` (3,) the learned field in W (T) for the 3-axis magnetometer update."""
    p = np.zeros(N_PARAMS)
    p[_G] = cfg.gravity_m_s2
    p[_ANSD] = cfg.accel_nsd_m_s2_rt_hz
    p[_GNSD] = cfg.gyro_nsd_rad_s_rt_hz
    p[_BARW] = cfg.accel_bias_rw_m_s3_rt_hz
    p[_BGRW] = cfg.gyro_bias_rw_rad_s2_rt_hz
    p[_SON] = cfg.sonar_sigma_m
    p[_FLOW] = cfg.flow_sigma_rad_s
    p[_FMIN] = cfg.flow_min_height_m
    p[_FMAX] = cfg.flow_max_height_m
    p[_MAG] = cfg.mag_sigma_t
    p[_POS] = cfg.position_sigma_m
    p[_ZUPT] = cfg.zupt_sigma_m_s
    p[_DECL] = declination_rad
    p[_GATE1] = cfg.gate(1)
    p[_GATE2] = cfg.gate(2)
    p[_GATE3] = cfg.gate(3)
    p[_MAXREJ] = cfg.max_consecutive_rejections
    p[_LEVEL] = cfg.level_sigma_rad
    p[_POSZ] = cfg.position_z_sigma_m
    # rotor drag: the coefficient (0 until learned: the events are then out of range)
    p[_DRAGK] = 0.0 if cfg.drag_learn else cfg.drag_coefficient_1_s
    p[_DRAG] = cfg.drag_sigma_m_s2
    p[_DRAGH] = cfg.drag_min_height_m
    p[_DRAGCX] = 0.0  # hover offset of f_xy (thrust axis vs. IMU axes), learned with k
    p[_DRAGCY] = 0.0
    p[_BARO] = cfg.baro_sigma_m
    p[_GNSH] = cfg.gnss_sigma_h_m
    p[_GNSV] = cfg.gnss_sigma_v_m
    p[_GLX], p[_GLY], p[_GLZ] = cfg.gnss_lever_x_m, cfg.gnss_lever_y_m, cfg.gnss_lever_z_m
    p[_NOAID] = cfg.noaid_sigma_m
    # fake position is "on" while its in-flight events keep coming (one per period)
    p[_FAKEW] = 2.0 * cfg.fake_position_period_s + 1e-9
    if mag_field_W_t is not None:
        p[_MW0], p[_MW1], p[_MW2] = mag_field_W_t[0], mag_field_W_t[1], mag_field_W_t[2]
    return p


def gate_index(dof: int) -> int:
    """Index in the packed parameters of the NIS gate of a ``dof``-dimensional measurement."""
    return {1: _GATE1, 2: _GATE2, 3: _GATE3}[dof]


@jitable
def imu_interval(t: np.ndarray, gyro: np.ndarray, accel: np.ndarray, k: int):
    """IMU input of the interval [t[k], t[k+1]]: the mean of its two end samples, and dt."""
    gm = np.empty(3)
    am = np.empty(3)
    for i in range(3):
        gm[i] = 0.5 * (gyro[k, i] + gyro[k + 1, i])
        am[i] = 0.5 * (accel[k, i] + accel[k + 1, i])
    return gm, am, t[k + 1] - t[k]


@njit(**_PART)
def _measurement(x, etype, z, aux, params, y, H):
    """Innovation, Jacobian and noise of one event into the buffers ``y`` (3,) and ``H``
    (3, 15) (rows ``0..m-1``); returns ``(m, r, ok)``: the dimension, the noise ``r`` (m^2,
    rad^2, ...; every sensor's noise is ``R = r I``) and ok=False if out of range.

    :func:`measurement_twin` with the models' ``h_*`` written out on the rotation's nine
    scalars, operation for operation (the same bits): one compiled function without callees,
    arrays or tuples to build (each costs numba compile time on the first run)."""
    for a in range(3):
        for j in range(NDX):
            H[a, j] = 0.0
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotation(x[6], x[7], x[8], x[9])   # R_WB
    v0, v1, v2, pz = x[3], x[4], x[5], x[2]
    # v_B = R^T v_W (flow, drag)
    b0 = r00 * v0 + r10 * v1 + r20 * v2
    b1 = r01 * v0 + r11 * v1 + r21 * v2
    b2 = r02 * v0 + r12 * v1 + r22 * v2
    if etype == SONAR:  # models.h_sonar
        y[0] = z[0] - pz / r22
        H[0, 2] = 1.0 / r22
        kk = -pz / (r22 * r22)
        H[0, 6] = kk * (-r21)
        H[0, 7] = kk * r20
        return 1, params[_SON] ** 2, True
    if etype == FLOW:  # models.h_flow; heights outside the sensor's range: no information
        c = r22 / pz
        y[0] = z[0] - (-b0 * c + (aux[1] - x[11]))
        y[1] = z[1] - (-b1 * c - (aux[0] - x[10]))
        H[0, 2] = b0 * c / pz
        H[1, 2] = b1 * c / pz
        H[0, 3], H[0, 4], H[0, 5] = -c * r00, -c * r10, -c * r20
        H[1, 3], H[1, 4], H[1, 5] = -c * r01, -c * r11, -c * r21
        H[0, 6] = -c * 0.0 - b0 * (-r21) / pz
        H[0, 7] = -c * (-b2) - b0 * r20 / pz
        H[0, 8] = -c * b1 - b0 * 0.0 / pz
        H[1, 6] = -c * b2 - b1 * (-r21) / pz
        H[1, 7] = -c * 0.0 - b1 * r20 / pz
        H[1, 8] = -c * (-b0) - b1 * 0.0 / pz
        H[0, DBG + 1] = -1.0
        H[1, DBG + 0] = 1.0
        d = pz / r22
        return 2, (params[_FLOW] * z[2]) ** 2, params[_FMIN] <= d <= params[_FMAX]
    if etype == MAG:  # models.h_heading and models.heading_from_mag
        psi = math.atan2(r10, r00)
        n = r00 * r00 + r10 * r10
        H[0, 7] = (-r00 * r12 + r10 * r02) / n
        H[0, 8] = (r00 * r11 - r10 * r01) / n
        c, s = math.cos(psi), math.sin(psi)
        m0 = r00 * z[0] + r01 * z[1] + r02 * z[2]
        m1 = r10 * z[0] + r11 * z[1] + r12 * z[2]
        mlx = c * m0 + s * m1
        mly = -s * m0 + c * m1
        psi_m = wrap_angle(params[_DECL] - math.atan2(mly, mlx))
        horiz = math.sqrt(mlx * mlx + mly * mly)
        y[0] = wrap_angle(psi_m - psi)
        s = params[_MAG] / max(horiz, 1e-12)
        return 1, s * s, horiz > 0.0
    if etype == POSITION or etype == FAKE_POSITION:  # models.h_position_xy
        # no horizontal aiding: the last known position held with a large noise (EKF2's
        # "fake position"), which bounds the velocity and keeps the tilt observable;
        # z[2] > 0: the event's own sigma (EKF2's smaller one on the ground)
        y[0] = z[0] - x[0]
        y[1] = z[1] - x[1]
        H[0, 0] = 1.0
        H[1, 1] = 1.0
        r = params[_POS] ** 2 if etype == POSITION else \
            (z[2] if z[2] > 0.0 else params[_NOAID]) ** 2
        return 2, r, True
    if etype == POSITION_Z or etype == BARO:  # models.h_height
        # baro: z[0] the barometric height with the offset removed, z[1] the offset's variance
        y[0] = z[0] - pz
        H[0, 2] = 1.0
        return 1, params[_POSZ] ** 2 if etype == POSITION_Z else params[_BARO] ** 2 + z[1], True
    if etype == MAG_VECTOR:  # models.h_mag_vector: h = R^T m_W, H = [h]x on the attitude
        w0, w1, w2 = params[_MW0], params[_MW1], params[_MW2]
        h0 = r00 * w0 + r10 * w1 + r20 * w2
        h1 = r01 * w0 + r11 * w1 + r21 * w2
        h2 = r02 * w0 + r12 * w1 + r22 * w2
        y[0], y[1], y[2] = z[0] - h0, z[1] - h1, z[2] - h2
        H[0, 7], H[0, 8] = -h2, h1
        H[1, 6], H[1, 8] = h2, -h0
        H[2, 6], H[2, 7] = -h1, h0
        return 3, params[_MAG] ** 2, w0 * w0 + w1 * w1 + w2 * w2 > 0.0
    if etype == DRAG:  # models.h_drag
        # with a coefficient, and not where position fixes aid (z[2] < 0: those events only
        # learn the model); the events exist only in flight (events.build_events)
        kd = params[_DRAGK]
        y[0] = z[0] - params[_DRAGCX] - (-kd * b0 + x[13])
        y[1] = z[1] - params[_DRAGCY] - (-kd * b1 + x[14])
        H[0, 3], H[0, 4], H[0, 5] = -kd * r00, -kd * r10, -kd * r20
        H[1, 3], H[1, 4], H[1, 5] = -kd * r01, -kd * r11, -kd * r21
        H[0, 6], H[0, 7], H[0, 8] = -kd * 0.0, -kd * (-b2), -kd * b1
        H[1, 6], H[1, 7], H[1, 8] = -kd * b2, -kd * 0.0, -kd * (-b0)
        H[0, DBA] = 1.0
        H[1, DBA + 1] = 1.0
        # z[2]: the window's vibration factor
        return 2, (params[_DRAG] * z[2]) ** 2, kd > 0.0 and z[2] > 0.0
    if etype == GNSS or etype == GNSS_Z:  # models.h_gnss: p + R l, H = [I, -R [l]x]
        l0, l1, l2 = params[_GLX], params[_GLY], params[_GLZ]
        # rows of R (x0 R[i, 0] + x1 R[i, 1] + x2 R[i, 2] for each row i asked)
        first = 2 if etype == GNSS_Z else 0
        m = 1 if etype == GNSS_Z else 2
        for a in range(m):
            i = first + a
            ri0 = r00 if i == 0 else (r10 if i == 1 else r20)
            ri1 = r01 if i == 0 else (r11 if i == 1 else r21)
            ri2 = r02 if i == 0 else (r12 if i == 1 else r22)
            y[a] = z[a if m == 2 else 0] - (x[i] + (ri0 * l0 + ri1 * l1 + ri2 * l2))
            H[a, i] = 1.0
            H[a, 6] = -(ri0 * 0.0 + ri1 * l2 + ri2 * (-l1))
            H[a, 7] = -(ri0 * (-l2) + ri1 * 0.0 + ri2 * l0)
            H[a, 8] = -(ri0 * l1 + ri1 * (-l0) + ri2 * 0.0)
        # z[0] (GNSS_Z) the antenna's height in W, z[1] the receiver's epv; (GNSS) z[0:2]
        # the antenna's x, y in W, z[2] the receiver's eph
        s = max(params[_GNSV], z[1]) if etype == GNSS_Z else max(params[_GNSH], z[2])
        return m, s * s, True
    if etype == ZUPT:  # models.h_velocity, a zero measurement
        y[0], y[1], y[2] = -v0, -v1, -v2
        H[0, 3], H[1, 4], H[2, 5] = 1.0, 1.0, 1.0
        return 3, params[_ZUPT] ** 2, True
    # LEVEL: models.h_level, (R^T e_z)_xy, a zero measurement; H = [R^T e_z]x on the attitude
    y[0], y[1] = -r20, -r21
    H[0, 6], H[0, 7], H[0, 8] = 0.0, -r22, r21
    H[1, 6], H[1, 7], H[1, 8] = r22, 0.0, -r20
    return 2, params[_LEVEL] ** 2, True


def measurement_twin(x, etype, z, aux, params):
    """Innovation ``y``, Jacobian ``H`` and noise ``r`` (m^2, rad^2, ...; every sensor's noise
    is ``R = r I``) of one event; ok=False if out of range: the readable twin of the kernel
    :func:`_measurement`, written with the models' ``h_*`` functions (plain Python: the filterpy
    reference path calls it; ``tests/test_estimation_kernels.py`` holds the kernel to it)."""
    ok = True
    neg = False  # y = -h (a zero measurement) instead of z - h
    if etype == SONAR:
        h, H = h_sonar(x)
        r = params[_SON] ** 2
    elif etype == FLOW:
        h, H = h_flow(x, aux)
        # heights outside the sensor's working range: no information
        d = h_sonar(x)[0][0]
        ok = params[_FMIN] <= d <= params[_FMAX]
        r = (params[_FLOW] * z[2]) ** 2  # z[2]: the quality's noise factor
    elif etype == MAG:
        h, H = h_heading(x)
        psi_m, horiz = heading_from_mag(x, z, params[_DECL])
        y = np.empty(1)
        y[0] = wrap_angle(psi_m - h[0])
        s = params[_MAG] / max(horiz, 1e-12)
        return y, H, s * s, horiz > 0.0
    elif etype == POSITION or etype == FAKE_POSITION:
        h, H = h_position_xy(x)
        # no horizontal aiding: the last known position held with a large noise (EKF2's
        # "fake position"), which bounds the velocity and keeps the tilt observable;
        # z[2] > 0: the event's own sigma (EKF2's smaller one on the ground)
        r = params[_POS] ** 2 if etype == POSITION else \
            (z[2] if z[2] > 0.0 else params[_NOAID]) ** 2
    elif etype == POSITION_Z or etype == BARO:
        # baro: z[0] the barometric height with the offset removed, z[1] the offset's variance
        h, H = h_height(x)
        r = params[_POSZ] ** 2 if etype == POSITION_Z else params[_BARO] ** 2 + z[1]
    elif etype == MAG_VECTOR:
        mW = np.empty(3)
        mW[0], mW[1], mW[2] = params[_MW0], params[_MW1], params[_MW2]
        h, H = h_mag_vector(x, mW)
        r = params[_MAG] ** 2
        ok = mW[0] * mW[0] + mW[1] * mW[1] + mW[2] * mW[2] > 0.0
    elif etype == DRAG:
        h, H = h_drag(x, params[_DRAGK])
        # with a coefficient, and not where position fixes aid (z[2] < 0: those events only
        # learn the model); the events exist only in flight (events.build_events)
        y = np.empty(2)
        y[0] = z[0] - params[_DRAGCX] - h[0]
        y[1] = z[1] - params[_DRAGCY] - h[1]
        # z[2]: the window's vibration factor
        return y, H, (params[_DRAG] * z[2]) ** 2, params[_DRAGK] > 0.0 and z[2] > 0.0
    elif etype == GNSS or etype == GNSS_Z:
        lever = np.empty(3)
        lever[0], lever[1], lever[2] = params[_GLX], params[_GLY], params[_GLZ]
        h3, H3 = h_gnss(x, lever)
        if etype == GNSS_Z:  # z[0] the antenna's height in W, z[1] the receiver's epv
            y = np.empty(1)
            y[0] = z[0] - h3[2]
            s = max(params[_GNSV], z[1])
            return y, H3[2:3].copy(), s * s, True
        h = h3[0:2].copy()  # z[0:2] the antenna's x, y in W, z[2] the receiver's eph
        H = H3[0:2].copy()
        s = max(params[_GNSH], z[2])
        r = s * s
    elif etype == ZUPT:
        h, H = h_velocity(x)
        neg = True
        r = params[_ZUPT] ** 2
    else:
        h, H = h_level(x)
        neg = True
        r = params[_LEVEL] ** 2
    m = h.shape[0]
    y = np.empty(m)
    for i in range(m):
        y[i] = -h[i] if neg else z[i] - h[i]
    return y, H, r, ok


@njit(**_PART)
def _quat_step(x, p0, p1, p2):
    """``x[QUAT] <- unit(x[QUAT] * Exp(p))`` in place: ``models.quat_multiply`` of
    ``models.quat_exp(p)`` and ``models._set_unit_quat`` written out on scalars (the same bits).
    A cached kernel of its own: the IMU step and both passes' corrections share one compile."""
    th2 = p0 * p0 + p1 * p1 + p2 * p2
    if th2 < _SMALL * _SMALL:
        b0 = 1.0 - th2 / 8.0
        s = 0.5 - th2 / 48.0
    else:
        th = math.sqrt(th2)
        b0 = math.cos(0.5 * th)
        s = math.sin(0.5 * th) / th
    b1, b2, b3 = s * p0, s * p1, s * p2
    a0, a1, a2, a3 = x[6], x[7], x[8], x[9]
    q0 = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    q1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    q2 = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    q3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    nq = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    x[6], x[7], x[8], x[9] = q0 / nq, q1 / nq, q2 / nq, q3 / nq


@jitable
def _inject(x, dx):
    """``x <- x (+) dx`` in place (:func:`models.inject`, the same bits)."""
    for i in range(6):
        x[i] = x[i] + dx[i]
        x[10 + i] = x[10 + i] + dx[9 + i]
    _quat_step(x, dx[6], dx[7], dx[8])


@jitable
def _skew_into(S, a, b, c):
    """``S <- [(a, b, c)]x`` (3, 3) (:func:`rotation.skew`)."""
    S[0, 0], S[0, 1], S[0, 2] = 0.0, -c, b
    S[1, 0], S[1, 1], S[1, 2] = c, 0.0, -a
    S[2, 0], S[2, 1], S[2, 2] = -b, a, 0.0


@njit(**_PART)
def _predict(x, P, FP, Qd, B, t, gyro, accel, k, q_shock, params):
    """The IMU interval ``[t[k], t[k+1]]`` in place: ``x`` propagated (:func:`models.propagate`
    of :func:`imu_interval`), ``P <- F P F^T + Qd`` (``fastmath_kernels.predict_covariance``;
    ``FP`` holds ``F P`` on return) with the process noise ``Qd`` (:func:`models.process_noise`
    plus ``q_shock``, m^2/s^2, on the velocity). ``B`` (18, 3) is workspace: the Jacobian's
    3x3 blocks R, A = -R [f]x, E = Exp(w dt)^T, J = -dt Jr(w dt), then two scratch blocks.

    The blocks and the models written out on scalars, operation for operation (the same bits):
    one kernel, shared by both passes (cached on its own), without callees that build arrays.
    """
    dt = t[k + 1] - t[k]
    f0 = 0.5 * (accel[k, 0] + accel[k + 1, 0]) - x[13]
    f1 = 0.5 * (accel[k, 1] + accel[k + 1, 1]) - x[14]
    f2 = 0.5 * (accel[k, 2] + accel[k + 1, 2]) - x[15]
    p0 = (0.5 * (gyro[k, 0] + gyro[k + 1, 0]) - x[10]) * dt
    p1 = (0.5 * (gyro[k, 1] + gyro[k + 1, 1]) - x[11]) * dt
    p2 = (0.5 * (gyro[k, 2] + gyro[k + 1, 2]) - x[12]) * dt
    B[0, 0], B[0, 1], B[0, 2], B[1, 0], B[1, 1], B[1, 2], B[2, 0], B[2, 1], B[2, 2] = \
        _rotation(x[6], x[7], x[8], x[9])                    # B[0:3] = R_WB
    _skew_into(B[12:15], f0, f1, f2)
    for i in range(3):  # A = -(R [f]x)
        for j in range(3):
            B[3 + i, j] = -(B[i, 0] * B[12, j] + B[i, 1] * B[13, j]
                           + B[i, 2] * B[14, j])
    _skew_into(B[12:15], p0, p1, p2)  # K = [w dt]x, KK = K K
    for i in range(3):
        for j in range(3):
            B[15 + i, j] = (B[12 + i, 0] * B[12, j] + B[12 + i, 1] * B[13, j]
                          + B[12 + i, 2] * B[14, j])
    th2 = p0 * p0 + p1 * p1 + p2 * p2
    if th2 < _SMALL * _SMALL:  # rotation.so3_exp: I + ea K + eb KK
        ea, eb = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        ea, eb = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    if th2 < 1e-10:  # rotation.so3_right_jacobian: I - ja K + jb KK
        ja, jb = 0.5 - th2 / 24.0, 1.0 / 6.0 - th2 / 120.0
    else:
        th = math.sqrt(th2)
        ja, jb = (1.0 - math.cos(th)) / th2, (th - math.sin(th)) / (th2 * th)
    for i in range(3):
        for j in range(3):
            d = 1.0 if i == j else 0.0
            B[6 + i, j] = d + ea * B[12 + j, i] + eb * B[15 + j, i]
            B[9 + i, j] = -dt * (d + -ja * B[12 + i, j] + jb * B[15 + i, j])
    qa = params[_ANSD] * params[_ANSD]
    for i in range(3):  # models.process_noise, plus the shock
        Qd[i, i] = qa * dt * dt * dt / 3.0
        Qd[i, 3 + i] = qa * dt * dt / 2.0
        Qd[3 + i, i] = qa * dt * dt / 2.0
        Qd[3 + i, 3 + i] = qa * dt + q_shock
        Qd[6 + i, 6 + i] = params[_GNSD] * params[_GNSD] * dt
        Qd[9 + i, 9 + i] = params[_BGRW] * params[_BGRW] * dt
        Qd[12 + i, 12 + i] = params[_BARW] * params[_BARW] * dt
    h = 0.5 * dt * dt  # models.propagate: a = R f - g e_z
    for i in range(3):
        a = B[i, 0] * f0 + B[i, 1] * f1 + B[i, 2] * f2
        if i == 2:
            a -= params[_G]
        x[i] = x[i] + x[3 + i] * dt + h * a
        x[3 + i] = x[3 + i] + a * dt
    _quat_step(x, p0, p1, p2)
    predict_covariance(P, FP, dt, B[3:6], B[0:3], B[6:9], B[9:12], Qd)


@jitable
def _update(x, P, H, y, m, r, gate, may_reject, absolute, PHT, S, SI, K, KS, dx, inhib,
            n_inhib):
    """One measurement (innovation ``y``, Jacobian ``H``, noise ``r I``, ``m`` rows) in place.

    ``P H^T``, ``S = H P H^T + r I``, ``S^-1`` (no BLAS calls) and the NIS ``y^T S^-1 y``
    against ``gate``: over it and ``may_reject``, nothing changes; over it for an ``absolute``
    sensor (re-acquisition after a run of rejections: the filter, not the sensor, is off), the
    position/velocity block is inflated (``D P D``, ``D = sqrt(nis/gate)`` on 0..5) so that the
    measurement is believed. Then the gain ``K = P H^T S^-1`` and ``dx = K y`` (zero on the
    inhibited bias axes: EKF2's ``clearInhibitedStateKalmanGains``), P's Joseph update and
    ``x <- x (+) dx``. Returns ``(outcome, nis, d)``: REJECTED, USED or FORCED, the NIS of the
    prior, the inflation (1 if none). ``PHT, S, SI, K, KS, dx`` are workspace."""
    nis = 0.0
    d = 1.0
    for attempt in range(2):
        for i in range(NDX):
            for a in range(m):
                s = 0.0
                for j in range(NDX):
                    s += P[i, j] * H[a, j]
                PHT[i, a] = s
        for a in range(m):
            for b in range(m):
                s = 0.0
                for j in range(NDX):
                    s += H[a, j] * PHT[j, b]
                S[a, b] = r + s if a == b else 0.0 + s
        small_inverse_into(S, m, SI)
        if attempt == 1:
            break
        s = 0.0
        for a in range(m):
            for b in range(m):
                s += y[a] * SI[a, b] * y[b]
        nis = s
        if nis > gate and may_reject:
            return REJECTED, nis, d
        if not (nis > gate and absolute):
            break
        d = math.sqrt(nis / gate)
        _inflate_pv(P, d)
    for i in range(NDX):
        dx[i] = 0.0
        for a in range(m):
            s = 0.0
            for b in range(m):
                s += PHT[i, b] * SI[b, a]
            K[i, a] = s
            dx[i] += s * y[a]
    if n_inhib:
        for i in range(3):
            if inhib[i]:
                for a in range(m):
                    K[DBA + i, a] = 0.0
                dx[DBA + i] = 0.0
    joseph_update(P, PHT, K, S, m, KS)
    _inject(x, dx)
    return (USED if nis <= gate else FORCED), nis, d


@njit(**_PART)
def _inflate_pv(P, d):
    """``P <- D P D`` with ``D = d`` on the position and velocity error states, 1 elsewhere
    (a cached kernel of its own: both passes share one compile)."""
    for i in range(NDX):
        for j in range(NDX):
            if i < 6:
                P[i, j] *= d
            if j < 6:
                P[i, j] *= d


@jitable
def _fake_position_time(t, ev_k, ev_type, ev_z, e, k, t_fake):
    """``t[k]`` if an in-flight fake-position event (``z[2] <= 0``: the in-air noise) is at
    step ``k`` (events from ``e``), else ``t_fake`` (the time of the last one)."""
    while e < ev_k.shape[0] and ev_k[e] == k:
        if ev_type[e] == FAKE_POSITION and ev_z[e, 2] <= 0.0:
            return t[k]
        e += 1
    return t_fake


@jitable
def _bias_inhibit(x, P, inhib, ba_var, fake_in_air):
    """EKF2's ``updateIMUBiasInhibit`` for the fake position: in flight without horizontal
    aiding an accelerometer-bias axis more than 15 deg off the vertical is not observable and
    is inhibited (``inhib[i]``; its variance kept in ``ba_var``). Returns how many are."""
    if not fake_in_air:
        for i in range(3):
            inhib[i] = False
        return 0
    n = 0
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]  # the bottom row of quat_to_R(q)
    for i in range(3):
        r2i = 2.0 * (qx * qz - qw * qy) if i == 0 else (
            2.0 * (qy * qz + qw * qx) if i == 1 else 1.0 - 2.0 * (qx * qx + qy * qy))
        on = abs(r2i) <= _BIAS_VERTICAL_COS
        if on and not inhib[i]:
            ba_var[i] = P[DBA + i, DBA + i]
        inhib[i] = on
        n += 1 if on else 0
    return n


@jitable
def _uncorrelate_inhibited(P, inhib, ba_var):
    """An inhibited bias axis: its covariances zeroed, its variance held (no process noise),
    as EKF2 does (``P.uncorrelateCovarianceSetVariance``)."""
    for i in range(3):
        if inhib[i]:
            r = DBA + i
            for j in range(NDX):
                P[r, j] = 0.0
                P[j, r] = 0.0
            P[r, r] = ba_var[i]


@jitable
def _zero(Q, u, v):
    """``Q[:, :] = 0``, ``u[:] = 0``, ``v[:] = 0`` in scalar loops (no np.zeros to compile)."""
    for i in range(Q.shape[0]):
        for j in range(Q.shape[1]):
            Q[i, j] = 0.0
    for i in range(u.shape[0]):
        u[i] = 0.0
    for i in range(v.shape[0]):
        v[i] = 0.0


@jitable
def _copy2(dst, src):
    """``dst[:, :] = src`` for equal shapes, in a scalar loop."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@njit(cache=True, nogil=True)
def forward_pass(x, P, t, gyro, accel, q_shock, ev_k, ev_type, ev_z, ev_aux, params, k_start,
                 k_end, e_start, consec, x_hist, P_hist, infl, ev_innov, ev_nis, ev_status):
    """Run the filter over IMU indices ``k_start <= k < k_end`` (resumable, for progress).

    ``x`` (16,), ``P`` (15, 15) are the state at ``k_start - 1`` (or the initial state when
    ``k_start == 0``); ``P`` is updated in place. ``e_start`` is the first event not yet
    processed; ``consec`` (6,) the consecutive rejections per sensor (updated in place);
    ``q_shock`` (N,) extra velocity variance (m^2/s^2) of the interval ending at k (a shock
    the IMU samples cannot follow, e.g. touch-down). Writes ``x_hist[k]``, ``P_hist[k]``
    (after the updates of step k), ``infl[k]`` (the re-acquisition inflation applied at k,
    1 if none) and, per event, the innovation, NIS and outcome. Returns ``(x, P, e)`` (``x`` a
    new array). Every buffer is allocated once, before the loop.
    """
    n_ev = ev_k.shape[0]
    e = e_start
    # np.empty only, of two shape types, zeroed by loops: numba compiles an allocation
    # routine per shape type and kind (np.zeros, np.copy: more); the 2-D buffers are (15, 15)
    # whatever corner is used, the vectors (16,)
    xw = np.empty(NDX + 1)
    for i in range(NDX + 1):  # x updated in place from here on (the caller's x is not)
        xw[i] = x[i]
    x = xw
    FP = np.empty((NDX, NDX))
    Qd = np.empty((NDX, NDX))
    B = np.empty((18, 3))
    H = np.empty((NDX, NDX))    # (3, 15) used
    PHT = np.empty((NDX, NDX))  # (15, 3)
    K = np.empty((NDX, NDX))    # (15, 3)
    KS = np.empty((NDX, NDX))   # (15, 3)
    S = np.empty((NDX, NDX))    # (3, 3)
    SI = np.empty((NDX, NDX))   # (3, 3)
    y = np.empty(NDX + 1)       # (3,)
    dx = np.empty(NDX + 1)      # (15,)
    inhib = np.empty(NDX + 1)   # (3,) 1.0 where inhibited
    ba_var = np.empty(NDX + 1)  # (3,)
    _zero(Qd, inhib, ba_var)
    carry = consec.shape[0] > FAKE_SLOT
    t_fake = consec[FAKE_SLOT] if carry else -np.inf
    for k in range(k_start, k_end):
        t_fake = _fake_position_time(t, ev_k, ev_type, ev_z, e, k, t_fake)
        n_inhib = _bias_inhibit(x, P, inhib, ba_var, t[k] - t_fake <= params[_FAKEW])
        if k > 0:
            _predict(x, P, FP, Qd, B, t, gyro, accel, k - 1, q_shock[k], params)
        if n_inhib:
            _uncorrelate_inhibited(P, inhib, ba_var)
        infl[k] = 1.0
        while e < n_ev and ev_k[e] == k:
            et = ev_type[e]
            m, rv, ok = _measurement(x, et, ev_z[e], ev_aux[e], params, y, H)
            for i in range(m):
                ev_innov[e, i] = y[i]
            if not ok:
                ev_status[e] = OUT_OF_RANGE
                ev_nis[e] = np.nan
                e += 1
                continue
            gate = params[_GATE1] if m == 1 else (params[_GATE2] if m == 2 else params[_GATE3])
            absolute = (et == SONAR or et == POSITION or et == ZUPT or et == POSITION_Z
                        or et == BARO or et == GNSS or et == GNSS_Z)
            outcome, nis, d = _update(x, P, H, y, m, rv, gate, consec[et] < params[_MAXREJ],
                                      absolute, PHT, S, SI, K, KS, dx, inhib, n_inhib)
            ev_nis[e] = nis
            ev_status[e] = outcome
            if outcome == REJECTED:
                consec[et] += 1
            else:
                consec[et] = 0
                infl[k] *= d
            e += 1
        for i in range(NDX + 1):  # x_hist[k] = x, P_hist[k] = P
            x_hist[k, i] = x[i]
        for i in range(NDX):
            for j in range(NDX):
                P_hist[k, i, j] = P[i, j]
    if carry:
        consec[FAKE_SLOT] = t_fake
    return x, P, e


@jitable
def _smoothed_state(xf, xn, xp, CT, C, d, cdx):
    """``xf <- xf (+) C (xn (-) xp)`` in place (:func:`models.difference`, the same bits), with
    ``C = CT^T`` written into ``C``; ``d``, ``cdx`` (15,) workspace."""
    a0, a1, a2, a3 = xp[6], -xp[7], -xp[8], -xp[9]  # conj(q_p) * q_n, models.quat_multiply
    b0, b1, b2, b3 = xn[6], xn[7], xn[8], xn[9]
    w = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    v1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    v2 = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    v3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    sgn = 1.0  # models._quat_log_unit
    if w < 0.0:
        sgn = -1.0
        w = -w
    n = math.sqrt(v1 * v1 + v2 * v2 + v3 * v3)
    kq = 2.0 / w if n < 1e-8 else 2.0 * math.atan2(n, w) / n
    for i in range(6):
        d[i] = xn[i] - xp[i]
        d[9 + i] = xn[10 + i] - xp[10 + i]
    d[6], d[7], d[8] = sgn * kq * v1, sgn * kq * v2, sgn * kq * v3
    for i in range(NDX):
        s = 0.0
        for j in range(NDX):
            C[i, j] = CT[j, i]
            s += CT[j, i] * d[j]
        cdx[i] = s
    _inject(xf, cdx)


@njit(cache=True, nogil=True)
def backward_pass(t, gyro, accel, q_shock, params, x_hist, P_hist, infl, k_hi, k_lo):
    """RTS backward pass over ``k_hi > k >= k_lo`` in place (resumable, for progress).

    On entry ``x_hist[k_hi]``, ``P_hist[k_hi]`` hold the smoothed state there and rows below
    it the filtered ones; each step ``k`` re-predicts ``k -> k+1`` from the filtered state
    exactly as the forward pass did, gains ``C = P+ F^T (P-)^-1`` and overwrites row ``k`` with
    ``x+ (+) C (xs_{k+1} (-) x-)``, ``P+ + C (Ps_{k+1} - P-) C^T``. A re-acquisition
    inflation ``infl[k+1]`` of the forward pass counts as process noise: ``P- <- D P- D``.
    """
    FP = np.empty((NDX, NDX))
    Pp = np.empty((NDX, NDX))
    CT = np.empty((NDX, NDX))
    L = np.empty((NDX, NDX))
    D = np.empty((NDX, NDX))
    CD = np.empty((NDX, NDX))
    Pf = np.empty((NDX, NDX))
    C = np.empty((NDX, NDX))
    Qd = np.empty((NDX, NDX))
    B = np.empty((18, 3))
    xf = np.empty(NDX + 1)  # (16,) vectors, np.empty only (forward_pass)
    xp = np.empty(NDX + 1)
    d = np.empty(NDX + 1)
    cdx = np.empty(NDX + 1)
    _zero(Qd, d, cdx)
    for k in range(k_hi - 1, k_lo - 1, -1):
        for i in range(NDX + 1):
            xf[i] = x_hist[k, i]
            xp[i] = x_hist[k, i]
        for i in range(NDX):
            for j in range(NDX):
                Pf[i, j] = P_hist[k, i, j]
                Pp[i, j] = P_hist[k, i, j]
        _predict(xp, Pp, FP, Qd, B, t, gyro, accel, k, q_shock[k + 1], params)
        if infl[k + 1] != 1.0:
            _inflate_pv(Pp, infl[k + 1])
        _copy2(CT, FP)
        if not cholesky_solve_inplace(Pp, CT, L):  # C^T = Pp^-1 F Pf
            _copy2(CT, FP)
            _copy2(D, Pp)
            lu_solve_inplace(D, CT)
        _smoothed_state(xf, x_hist[k + 1], xp, CT, C, d, cdx)
        for i in range(NDX + 1):
            x_hist[k, i] = xf[i]
        for i in range(NDX):
            for j in range(NDX):
                D[i, j] = P_hist[k + 1, i, j] - Pp[i, j]
        sym_sandwich(Pf, C, D, CD, P_hist[k])


def kernels(*, measurement: bool = True, forward: bool = True, smooth: bool = True) -> list:
    """The compiled kernels of a run of the EKF, each with the one signature the passes and
    :mod:`estimation._smoother` call it with (``jit.Kernel``, for ``jit.compile_ahead``;
    ``tests/test_jit.py`` checks that a run compiles these signatures and no others): the
    measurement model, the forward and the backward pass (both compile the IMU step
    :func:`_predict` they share, cached on its own: whichever process compiles it first)."""
    from numba import types as nt

    from taqs.jit import Kernel

    f1, f2, f3 = (nt.Array(nt.float64, d, "C") for d in (1, 2, 3))
    i1, i = nt.Array(nt.int64, 1, "C"), nt.int64
    out = [Kernel("estimation.measurement", _measurement, (f1, i, f1, f1, f1, f1, f2))
           ] if measurement else []
    if forward:
        out.append(Kernel("estimation.forward_pass", forward_pass,
                          (f1, f2, f1, f2, f2, f1, i1, i1, f2, f2, f1, i, i, i, f1, f2, f3, f1,
                           f2, f1, i1)))
    if smooth:
        out.append(Kernel("estimation.backward_pass", backward_pass,
                          (f1, f2, f2, f1, f1, f2, f3, f1, i, i)))
    return out

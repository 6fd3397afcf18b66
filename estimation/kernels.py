"""The compiled hot loops: the error-state EKF forward pass and the RTS backward pass.

Both follow, operation for operation, the filterpy reference in :mod:`estimation.reference`
(``tests/test_estimation_equivalence.py`` holds them to 1e-9). The event arrays come from
:mod:`estimation.events`; ``params`` is :func:`pack_params` of the config.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from estimation.models import (NDX, difference, h_flow, h_heading, h_level, h_position_xy,
                               h_sonar, h_velocity, heading_from_mag, inject, process_noise, propagate,
                               propagation_jacobian, wrap_angle)

__all__ = ["SONAR", "FLOW", "MAG", "POSITION", "ZUPT", "LEVEL", "SENSOR_NAMES", "SENSOR_DOF",
           "USED", "REJECTED", "OUT_OF_RANGE", "FORCED", "pack_params", "forward_pass",
           "backward_pass", "imu_interval"]

# event types (the order is the processing order within one IMU step)
SONAR, FLOW, MAG, POSITION, ZUPT, LEVEL = 0, 1, 2, 3, 4, 5
SENSOR_NAMES = ("sonar", "flow", "mag", "position", "zupt", "level")
SENSOR_DOF = (1, 2, 1, 2, 3, 2)
# event outcomes
USED, REJECTED, OUT_OF_RANGE, FORCED = 0, 1, 2, 3

# params layout
_G, _ANSD, _GNSD, _BARW, _BGRW, _SON, _FLOW, _FMIN, _FMAX, _MAG, _POS, _ZUPT, _DECL, \
    _GATE1, _GATE2, _MAXREJ, _LEVEL, _GATE3 = range(18)
N_PARAMS = 18


def pack_params(cfg, declination_rad: float) -> np.ndarray:
    """The config as the float array the kernels read (see the ``_G ...`` layout)."""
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
    return p


def gate_index(dof: int) -> int:
    """Index in the packed parameters of the NIS gate of a ``dof``-dimensional measurement."""
    return {1: _GATE1, 2: _GATE2, 3: _GATE3}[dof]


@njit(cache=True)
def imu_interval(t: np.ndarray, gyro: np.ndarray, accel: np.ndarray, k: int):
    """IMU input of the interval [t[k], t[k+1]]: the mean of its two end samples, and dt."""
    return 0.5 * (gyro[k] + gyro[k + 1]), 0.5 * (accel[k] + accel[k + 1]), t[k + 1] - t[k]


@njit(cache=True)
def _measurement(x, etype, z, aux, params):
    """Innovation ``y``, Jacobian ``H``, noise ``Rm`` of one event; ok=False if out of range."""
    if etype == SONAR:
        h, H = h_sonar(x)
        y = np.empty(1)
        y[0] = z[0] - h[0]
        Rm = np.full((1, 1), params[_SON] ** 2)
        return y, H, Rm, True
    if etype == FLOW:
        h, H = h_flow(x, aux)
        # heights outside the sensor's working range: no information
        d = h_sonar(x)[0][0]
        ok = params[_FMIN] <= d <= params[_FMAX]
        y = z[0:2] - h
        Rm = np.eye(2) * params[_FLOW] ** 2
        return y, H, Rm, ok
    if etype == MAG:
        h, H = h_heading(x)
        psi_m, horiz = heading_from_mag(x, z, params[_DECL])
        y = np.empty(1)
        y[0] = wrap_angle(psi_m - h[0])
        s = params[_MAG] / max(horiz, 1e-12)
        Rm = np.full((1, 1), s * s)
        return y, H, Rm, horiz > 0.0
    if etype == POSITION:
        h, H = h_position_xy(x)
        y = z[0:2] - h
        Rm = np.eye(2) * params[_POS] ** 2
        return y, H, Rm, True
    if etype == ZUPT:
        h, H = h_velocity(x)
        y = -h
        Rm = np.eye(3) * params[_ZUPT] ** 2
        return y, H, Rm, True
    h, H = h_level(x)
    y = -h
    Rm = np.eye(2) * params[_LEVEL] ** 2
    return y, H, Rm, True


@njit(cache=True)
def forward_pass(x, P, t, gyro, accel, ev_k, ev_type, ev_z, ev_aux, params, k_start, k_end,
                 e_start, consec, x_hist, P_hist, ev_innov, ev_nis, ev_status):
    """Run the filter over IMU indices ``k_start <= k < k_end`` (resumable, for progress).

    ``x`` (16,), ``P`` (15, 15) are the state at ``k_start - 1`` (or the initial state when
    ``k_start == 0``); ``e_start`` the first event not yet processed; ``consec`` (5,) the
    consecutive rejections per sensor (updated in place). Writes ``x_hist[k]``, ``P_hist[k]``
    (after the updates of step k) and, per event, the innovation, NIS and outcome. Returns
    ``(x, P, e)`` to resume from.
    """
    n_ev = ev_k.shape[0]
    e = e_start
    eye = np.eye(NDX)
    for k in range(k_start, k_end):
        if k > 0:
            gm, am, dt = imu_interval(t, gyro, accel, k - 1)
            F = propagation_jacobian(x, gm, am, dt)
            Qd = process_noise(dt, params[_ANSD], params[_GNSD], params[_BARW], params[_BGRW])
            x = propagate(x, gm, am, dt, params[_G])
            P = F @ P @ F.T + Qd
        while e < n_ev and ev_k[e] == k:
            et = ev_type[e]
            y, H, Rm, ok = _measurement(x, et, ev_z[e], ev_aux[e], params)
            m = y.shape[0]
            for i in range(m):
                ev_innov[e, i] = y[i]
            if not ok:
                ev_status[e] = OUT_OF_RANGE
                ev_nis[e] = np.nan
                e += 1
                continue
            PHT = P @ H.T
            S = H @ PHT + Rm
            SI = np.linalg.inv(S)
            nis = y @ SI @ y
            ev_nis[e] = nis
            gate = params[_GATE1] if m == 1 else (params[_GATE2] if m == 2 else params[_GATE3])
            if nis > gate and consec[et] < params[_MAXREJ]:
                consec[et] += 1
                ev_status[e] = REJECTED
                e += 1
                continue
            ev_status[e] = USED if nis <= gate else FORCED
            consec[et] = 0
            K = PHT @ SI
            dx = K @ y
            IKH = eye - K @ H
            P = IKH @ P @ IKH.T + K @ Rm @ K.T
            x = inject(x, dx)
            e += 1
        x_hist[k] = x
        P_hist[k] = P
    return x, P, e


@njit(cache=True)
def backward_pass(t, gyro, accel, params, x_hist, P_hist, k_hi, k_lo):
    """RTS backward pass over ``k_hi > k >= k_lo`` in place (resumable, for progress).

    On entry ``x_hist[k_hi]``, ``P_hist[k_hi]`` hold the smoothed state there and rows below
    it the filtered ones; each step ``k`` re-predicts ``k -> k+1`` from the filtered state
    exactly as the forward pass did, gains ``C = P+ F^T (P-)^-1`` and overwrites row ``k`` with
    ``x+ (+) C (xs_{k+1} (-) x-)``, ``P+ + C (Ps_{k+1} - P-) C^T``.
    """
    for k in range(k_hi - 1, k_lo - 1, -1):
        xf = x_hist[k].copy()
        Pf = P_hist[k].copy()
        gm, am, dt = imu_interval(t, gyro, accel, k)
        F = propagation_jacobian(xf, gm, am, dt)
        Qd = process_noise(dt, params[_ANSD], params[_GNSD], params[_BARW], params[_BGRW])
        xp = propagate(xf, gm, am, dt, params[_G])
        FP = F @ Pf
        Pp = FP @ F.T + Qd
        CT = np.linalg.solve(Pp, FP)  # Pp symmetric: C^T = Pp^-1 F Pf
        C = CT.T
        dx = difference(x_hist[k + 1], xp)
        x_hist[k] = inject(xf, C @ dx)
        Ps = Pf + C @ (P_hist[k + 1] - Pp) @ CT
        P_hist[k] = 0.5 * (Ps + Ps.T)



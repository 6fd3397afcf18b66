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

from taqs.estimation._fastmath_kernels import (
    cholesky_solve_inplace, joseph_update, lu_solve_inplace, predict_covariance, small_inverse,
    sym_sandwich,
)
from taqs.estimation._models import (
    DBA, NDX, QUAT, difference, h_drag, h_flow, h_gnss, h_heading, h_height, h_level,
    h_mag_vector, h_position_xy, h_sonar, h_velocity, heading_from_mag, inject, propagate,
    wrap_angle,
)
from taqs.estimation._rotation import _mm3, quat_to_R, skew, so3_exp, so3_right_jacobian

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
def _measurement(x, etype, z, aux, params):
    """Innovation ``y``, Jacobian ``H`` and noise ``r`` (m^2, rad^2, ...; every sensor's noise
    is ``R = r I``) of one event; ok=False if out of range. Scalar loops, one function: each
    compiled callee costs numba a fixed time on the first run."""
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


@jitable
def _pht_s(P, H, r):
    """``P H^T`` (15, m) and ``S = H P H^T + r I`` (m, m) without BLAS calls."""
    m = H.shape[0]
    PHT = np.empty((NDX, m))
    for i in range(NDX):
        for a in range(m):
            s = 0.0
            for j in range(NDX):
                s += P[i, j] * H[a, j]
            PHT[i, a] = s
    S = np.empty((m, m))
    for a in range(m):
        for b in range(m):
            s = 0.0
            for j in range(NDX):
                s += H[a, j] * PHT[j, b]
            S[a, b] = r + s if a == b else 0.0 + s
    return PHT, S


@jitable
def _quad(y, SI):
    m = y.shape[0]
    s = 0.0
    for a in range(m):
        for b in range(m):
            s += y[a] * SI[a, b] * y[b]
    return s


@jitable
def _gain(PHT, SI, y):
    """``K = P H^T S^-1`` and ``dx = K y``."""
    m = y.shape[0]
    K = np.empty((NDX, m))
    dx = np.zeros(NDX)
    for i in range(NDX):
        for a in range(m):
            s = 0.0
            for b in range(m):
                s += PHT[i, b] * SI[b, a]
            K[i, a] = s
            dx[i] += s * y[a]
    return K, dx


@jitable
def _inflate_pv(P, d):
    """``P <- D P D`` with ``D = d`` on the position and velocity error states, 1 elsewhere."""
    for i in range(NDX):
        for j in range(NDX):
            if i < 6:
                P[i, j] *= d
            if j < 6:
                P[i, j] *= d


@jitable
def _fill_process_noise(Qd, dt, params, q_shock):
    qa = params[_ANSD] * params[_ANSD]
    for i in range(3):
        Qd[i, i] = qa * dt * dt * dt / 3.0
        Qd[i, 3 + i] = qa * dt * dt / 2.0
        Qd[3 + i, i] = qa * dt * dt / 2.0
        Qd[3 + i, 3 + i] = qa * dt + q_shock
        Qd[6 + i, 6 + i] = params[_GNSD] * params[_GNSD] * dt
        Qd[9 + i, 9 + i] = params[_BGRW] * params[_BGRW] * dt
        Qd[12 + i, 12 + i] = params[_BARW] * params[_BARW] * dt


@njit(**_PART)
def _blocks(x, gm, am, dt):
    """The blocks of the propagation Jacobian at ``x``: R, A = -R [f]x, E, J."""
    R = quat_to_R(x[QUAT])
    f = np.empty(3)
    wdt = np.empty(3)
    for i in range(3):
        f[i] = am[i] - x[13 + i]
        wdt[i] = (gm[i] - x[10 + i]) * dt
    A = _mm3(R, skew(f))
    Ex = so3_exp(wdt)
    J = so3_right_jacobian(wdt)
    E = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            A[i, j] = -A[i, j]
            E[i, j] = Ex[j, i]
            J[i, j] = -dt * J[i, j]
    return R, A, E, J


# Shared by both passes, or big: compiled kernels of their own (cached), not inlined building
# blocks, so that a second process (jit.compile_ahead) can compile one pass while this one
# compiles the other, and whichever compiles a shared one first caches it for the other.
# The machine code is the same: the callee's code is linked into the pass and inlined there.
# (No C-callable wrapper: nothing calls them through one.)
_propagate = njit(**_PART)(propagate)
_predict_covariance = njit(**_PART)(predict_covariance)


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
    R = quat_to_R(x[QUAT])
    for i in range(3):
        on = abs(R[2, i]) <= _BIAS_VERTICAL_COS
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
def _store(x_hist, P_hist, k, x, P):
    """``x_hist[k] = x``, ``P_hist[k] = P`` in scalar loops (no broadcast-error code)."""
    for i in range(NDX + 1):
        x_hist[k, i] = x[i]
    for i in range(NDX):
        for j in range(NDX):
            P_hist[k, i, j] = P[i, j]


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
    1 if none) and, per event, the innovation, NIS and outcome. Returns ``(x, P, e)``.
    """
    n_ev = ev_k.shape[0]
    e = e_start
    FP = np.empty((NDX, NDX))
    Qd = np.zeros((NDX, NDX))
    carry = consec.shape[0] > FAKE_SLOT
    t_fake = consec[FAKE_SLOT] if carry else -np.inf
    inhib = np.zeros(3, dtype=np.bool_)
    ba_var = np.zeros(3)
    for k in range(k_start, k_end):
        t_fake = _fake_position_time(t, ev_k, ev_type, ev_z, e, k, t_fake)
        n_inhib = _bias_inhibit(x, P, inhib, ba_var, t[k] - t_fake <= params[_FAKEW])
        if k > 0:
            gm, am, dt = imu_interval(t, gyro, accel, k - 1)
            R, A, E, J = _blocks(x, gm, am, dt)
            _fill_process_noise(Qd, dt, params, q_shock[k])
            x = _propagate(x, gm, am, dt, params[_G])
            _predict_covariance(P, FP, dt, A, R, E, J, Qd)
        if n_inhib:
            _uncorrelate_inhibited(P, inhib, ba_var)
        infl[k] = 1.0
        while e < n_ev and ev_k[e] == k:
            et = ev_type[e]
            y, H, rv, ok = _measurement(x, et, ev_z[e], ev_aux[e], params)
            m = y.shape[0]
            for i in range(m):
                ev_innov[e, i] = y[i]
            if not ok:
                ev_status[e] = OUT_OF_RANGE
                ev_nis[e] = np.nan
                e += 1
                continue
            PHT, S = _pht_s(P, H, rv)
            SI = small_inverse(S)
            nis = _quad(y, SI)
            ev_nis[e] = nis
            gate = params[_GATE1] if m == 1 else (params[_GATE2] if m == 2 else params[_GATE3])
            if nis > gate and consec[et] < params[_MAXREJ]:
                consec[et] += 1
                ev_status[e] = REJECTED
                e += 1
                continue
            ev_status[e] = USED if nis <= gate else FORCED
            consec[et] = 0
            if nis > gate and (et == SONAR or et == POSITION or et == ZUPT or et == POSITION_Z
                               or et == BARO or et == GNSS or et == GNSS_Z):
                # re-acquisition after a run of rejections of an absolute sensor: the filter,
                # not the sensor, is off.
                # Inflate the position/velocity block (D P D, D = sqrt(nis/gate) on 0..5)
                # so that the measurement is believed, then update as usual.
                d = math.sqrt(nis / gate)
                _inflate_pv(P, d)
                infl[k] *= d
                PHT, S = _pht_s(P, H, rv)
                SI = small_inverse(S)
            K, dx = _gain(PHT, SI, y)
            if n_inhib:  # EKF2's clearInhibitedStateKalmanGains
                for i in range(3):
                    if inhib[i]:
                        for a in range(m):
                            K[DBA + i, a] = 0.0
                        dx[DBA + i] = 0.0
            joseph_update(P, PHT, K, S)
            x = inject(x, dx)
            e += 1
        _store(x_hist, P_hist, k, x, P)
    if carry:
        consec[FAKE_SLOT] = t_fake
    return x, P, e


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
    L = np.zeros((NDX, NDX))
    D = np.empty((NDX, NDX))
    CD = np.empty((NDX, NDX))
    Pf = np.empty((NDX, NDX))
    C = np.empty((NDX, NDX))
    Qd = np.zeros((NDX, NDX))
    cdx = np.empty(NDX)
    for k in range(k_hi - 1, k_lo - 1, -1):
        xf = x_hist[k].copy()
        _copy2(Pf, P_hist[k])
        gm, am, dt = imu_interval(t, gyro, accel, k)
        R, A, E, J = _blocks(xf, gm, am, dt)
        _fill_process_noise(Qd, dt, params, q_shock[k + 1])
        xp = _propagate(xf, gm, am, dt, params[_G])
        _copy2(Pp, Pf)
        _predict_covariance(Pp, FP, dt, A, R, E, J, Qd)  # Pp = F Pf F^T + Q, FP = F Pf
        if infl[k + 1] != 1.0:
            _inflate_pv(Pp, infl[k + 1])
        _copy2(CT, FP)
        if not cholesky_solve_inplace(Pp, CT, L):  # C^T = Pp^-1 F Pf
            _copy2(CT, FP)
            lu_solve_inplace(Pp.copy(), CT)
        dx = difference(x_hist[k + 1], xp)
        for i in range(NDX):
            s = 0.0
            for j in range(NDX):
                C[i, j] = CT[j, i]
                s += CT[j, i] * dx[j]
            cdx[i] = s
        xs = inject(xf, cdx)
        for i in range(NDX + 1):
            x_hist[k, i] = xs[i]
        for i in range(NDX):
            for j in range(NDX):
                D[i, j] = P_hist[k + 1, i, j] - Pp[i, j]
        sym_sandwich(Pf, C, D, CD, P_hist[k])


def kernels(*, measurement: bool = True, forward: bool = True, smooth: bool = True) -> list:
    """The compiled kernels of a run of the EKF, each with the one signature the passes and
    :mod:`estimation._smoother` call it with (``jit.Kernel``, for ``jit.compile_ahead``;
    ``tests/test_jit.py`` checks that a run compiles these signatures and no others): the
    measurement model (the forward pass's biggest part), the forward and the backward pass."""
    from numba import types as nt

    from taqs.jit import Kernel

    f1, f2, f3 = (nt.Array(nt.float64, d, "C") for d in (1, 2, 3))
    i1, i = nt.Array(nt.int64, 1, "C"), nt.int64
    out = [Kernel("estimation.measurement", _measurement, (f1, i, f1, f1, f1))] if measurement else []
    if forward:
        out.append(Kernel("estimation.forward_pass", forward_pass,
                          (f1, f2, f1, f2, f2, f1, i1, i1, f2, f2, f1, i, i, i, f1, f2, f3, f1,
                           f2, f1, i1)))
    if smooth:
        out.append(Kernel("estimation.backward_pass", backward_pass,
                          (f1, f2, f2, f1, f1, f2, f3, f1, i, i)))
    return out

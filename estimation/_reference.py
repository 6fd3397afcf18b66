"""The reference path: the same filter as :mod:`estimation.kernels`, on filterpy's machinery.

:class:`ErrorStateEkf` holds the nominal state and wraps a
:class:`filterpy.kalman.ExtendedKalmanFilter` whose ``x`` is the error state (zero between
steps): ``predict()`` with the propagation Jacobian as ``F``, ``update()`` with the measurement
Jacobian, ``residual=`` wrapping the heading innovation, and filterpy's Joseph-form covariance
update; the error is then injected into the nominal state and reset. It is the readable
statement of the algorithm and the baseline of ``benchmarks/bench_ekf.py``; the compiled
kernels must agree with it to 1e-9.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from taqs.estimation import _kernels as kn
from taqs.estimation import _models as md

__all__ = ["ErrorStateEkf", "backward_reference", "forward_reference"]

_propagate = md.propagate.py_func
_jac = md.propagation_jacobian.py_func
_qd = md.process_noise.py_func
_inject = md.inject.py_func
_difference = md.difference.py_func
_wrap = md.wrap_angle.py_func
_measurement = kn.measurement_twin


def _angle_residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([_wrap(float(a[0] - b[0]))])


def _plain_residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a - b


class ErrorStateEkf:
    """Multiplicative (error-state) EKF on filterpy, one IMU step or measurement at a time.

    Parameters
    ----------
    x0 : (16,) initial nominal state (``estimation.models`` layout).
    P0 : (15, 15) initial error covariance.
    params : packed parameters (:func:`estimation._kernels.pack_params`).
    """

    def __init__(self, x0: np.ndarray, P0: np.ndarray, params: np.ndarray) -> None:
        self.x = np.array(x0, dtype=float)
        self.params = params
        self.kf = ExtendedKalmanFilter(dim_x=md.NDX, dim_z=1)
        self.kf.x = np.zeros(md.NDX)
        self.kf.P = np.array(P0, dtype=float)
        self.consec = np.zeros(len(kn.SENSOR_NAMES))
        self.inflation = 1.0  #: product of the re-acquisition inflations since reset
        self.inhib = np.zeros(3, dtype=bool)  #: accelerometer-bias axes inhibited (EKF2)
        self.ba_var = np.zeros(3)             #: their held variances

    def inhibit_biases(self, fake_in_air: bool) -> None:
        """EKF2's ``updateIMUBiasInhibit`` under fake position (``kernels._bias_inhibit``)."""
        kn._bias_inhibit.py_func(self.x, self.kf.P, self.inhib, self.ba_var, fake_in_air)

    @property
    def P(self) -> np.ndarray:
        return self.kf.P

    def predict(self, gyro: np.ndarray, accel: np.ndarray, dt: float, q_shock: float = 0.0) -> None:
        """Propagate over one IMU interval (``gyro`` rad/s B, ``accel`` m/s^2 B, ``dt`` s;
        ``q_shock`` extra velocity variance, m^2/s^2)."""
        p = self.params
        self.kf.F = _jac(self.x, gyro, accel, dt)
        self.kf.Q = _qd(dt, p[kn._ANSD], p[kn._GNSD], p[kn._BARW], p[kn._BGRW])
        self.kf.Q[md.E_VEL, md.E_VEL] += q_shock * np.eye(3)
        self.x = _propagate(self.x, gyro, accel, dt, p[kn._G])
        self.kf.x = np.zeros(md.NDX)
        self.kf.predict()
        if self.inhib.any():
            kn._uncorrelate_inhibited.py_func(self.kf.P, self.inhib, self.ba_var)

    def update(self, kind: int, z: np.ndarray, aux: np.ndarray) -> tuple[np.ndarray, float, int]:
        """Fuse one measurement event; returns ``(innovation, nis, outcome)``."""
        y, H, r, ok = _measurement(self.x, kind, z, aux, self.params)
        Rm = r * np.eye(y.shape[0])
        if not ok:
            return y, np.nan, kn.OUT_OF_RANGE
        P = self.kf.P
        S = H @ P @ H.T + Rm
        nis = float(y @ np.linalg.inv(S) @ y)
        m = y.shape[0]
        gate = self.params[kn.gate_index(m)]
        if nis > gate and self.consec[kind] < self.params[kn._MAXREJ]:
            self.consec[kind] += 1
            return y, nis, kn.REJECTED
        outcome = kn.USED if nis <= gate else kn.FORCED
        self.consec[kind] = 0
        if nis > gate and kind in kn.ABSOLUTE:  # re-acquisition: inflate the position/velocity block, D P D
            D = np.ones(md.NDX)
            D[:6] = np.sqrt(nis / gate)
            self.kf.P = self.kf.P * D[:, None] * D[None, :]
            self.inflation *= D[0]
        if self.inhib.any():  # inhibited bias axes: their gains zeroed, then Joseph's form
            K = self.kf.P @ H.T @ np.linalg.inv(H @ self.kf.P @ H.T + Rm)
            K[md.DBA:md.DBA + 3][self.inhib] = 0.0
            IKH = np.eye(md.NDX) - K @ H
            self.kf.P = IKH @ self.kf.P @ IKH.T + K @ Rm @ K.T
            self.x = _inject(self.x, K @ y)
            return y, nis, outcome
        self.kf.dim_z = m
        if kind == kn.MAG:  # a heading: filterpy's residual= wraps z - h(x) to [-pi, pi)
            zz = np.array([md.heading_from_mag.py_func(self.x, z, self.params[kn._DECL])[0]])
            hx = md.h_heading.py_func(self.x)[0]
        else:
            zz = np.zeros(m) if kind in (kn.ZUPT, kn.LEVEL) else np.array(z[:m], dtype=float)
            hx = zz - y
        self.kf.x = np.zeros(md.NDX)
        self.kf.update(zz, HJacobian=lambda _x: H, Hx=lambda _x: hx, R=Rm,
                       residual=_angle_residual if kind == kn.MAG else _plain_residual)
        self.x = _inject(self.x, self.kf.x)
        self.kf.x = np.zeros(md.NDX)
        return y, nis, outcome


def forward_reference(x0, P0, t, gyro, accel, q_shock, ev_k, ev_type, ev_z, ev_aux, params):
    """The forward pass on :class:`ErrorStateEkf`; the same outputs as the compiled kernel:
    ``(x_hist, P_hist, inflation, innovations, nis, status)``."""
    n, m = t.size, ev_k.size
    infl = np.ones(n)
    x_hist = np.empty((n, md.NX))
    P_hist = np.empty((n, md.NDX, md.NDX))
    innov = np.full((m, 3), np.nan)
    nis = np.full(m, np.nan)
    status = np.zeros(m, np.int64)
    ekf = ErrorStateEkf(x0, P0, params)
    e = 0
    t_fake = -np.inf
    for k in range(n):
        t_fake = kn._fake_position_time.py_func(t, ev_k, ev_type, ev_z, e, k, t_fake)
        ekf.inhibit_biases(bool(t[k] - t_fake <= params[kn._FAKEW]))
        if k > 0:
            ekf.predict(*kn.imu_interval.py_func(t, gyro, accel, k - 1), q_shock=q_shock[k])
        ekf.inflation = 1.0
        while e < m and ev_k[e] == k:
            y, s, o = ekf.update(int(ev_type[e]), ev_z[e], ev_aux[e])
            innov[e, : y.size] = y
            nis[e] = s
            status[e] = o
            e += 1
        x_hist[k] = ekf.x
        P_hist[k] = ekf.P
        infl[k] = ekf.inflation
    return x_hist, P_hist, infl, innov, nis, status


def backward_reference(t, gyro, accel, q_shock, params, x_hist, P_hist, infl):
    """RTS backward pass in plain NumPy (in place), the reference of the compiled kernel."""
    for k in range(t.size - 2, -1, -1):
        xf, Pf = x_hist[k].copy(), P_hist[k].copy()
        gm, am, dt = kn.imu_interval.py_func(t, gyro, accel, k)
        F = _jac(xf, gm, am, dt)
        Qd = _qd(dt, params[kn._ANSD], params[kn._GNSD], params[kn._BARW], params[kn._BGRW])
        xp = _propagate(xf, gm, am, dt, params[kn._G])
        Qd[md.E_VEL, md.E_VEL] += q_shock[k + 1] * np.eye(3)
        FP = F @ Pf
        Pp = FP @ F.T + Qd
        D = np.ones(md.NDX)
        D[:6] = infl[k + 1]
        Pp = Pp * D[:, None] * D[None, :]
        C = np.linalg.solve(Pp, FP).T
        x_hist[k] = _inject(xf, C @ _difference(x_hist[k + 1], xp))
        Ps = Pf + C @ (P_hist[k + 1] - Pp) @ C.T
        P_hist[k] = 0.5 * (Ps + Ps.T)
    return x_hist, P_hist

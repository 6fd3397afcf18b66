"""The simulated TAQS's onboard estimator: what the controller flies on (not the truth).

A deliberately simple, realistic flight-computer estimator, the kind a DSP runs at 100 Hz:

- Attitude: a Mahony complementary filter. The gyro (minus its estimated bias) is integrated
  as a quaternion; the accelerometer's direction pulls roll and pitch towards the measured
  "up" and the magnetometer's horizontal direction pulls yaw towards the field learnt on the
  ground; airborne the same errors integrate into the gyro-bias estimate, landed the gyro
  itself is low-passed into it (at rest it reads its bias). High gains while landed, low gains
  airborne (a quadrotor's accelerometer mostly sees
  thrust, so it is a weak tilt reference in flight).
- Height: a three-state observer (z, vz, accelerometer z bias) driven by the tilt-compensated
  vertical specific force, corrected by the tilt-corrected sonar at 20 Hz; sonar readings that
  are no echo, or far from the prediction (spikes), are rejected -- unless they persist
  (``reject_persist`` readings in a row), which resets the height.
- Horizontal: position and velocity in W driven by the accelerometer rotated to W, corrected by
  the optical flow turned into velocity with the window-averaged gyro and the estimated height
  (only with quality above the threshold and a height where the lens focuses), and by the
  camera fix. Landed (sonar near 0.11 m and specific force near g) the velocity is pulled to
  zero.

Gains are fixed (``EstimatorGains``); the filter has no covariance. All kernels are compiled
(numba) and take flat arrays; :class:`OnboardEstimator` is the Python face.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from taqs.sim._params import GRAVITY_M_S2
from taqs.errors import ConfigError

__all__ = ["EstimatorGains", "OnboardEstimator", "estimate_vector", "imu_update"]


@dataclass(frozen=True)
class EstimatorGains:
    """Fixed gains of the onboard estimator (all per second unless said)."""

    kp_att_ground: float = 2.0        # rad/s per unit cross-product error, landed
    ki_att_ground: float = 0.4        # bias integral gain, landed
    kp_att_air: float = 0.15          # airborne: weak, accel sees mostly thrust
    ki_att_air: float = 0.02
    k_mag_ground: float = 1.0         # heading pull, landed
    k_mag_air: float = 0.3
    height_pole_rad_s: float = 4.0    # triple pole of the (z, vz, bias) observer
    sonar_gate_m: float = 0.12        # innovation gate of the sonar
    reject_persist: int = 8           # rejections in a row that reset the height
    flow_gain: float = 0.35           # fraction of the flow-velocity innovation per update
    flow_gate_m_s: float = 1.0
    camera_gain_pos: float = 0.15     # fraction of the camera innovation per update
    camera_gain_vel: float = 0.5      # 1/s: velocity correction per metre of innovation
    landed_height_m: float = 0.135    # sonar below this (and |f| ~ g): landed
    landed_accel_tol_m_s2: float = 0.4
    flow_quality_min: int = 40
    gyro_bias_tau_landed_s: float = 0.7   # landed: the gyro is low-passed into its bias
    still_rate_rad_s: float = 0.03        # ... only while it reads less than this

    def __post_init__(self) -> None:
        for name in ("kp_att_ground", "ki_att_ground", "kp_att_air", "ki_att_air",
                     "k_mag_ground", "k_mag_air", "height_pole_rad_s", "sonar_gate_m",
                     "flow_gain", "flow_gate_m_s", "camera_gain_pos", "camera_gain_vel",
                     "landed_height_m", "landed_accel_tol_m_s2", "gyro_bias_tau_landed_s", "still_rate_rad_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"EstimatorGains.{name} must be finite and >= 0, not {v!r}")
        if self.reject_persist < 1:
            raise ConfigError("EstimatorGains.reject_persist must be >= 1")

    def pack(self) -> np.ndarray:
        return np.array([self.kp_att_ground, self.ki_att_ground, self.kp_att_air,
                         self.ki_att_air, self.k_mag_ground, self.k_mag_air,
                         self.height_pole_rad_s, self.sonar_gate_m, float(self.reject_persist),
                         self.flow_gain, self.flow_gate_m_s, self.camera_gain_pos,
                         self.camera_gain_vel, self.landed_height_m,
                         self.landed_accel_tol_m_s2, float(self.flow_quality_min),
                         GRAVITY_M_S2, self.gyro_bias_tau_landed_s, self.still_rate_rad_s])


# estimator state layout
_Q, _BG, _POS, _VEL, _BAZ, _MREF, _NMAG, _NREJ, _LANDED, _W, _ZS = 0, 4, 7, 10, 13, 14, 17, 18, 19, 20, 23
N_EST = 24


@njit(cache=True)
def _rot(q):
    w, x, y, z = q[0], q[1], q[2], q[3]
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@njit(cache=True)
def imu_update(e, g, gyro, accel, mag_err_W, dt):
    """Propagate with one IMU sample; ``mag_err_W`` is the yaw error (rad) from the last mag."""
    landed = e[_LANDED] > 0.5
    kp = g[0] if landed else g[2]
    ki = g[1] if landed else g[3]
    km = g[4] if landed else g[5]
    q = e[_Q:_Q + 4].copy()
    R = _rot(q)
    an = math.sqrt(accel[0] ** 2 + accel[1] ** 2 + accel[2] ** 2)
    err = np.zeros(3)
    if an > 1e-3 and abs(an - g[16]) < 3.0:
        # measured up vs predicted up (R^T e3), both in B
        ux, uy, uz = accel[0] / an, accel[1] / an, accel[2] / an
        vx, vy, vz = R[2, 0], R[2, 1], R[2, 2]
        err[0] = uy * vz - uz * vy
        err[1] = uz * vx - ux * vz
        err[2] = ux * vy - uy * vx
    # heading error about world z, expressed in B
    wz_B = np.array([R[2, 0], R[2, 1], R[2, 2]]) * mag_err_W
    corr = kp * err + km * wz_B
    still = True
    for i in range(3):
        if abs(gyro[i] - e[_BG + i]) > g[18]:
            still = False
    if landed and still:
        # at rest the gyro reads its bias: low-pass it (time constant g[17])
        for i in range(3):
            e[_BG + i] += (gyro[i] - e[_BG + i]) * min(dt / g[17], 1.0)
    elif not landed:
        for i in range(3):
            e[_BG + i] -= ki * (err[i] + wz_B[i]) * dt
    w = np.empty(3)
    for i in range(3):
        w[i] = gyro[i] - e[_BG + i]
        e[_W + i] = w[i]
    om = w + corr
    # quaternion integration (exact for constant rate)
    th = math.sqrt(om[0] ** 2 + om[1] ** 2 + om[2] ** 2) * dt
    if th > 1e-12:
        s = math.sin(th / 2) / (th / dt)
        dq = np.array([math.cos(th / 2), om[0] * s, om[1] * s, om[2] * s])
    else:
        dq = np.array([1.0, om[0] * dt / 2, om[1] * dt / 2, om[2] * dt / 2])
    qn = np.array([q[0] * dq[0] - q[1] * dq[1] - q[2] * dq[2] - q[3] * dq[3],
                   q[0] * dq[1] + q[1] * dq[0] + q[2] * dq[3] - q[3] * dq[2],
                   q[0] * dq[2] - q[1] * dq[3] + q[2] * dq[0] + q[3] * dq[1],
                   q[0] * dq[3] + q[1] * dq[2] - q[2] * dq[1] + q[3] * dq[0]])
    qn /= math.sqrt(qn[0] ** 2 + qn[1] ** 2 + qn[2] ** 2 + qn[3] ** 2)
    e[_Q:_Q + 4] = qn
    # translational prediction with the specific force rotated to W
    R = _rot(qn)
    aW = R @ accel
    aW[2] -= g[16] + e[_BAZ]
    if landed:
        aW[0] = 0.0
        aW[1] = 0.0
    for i in range(3):
        e[_POS + i] += e[_VEL + i] * dt + 0.5 * aW[i] * dt * dt
        e[_VEL + i] += aW[i] * dt
    if landed:
        # zero-velocity update while landed
        for i in range(3):
            e[_VEL + i] *= 0.8
    # landed detection from the last accepted sonar height and the specific force
    e[_LANDED] = 1.0 if (e[_ZS] < g[13] and abs(an - g[16]) < g[14]) else 0.0


@njit(cache=True)
def _sonar_update(e, g, rng_m, min_m, max_m, dt_s):
    """Tilt-corrected sonar height; returns 1 if accepted, 0 if rejected."""
    if not (rng_m >= min_m and rng_m <= max_m):
        return 0
    R = _rot(e[_Q:_Q + 4])
    z = rng_m * R[2, 2]
    r = z - e[_POS + 2]
    if abs(r) > g[7] and e[_NREJ] < g[8]:
        e[_NREJ] += 1.0
        return 0
    if abs(r) > g[7]:
        # a persistent disagreement: trust the sonar and reset
        e[_POS + 2] = z
        e[_VEL + 2] = 0.0
        e[_NREJ] = 0.0
        e[_ZS] = z
        return 1
    e[_NREJ] = 0.0
    p = g[6]
    # continuous gains of (s + p)^3, applied over the sonar period
    e[_POS + 2] += min(3 * p * dt_s, 0.9) * r
    e[_VEL + 2] += 3 * p * p * dt_s * r
    e[_BAZ] -= p * p * p * dt_s * r
    e[_ZS] = z
    return 1


@njit(cache=True)
def _flow_update(e, g, flow_x, flow_y, quality, wx_mean, wy_mean):
    """Velocity from the flow (gyro-compensated, scaled by height); returns 1 if used."""
    if quality < g[15]:
        return 0
    R = _rot(e[_Q:_Q + 4])
    if R[2, 2] < 0.5:
        return 0
    d = e[_POS + 2] / R[2, 2]
    if d < 0.2:
        return 0
    vbx = -(flow_x - wy_mean) * d
    vby = -(flow_y + wx_mean) * d
    v = e[_VEL:_VEL + 3]
    vb = R.T @ v
    vm = R @ np.array([vbx, vby, vb[2]])
    rx = vm[0] - v[0]
    ry = vm[1] - v[1]
    if abs(rx) > g[10] or abs(ry) > g[10]:
        return 0
    e[_VEL] += g[9] * rx
    e[_VEL + 1] += g[9] * ry
    return 1


@njit(cache=True)
def _camera_update(e, g, x, y, dt_s):
    rx = x - e[_POS]
    ry = y - e[_POS + 1]
    e[_POS] += g[11] * rx
    e[_POS + 1] += g[11] * ry
    e[_VEL] += g[12] * dt_s * rx
    e[_VEL + 1] += g[12] * dt_s * ry


@njit(cache=True)
def _mag_error(e, m):
    """Yaw error (rad, about W z) between the measured field and the reference learnt landed."""
    R = _rot(e[_Q:_Q + 4])
    mw = R @ m
    if e[_NMAG] < 50.0 and e[_LANDED] > 0.5:
        # learn the site field in W from the first second of samples on the ground
        n = e[_NMAG]
        for i in range(3):
            e[_MREF + i] = (e[_MREF + i] * n + mw[i]) / (n + 1)
        e[_NMAG] = n + 1
        # the profile's W has yaw 0 at the start: hold it there while learning
        return -math.atan2(R[1, 0], R[0, 0])
    if e[_NMAG] < 1.0:
        return 0.0
    a = math.atan2(mw[1], mw[0])
    b = math.atan2(e[_MREF + 1], e[_MREF])
    d = b - a
    while d > math.pi:
        d -= 2 * math.pi
    while d < -math.pi:
        d += 2 * math.pi
    return d


@njit(cache=True)
def estimate_vector(e, out):
    """Write (position W, velocity W, ZYX euler, body rates B) of state ``e`` into ``out[0:12]``."""
    w, x, y, z = e[_Q], e[_Q + 1], e[_Q + 2], e[_Q + 3]
    for i in range(3):
        out[i] = e[_POS + i]
        out[3 + i] = e[_VEL + i]
        out[9 + i] = e[_W + i]
    out[6] = math.atan2(2 * (y * z + w * x), 1 - 2 * (x * x + y * y))
    out[7] = -math.asin(max(-1.0, min(1.0, 2 * (x * z - w * y))))
    out[8] = math.atan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))


class OnboardEstimator:
    """Stateful face of the compiled estimator kernels (one per flight).

    Parameters
    ----------
    gains : EstimatorGains
    imu_dt_s : float
        IMU period, s.
    z0_m : float
        Height at start (the vehicle rests on the floor: 0.11 m).
    """

    def __init__(self, gains: EstimatorGains, imu_dt_s: float, z0_m: float) -> None:
        self.gains = gains
        self._g = gains.pack()
        self._dt = float(imu_dt_s)
        e = np.zeros(N_EST)
        e[_Q] = 1.0
        e[_POS + 2] = z0_m
        e[_ZS] = z0_m
        e[_LANDED] = 1.0
        self._e = e
        self._mag_err = 0.0
        self.counts = {"sonar_rejected": 0, "flow_used": 0, "flow_ignored": 0}

    def imu(self, gyro_rad_s_B: np.ndarray, accel_m_s2_B: np.ndarray) -> None:
        """Propagate with one IMU sample (body rates rad/s, specific force m/s^2, B)."""
        imu_update(self._e, self._g, gyro_rad_s_B, accel_m_s2_B, self._mag_err, self._dt)

    def mag(self, field_t_B: np.ndarray) -> None:
        """Magnetometer sample (tesla, B): sets the yaw error used by the next IMU steps."""
        self._mag_err = float(_mag_error(self._e, field_t_B))

    def sonar(self, range_m: float, min_m: float, max_m: float, period_s: float) -> bool:
        ok = bool(_sonar_update(self._e, self._g, range_m, min_m, max_m, period_s))
        if not ok and min_m <= range_m <= max_m:
            self.counts["sonar_rejected"] += 1
        return ok

    def flow(self, flow_x: float, flow_y: float, quality: int, omega_mean_B: np.ndarray
             ) -> bool:
        ok = bool(_flow_update(self._e, self._g, flow_x, flow_y, float(quality),
                               float(omega_mean_B[0]), float(omega_mean_B[1])))
        self.counts["flow_used" if ok else "flow_ignored"] += 1
        return ok

    def camera(self, x_m: float, y_m: float, period_s: float) -> None:
        _camera_update(self._e, self._g, x_m, y_m, period_s)

    @property
    def vector(self) -> np.ndarray:
        """(position W, velocity W, euler ZYX, body rates B), shape (12,)."""
        out = np.empty(12)
        estimate_vector(self._e, out)
        return out

    @property
    def gyro_bias_rad_s(self) -> np.ndarray:
        """The estimated gyro bias, shape (3,), rad/s, B."""
        return self._e[_BG:_BG + 3].copy()

    @property
    def landed(self) -> bool:
        return bool(self._e[_LANDED] > 0.5)

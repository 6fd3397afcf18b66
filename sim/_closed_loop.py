"""The closed loop: plant (1 kHz RK4), sensors, onboard estimator and controller (100 Hz).

One loop period ``T = 10 ms`` (the attitude loop and the IMU):

1. the sensors sample the true state at ``t_k`` (IMU every period; magnetometer, sonar,
   optical flow and camera at their rates, all dividing 100 Hz);
2. the onboard estimator takes them (``sim.estimator``);
3. the controller steps on the estimate and the setpoint (its position loop runs every fourth
   call, at 25 Hz, on the setpoint of that tick);
4. the commanded thrusts enter the motors' delay line and the plant advances ten RK4 steps of
   1 ms with them and the wind of the period.

Everything random is drawn up front from one ``np.random.Generator`` (``sim._sensors.draw_noise``)
so a flight is a deterministic function of its seed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from taqs.sim._dynamics import rest_state
from taqs.sim._estimator import EstimatorGains, OnboardEstimator, estimate_vector, imu_update
from taqs.sim._params import (
    GRAVITY_M_S2, SensorParams, VehicleParams, WindParams, WorldParams, pack_params,
)
from taqs.sim._plant import _rotation, advance, batch_of_one, rotor_thrusts, specific_force
from taqs.sim._references import Reference
from taqs.sim._sensors import draw_noise, flow_quality_scalar
from taqs.errors import ConfigError
from taqs.progress import ProgressCallback

__all__ = ["LoopConfig", "LoopLog", "run_closed_loop", "truth_quantities"]

#: u_offset_n(t_s) -> (du1, du2, du3) in N, or None
Excitation = Callable[[float], "tuple[float, float, float] | None"]


@dataclass(frozen=True)
class LoopConfig:
    """Rates and steps of the closed loop."""

    loop_rate_hz: float = 100.0          # attitude loop and IMU (paper)
    plant_steps_per_loop: int = 10       # RK4 at 1 kHz
    position_rate_hz: float = 25.0       # position loop and /setpoint (paper)
    flow_integration_s: float = 0.04     # one flow frame = one 25 Hz period

    def __post_init__(self) -> None:
        if not (self.loop_rate_hz > 0 and self.plant_steps_per_loop >= 1):
            raise ConfigError("LoopConfig: loop_rate_hz must be > 0 and "
                              "plant_steps_per_loop >= 1")
        r = self.loop_rate_hz / self.position_rate_hz
        if abs(r - round(r)) > 1e-9:
            raise ConfigError("LoopConfig.position_rate_hz must divide loop_rate_hz")
        w = self.flow_integration_s * self.loop_rate_hz
        if abs(w - round(w)) > 1e-9 or round(w) < 1:
            raise ConfigError("LoopConfig.flow_integration_s must be whole loop periods")


@njit(cache=True)
def truth_quantities(x, p, wind, field_W):
    """What the sensors see of the true state ``x`` (17,), as one vector (22,).

    ``[0:3]`` ZYX Euler angles (rad); ``[3:6]`` specific force (m/s^2, B); ``[6:10]`` actual
    rotor thrusts (N); ``[10:13]`` the site field in B (T); ``[13]`` the range along body -z
    to the floor (m; inf facing away); ``[14:16]`` instantaneous flow (rad/s); ``[16]``
    R_WB[2, 2]; ``[17:20]`` velocity in B (m/s); ``[20:22]`` spare.
    """
    out = np.zeros(22)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotation(x[6], x[7], x[8], x[9])
    out[0] = math.atan2(r21, r22)
    out[1] = -math.asin(max(-1.0, min(1.0, r20)))
    out[2] = math.atan2(r10, r00)
    sf = specific_force(x, p, wind)
    out[3:6] = sf
    out[6:10] = rotor_thrusts(x, p)
    out[10] = r00 * field_W[0] + r10 * field_W[1] + r20 * field_W[2]
    out[11] = r01 * field_W[0] + r11 * field_W[1] + r21 * field_W[2]
    out[12] = r02 * field_W[0] + r12 * field_W[1] + r22 * field_W[2]
    d = x[2] / r22 if r22 > 1e-6 else np.inf
    out[13] = d
    vbx = r00 * x[3] + r10 * x[4] + r20 * x[5]
    vby = r01 * x[3] + r11 * x[4] + r21 * x[5]
    vbz = r02 * x[3] + r12 * x[4] + r22 * x[5]
    if r22 > 1e-6 and d > 1e-6:
        out[14] = -vbx / d + x[11]
        out[15] = -vby / d - x[10]
    out[16] = r22
    out[17] = vbx
    out[18] = vby
    out[19] = vbz
    return out


@njit(cache=True)
def _sense_fast(x, p, wind, field_W, gyro_noise, accel_noise, est_e, est_g, mag_err, dt,
                gt_row, imu_row, est_row, gyro_hist, flow_hist, h):
    """The every-period work in one compiled call: truth, IMU, estimator propagation, rows.

    Writes the ground-truth row (16,), the IMU row (6,) and the estimate row (first 12 of
    16) in place, and slot ``h`` of the gyro and flow histories; returns the truth vector.
    """
    tq = truth_quantities(x, p, wind, field_W)
    for i in range(6):
        gt_row[i] = x[i]
    for i in range(3):
        gt_row[6 + i] = tq[i]
        gt_row[9 + i] = x[10 + i]
        imu_row[i] = x[10 + i] + gyro_noise[i]
        imu_row[3 + i] = tq[3 + i] + accel_noise[i]
        gyro_hist[h, i] = imu_row[i]
    for i in range(4):
        gt_row[12 + i] = tq[6 + i]
    flow_hist[h, 0] = tq[14]
    flow_hist[h, 1] = tq[15]
    imu_update(est_e, est_g, imu_row[0:3], imu_row[3:6], mag_err, dt)
    estimate_vector(est_e, est_row)
    return tq


@dataclass
class LoopLog:
    """The arrays of one closed-loop run (time on axis 0); ``sim.record`` turns them into a Flight.

    Each topic is ``(t_s (n,), values (n, k))``; columns in the order of the profile.
    """

    imu: tuple[np.ndarray, np.ndarray]
    mag: tuple[np.ndarray, np.ndarray]
    sonar: tuple[np.ndarray, np.ndarray]
    flow: tuple[np.ndarray, np.ndarray]
    position: tuple[np.ndarray, np.ndarray]
    setpoint: tuple[np.ndarray, np.ndarray]
    control: tuple[np.ndarray, np.ndarray]
    state_estimate: tuple[np.ndarray, np.ndarray]
    ground_truth: tuple[np.ndarray, np.ndarray]
    final_state: np.ndarray
    estimator_counts: dict[str, int] = field(default_factory=dict)
    wall_time_s: float = 0.0


class _Rows:
    """A preallocated table filled row by row."""

    def __init__(self, n: int, k: int) -> None:
        self.t = np.empty(n)
        self.v = np.empty((n, k))
        self.n = 0

    def add(self, t: float, row) -> None:
        self.t[self.n] = t
        self.v[self.n] = row
        self.n += 1

    def out(self) -> tuple[np.ndarray, np.ndarray]:
        return self.t[: self.n].copy(), self.v[: self.n].copy()


class _SlowSensors:
    """Magnetometer, sonar, optical flow and camera: each sampled at its rate, fed to the
    onboard estimator and logged (one loop period per :meth:`step`)."""

    def __init__(self, cfg: LoopConfig, sensors: SensorParams, noise, est: OnboardEstimator,
                 n_loop: int) -> None:
        def every(rate: float) -> int:
            return round(cfg.loop_rate_hz / rate)

        self.T = 1.0 / cfg.loop_rate_hz
        self.k_mag, self.k_son = every(sensors.mag_rate_hz), every(sensors.sonar_rate_hz)
        self.k_flow, self.k_cam = every(sensors.flow_rate_hz), every(sensors.camera_rate_hz)
        if every(sensors.imu_rate_hz) != 1:
            raise ConfigError("SensorParams.imu_rate_hz must equal the loop rate (the "
                              "estimator propagates once per IMU sample)")
        self.n_win = round(cfg.flow_integration_s * cfg.loop_rate_hz)
        # trapezoidal weights over the n_win + 1 samples of a flow window
        w_trap = np.ones(self.n_win + 1)
        w_trap[0] = w_trap[-1] = 0.5
        self.w_trap = w_trap / self.n_win
        self.flow_hist = np.zeros((self.n_win + 1, 2))
        self.gyro_hist = np.zeros((self.n_win + 1, 3))
        self.mag = _Rows(n_loop // self.k_mag + 2, 3)
        self.son = _Rows(n_loop // self.k_son + 2, 3)
        self.flo = _Rows(n_loop // self.k_flow + 2, 4)
        self.cam = _Rows(n_loop // self.k_cam + 2, 3)
        self.cfg, self.sensors, self.noise, self.est = cfg, sensors, noise, est
        self.field_W = sensors.mag_field_T_W()
        self.hard_iron = np.asarray(sensors.mag_hard_iron_t, float)
        self.cos_max_tilt = math.cos(sensors.sonar_max_tilt_rad)
        self.tex_c = (float(sensors.poor_texture_center_m[0]),
                      float(sensors.poor_texture_center_m[1]))
        self.tex_r = float(sensors.poor_texture_radius_m)
        self.i_mag = self.i_son = self.i_flow = self.i_cam = 0

    def any_update(self, k: int) -> bool:
        """Whether a correction (flow, sonar or camera) ran this period."""
        return k % self.k_flow == 0 or k % self.k_son == 0 or k % self.k_cam == 0

    def step(self, k: int, t: float, x: np.ndarray, tq: np.ndarray, h: int) -> None:
        """The slow sensors of period k (``tq``: the truth quantities, ``h``: history slot)."""
        if k % self.k_mag == 0:
            self._magnetometer(t, tq)
        if k % self.k_son == 0:
            self._sonar(t, tq)
        if k % self.k_flow == 0 and k >= self.n_win:
            self._flow(t, x, tq, h)
        if k % self.k_cam == 0:
            self._camera(t, x)

    def _magnetometer(self, t: float, tq: np.ndarray) -> None:
        m = tq[10:13] + self.hard_iron + self.noise.mag_white_t[self.i_mag]
        self.i_mag += 1
        self.mag.add(t, m)
        self.est.mag(m)

    def _sonar(self, t: float, tq: np.ndarray) -> None:
        sen, noise, j = self.sensors, self.noise, self.i_son
        self.i_son += 1
        if tq[16] < self.cos_max_tilt or noise.sonar_dropout[j]:
            r = math.nan
        elif noise.sonar_spike[j]:
            r = float(noise.sonar_spike_value_m[j])
        else:
            r = float(tq[13] + noise.sonar_white_m[j])
            if r > sen.sonar_max_m:
                r = math.nan
        self.son.add(t, (r, sen.sonar_min_m, sen.sonar_max_m))
        self.est.sonar(r, sen.sonar_min_m, sen.sonar_max_m, self.k_son * self.T)

    def _flow(self, t: float, x: np.ndarray, tq: np.ndarray, h: int) -> None:
        """A window ending now, stamped at its centre."""
        sen, noise, j = self.sensors, self.noise, self.i_flow
        self.i_flow += 1
        nh = self.n_win + 1
        order = (np.arange(nh) + h + 1) % nh          # oldest to newest
        mean = self.w_trap @ self.flow_hist[order]
        q = flow_quality_scalar(x[0], x[1], tq[13], self.tex_c[0], self.tex_c[1], self.tex_r,
                                sen.flow_min_height_m, sen.flow_full_height_m) \
            * noise.flow_quality_jitter[j]
        q = 0.0 if noise.flow_dropout[j] else min(max(q, 0.0), 255.0)
        qi = int(q)
        if qi < sen.flow_quality_threshold:
            fx, fy = noise.flow_garbage_rad_s[j]
        else:
            s = sen.flow_noise_rad_s * math.sqrt(255.0 / qi)
            fx = mean[0] + s * noise.flow_white_rad_s[j, 0]
            fy = mean[1] + s * noise.flow_white_rad_s[j, 1]
        self.flo.add(t - 0.5 * self.n_win * self.T, (self.cfg.flow_integration_s, fx, fy, qi))
        self.est.flow(fx, fy, qi, self.w_trap @ self.gyro_hist[order])

    def _camera(self, t: float, x: np.ndarray) -> None:
        j = self.i_cam
        self.i_cam += 1
        if not self.noise.camera_dropout[j]:
            cx = x[0] + self.noise.camera_white_m[j, 0]
            cy = x[1] + self.noise.camera_white_m[j, 1]
            self.cam.add(t, (cx, cy, 0.0))
            self.est.camera(cx, cy, self.k_cam * self.T)


def _log_control(row: np.ndarray, cmd: np.ndarray, out) -> None:
    """The /control row (18,) of one period: thrusts, u, attitude setpoint, u_pd, u_sc, armed."""
    row[0:4] = cmd
    row[4:8] = out.u_n
    row[8:11] = out.attitude_setpoint_rad
    row[11:14] = out.u_pd_n
    row[14:17] = out.u_sc_n
    row[17] = 1.0 if out.armed else 0.0


def _world_torque(world: WorldParams, turb_k: np.ndarray, gnd_k: np.ndarray, x: np.ndarray,
                  vehicle: VehicleParams, hover_n: float) -> np.ndarray:
    """The hard world's angular acceleration of the period (rad/s^2, B): turbulence and,
    near the floor with the rotors turning, prop-wash."""
    alpha = turb_k.copy()
    if world.ground_rms_rad_s2 > 0:
        share = min(max(float(x[13:17].sum()) / hover_n, 0.0), 1.0)
        s_g = world.ground_rms_rad_s2 * share * math.exp(
            -max(float(x[2]) - vehicle.sonar_height_m, 0.0) / world.ground_height_m)
        alpha[0] += s_g * gnd_k[0]
        alpha[1] += s_g * gnd_k[1]
    return alpha


def run_closed_loop(controller, make_state, make_setpoint, reference: Reference,
                    duration_s: float, arm_time_s: float, vehicle: VehicleParams,
                    sensors: SensorParams, wind: WindParams, rng: np.random.Generator,
                    *, estimator_gains: EstimatorGains | None = None,
                    excitation: Excitation | None = None, config: LoopConfig | None = None,
                    progress: ProgressCallback | None = None,
                    world: WorldParams | None = None) -> LoopLog:
    """Fly the closed loop for ``duration_s`` from rest on the floor.

    Parameters
    ----------
    controller
        An object with the ``controller.RobustController`` interface (``reset``, ``step``).
    make_state, make_setpoint
        The controller's ``StateEstimate`` and ``Setpoint`` classes.
    reference : Reference
        Position references (W).
    duration_s, arm_time_s : float
        Length of the flight and the time the controller is armed, s.
    vehicle, sensors, wind
        The truth.
    rng : numpy.random.Generator
        The flight's only source of randomness.
    excitation : callable, optional
        ``excitation(t_s) -> (du1, du2, du3)`` N added to u1..u3 (the controller's
        ``u_offset_n``), or None.
    progress : callable, optional
        ``progress(done, total)`` in loop periods.
    world : WorldParams, optional
        The kind world by default; a hard world adds turbulence and prop-wash torques (drawn
        from ``rng`` *after* the sensor noise, so the kind world's stream is unchanged) and
        feeds the controller the logged gyro sample itself.
    """
    cfg = config or LoopConfig()
    world = world or WorldParams()
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ConfigError(f"duration_s must be positive, not {duration_s!r}")
    eg = estimator_gains or EstimatorGains()
    wall0 = time.perf_counter()
    T = 1.0 / cfg.loop_rate_hz
    n_sub = cfg.plant_steps_per_loop
    dt = T / n_sub
    n_loop = round(duration_s * cfg.loop_rate_hz) + 1
    noise = draw_noise(rng, duration_s + 1.0, sensors, wind, cfg.loop_rate_hz)
    turb, gnd = world.draw_torques(rng, n_loop, T)
    J = vehicle.inertia_kg_m2
    wind6 = np.zeros(6)
    hover_n = vehicle.mass_kg * GRAVITY_M_S2
    p = pack_params(vehicle)
    # the plant kernel steps a batch, here of one: x (a view of its row) advances in place
    xb, pb, ring, n_ring, row = batch_of_one(rest_state(vehicle), p,
                                             round(vehicle.motor_delay_s / dt) + 1)
    x = xb[0]
    est = OnboardEstimator(eg, T, vehicle.sonar_height_m)
    slow = _SlowSensors(cfg, sensors, noise, est, n_loop)
    k_pos = round(cfg.loop_rate_hz / cfg.position_rate_hz)
    imu, gt, sest, ctl = _Rows(n_loop, 6), _Rows(n_loop, 16), _Rows(n_loop, 16), _Rows(n_loop, 18)
    spr = _Rows(n_loop // k_pos + 2, 12)
    sest.v[:, 12:16] = np.nan                      # the onboard estimate knows no thrusts
    armed_once = False
    sp = None
    gyro_noise = noise.gyro_bias_rad_s + noise.gyro_white_rad_s
    accel_noise = noise.accel_bias_m_s2 + noise.accel_white_m_s2
    nh = slow.n_win + 1
    wind_all = noise.wind_m_s_W
    gt_v, imu_v, sest_v, ctl_v = gt.v, imu.v, sest.v, ctl.v
    est_e, est_g = est._e, est._g
    step = controller.step
    t_all = T * np.arange(n_loop)
    for rows in (imu, gt, sest, ctl):
        rows.t[:] = t_all
        rows.n = n_loop
    for k in range(n_loop):
        t = k * T
        wind_k = wind_all[k]
        if world.has_torques:
            # turbulence and prop-wash as a torque J alpha in B, held over the period
            wind6[0:3] = wind_k
            wind6[3:6] = J @ _world_torque(world, turb[k], gnd[k], x, vehicle, hover_n)
            wind_k = wind6
        h = k % nh
        # ---- truth, IMU, estimator propagation (compiled); then the slow sensors ----------
        tq = _sense_fast(x, p, wind_k, slow.field_W, gyro_noise[k], accel_noise[k], est_e,
                         est_g, est._mag_err, T, gt_v[k], imu_v[k], sest_v[k], slow.gyro_hist,
                         slow.flow_hist, h)
        slow.step(k, t, x, tq, h)
        # ---- estimate -> controller -----------------------------------------------------------
        ev = sest_v[k]
        if slow.any_update(k):
            estimate_vector(est_e, ev)                     # after this period's updates
        # the rate loop flies on the bias-corrected rate (kind world) or, as a real flight
        # controller does, on the logged gyro sample itself (hard world)
        rates_fb = imu_v[k, 0:3].copy() if world.gyro_in_loop else ev[9:12].copy()
        state = make_state(ev[0:3].copy(), ev[3:6].copy(), ev[6:9].copy(), rates_fb)
        if k % k_pos == 0 or sp is None:
            ref = reference.at(t)
            sp = make_setpoint(ref[0], ref[1], ref[2], 0.0, 0.0, 0.0)
            spr.add(t, np.concatenate((ref.ravel(), (0.0, 0.0, 0.0))))
        if not armed_once and t >= arm_time_s - 1e-9:
            controller.reset(t, state, armed=True)
            armed_once = True
        du = excitation(t) if (excitation is not None and armed_once) else None
        out = step(t, state, sp, u_offset_n=du) if du is not None else step(t, state, sp)
        cmd = np.asarray(out.thrust_n, dtype=float)
        _log_control(ctl_v[k], cmd, out)
        # ---- plant ------------------------------------------------------------------------
        advance(xb, pb, cmd[None], wind_k[None], ring, n_ring, row, k * n_sub, n_sub, dt)
        if progress is not None and (k % 500 == 0 or k == n_loop - 1):
            progress(k + 1, n_loop)
    return LoopLog(imu.out(), slow.mag.out(), slow.son.out(), slow.flo.out(), slow.cam.out(),
                   spr.out(), ctl.out(), sest.out(), gt.out(), x, dict(est.counts),
                   time.perf_counter() - wall0)

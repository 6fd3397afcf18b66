"""Sensor models of the TAQS per the log profile: pure formulas plus noise drawn up front.

Each ``*_ideal`` function is the noiseless formula of one sensor, vectorised over samples
(axis 0 is time). :func:`draw_noise` draws every random quantity of a flight -- white noise,
bias random walks, dropouts, spikes, wind gusts -- from one ``np.random.Generator`` in a fixed
order, so a flight is a deterministic function of its seed.

Frames and conventions (docs/log-profile.md): W z up, B FLU, ``R_WB`` maps B to W; the sonar and
the optical mouse look along body -z from the centre of mass; the flow is

    flow_x = -v_x / d + omega_y,    flow_y = -v_y / d - omega_x

with ``v`` the velocity in B and ``d = z / (cos phi cos theta)`` the distance to the floor
along the optical axis (``z / R_WB[2, 2]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from taqs.sim._params import SensorParams, WindParams

__all__ = [
    "SensorNoise",
    "draw_noise",
    "flow_ideal",
    "flow_quality_ideal",
    "flow_quality_scalar",
    "imu_ideal",
    "mag_ideal",
    "sonar_ideal",
    "texture_factor",
]


def imu_ideal(omega_rad_s_B: np.ndarray, specific_force_m_s2_B: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Gyro and accelerometer without errors: body rates and specific force, (..., 3), B."""
    return np.asarray(omega_rad_s_B, float), np.asarray(specific_force_m_s2_B, float)


def mag_ideal(R_WB: np.ndarray, field_T_W: np.ndarray) -> np.ndarray:
    """Magnetometer without errors: the site field in B, ``R_WB^T B_W``; (..., 3), tesla.

    Parameters
    ----------
    R_WB : ndarray, shape (..., 3, 3)
    field_T_W : ndarray, shape (3,)
        Site field in W (see :meth:`SensorParams.mag_field_T_W`).
    """
    return np.einsum("...ji,j->...i", np.asarray(R_WB, float), np.asarray(field_T_W, float))


def sonar_ideal(z_m: np.ndarray, R_WB: np.ndarray) -> np.ndarray:
    """Range along body -z to a flat floor, ``z / R_WB[2, 2]``, m; inf when facing away."""
    r22 = np.asarray(R_WB, float)[..., 2, 2]
    z = np.asarray(z_m, float)
    with np.errstate(divide="ignore"):
        return np.where(r22 > 1e-6, z / np.where(r22 > 1e-6, r22, 1.0), np.inf)


def flow_ideal(v_m_s_W: np.ndarray, R_WB: np.ndarray, omega_rad_s_B: np.ndarray,
               z_m: np.ndarray) -> np.ndarray:
    """Instantaneous optical flow of the profile, (..., 2), rad/s.

    ``flow_x = -v_x / d + omega_y``, ``flow_y = -v_y / d - omega_x`` (v in B, d the distance
    along the optical axis). A message is the mean of this over its integration window.

    Parameters
    ----------
    v_m_s_W : ndarray, shape (..., 3)
        Velocity, m/s, W.
    R_WB : ndarray, shape (..., 3, 3)
    omega_rad_s_B : ndarray, shape (..., 3)
        Body rates, rad/s, B.
    z_m : ndarray, shape (...)
        Height of the sensor above the floor, m.
    """
    R = np.asarray(R_WB, float)
    v_B = np.einsum("...ji,...j->...i", R, np.asarray(v_m_s_W, float))
    d = sonar_ideal(z_m, R)
    w = np.asarray(omega_rad_s_B, float)
    return np.stack([-v_B[..., 0] / d + w[..., 1], -v_B[..., 1] / d - w[..., 0]], axis=-1)


def texture_factor(x_m: np.ndarray, y_m: np.ndarray, params: SensorParams) -> np.ndarray:
    """Floor texture under the sensor, 1 (good carpet) down to 0.1 (a glossy patch)."""
    cx, cy = params.poor_texture_center_m
    r = np.hypot(np.asarray(x_m, float) - cx, np.asarray(y_m, float) - cy)
    rad = params.poor_texture_radius_m
    if rad <= 0:
        return np.ones_like(r)
    # smooth edge a quarter of the radius wide
    s = np.clip((r - 0.75 * rad) / (0.5 * rad), 0.0, 1.0)
    return 0.1 + 0.9 * s * s * (3 - 2 * s)


def flow_quality_ideal(x_m: np.ndarray, y_m: np.ndarray, d_m: np.ndarray,
                       params: SensorParams) -> np.ndarray:
    """Surface quality 0..255 before dropouts: texture times a focus factor of the height.

    Below ``flow_min_height_m`` the lens is out of focus (quality 0); it rises linearly to
    full at ``flow_full_height_m``.
    """
    d = np.asarray(d_m, float)
    focus = np.clip((d - params.flow_min_height_m)
                    / (params.flow_full_height_m - params.flow_min_height_m), 0.0, 1.0)
    focus = np.where(np.isfinite(d), focus, 0.0)
    return 255.0 * texture_factor(x_m, y_m, params) * focus


@njit(cache=True)
def flow_quality_scalar(x_m, y_m, d_m, cx, cy, radius, h_min, h_full):
    """:func:`flow_quality_ideal` for one sample (compiled; the closed loop calls it)."""
    if not (d_m < math.inf):
        return 0.0
    focus = min(max((d_m - h_min) / (h_full - h_min), 0.0), 1.0)
    if radius <= 0:
        tex = 1.0
    else:
        r = math.hypot(x_m - cx, y_m - cy)
        s = min(max((r - 0.75 * radius) / (0.5 * radius), 0.0), 1.0)
        tex = 0.1 + 0.9 * s * s * (3 - 2 * s)
    return 255.0 * tex * focus


@dataclass(frozen=True)
class SensorNoise:
    """Every random quantity of one flight, drawn up front (axis 0 is the sample index).

    Rates per :class:`SensorParams`; ``n_*`` samples cover the flight.
    """

    gyro_bias_rad_s: np.ndarray      # (n_imu, 3) bias random walk plus turn-on bias
    gyro_white_rad_s: np.ndarray     # (n_imu, 3)
    accel_bias_m_s2: np.ndarray      # (n_imu, 3)
    accel_white_m_s2: np.ndarray     # (n_imu, 3)
    mag_white_t: np.ndarray          # (n_mag, 3)
    sonar_white_m: np.ndarray        # (n_sonar,)
    sonar_dropout: np.ndarray        # (n_sonar,) bool
    sonar_spike: np.ndarray          # (n_sonar,) bool
    sonar_spike_value_m: np.ndarray  # (n_sonar,) uniform in [min, max]
    flow_white_rad_s: np.ndarray     # (n_flow, 2) unit normal, scaled by quality
    flow_garbage_rad_s: np.ndarray   # (n_flow, 2) what a sensor without a lock reports
    flow_dropout: np.ndarray         # (n_flow,) bool
    flow_quality_jitter: np.ndarray  # (n_flow,) multiplicative, around 1
    camera_white_m: np.ndarray       # (n_cam, 2)
    camera_dropout: np.ndarray       # (n_cam,) bool
    wind_m_s_W: np.ndarray           # (n_loop, 3) at the loop rate (100 Hz)


def _random_walk(rng: np.random.Generator, n: int, dt: float, init_std: float,
                 rw_std: float) -> np.ndarray:
    start = rng.normal(0.0, init_std, 3)
    steps = rng.normal(0.0, rw_std * np.sqrt(dt), (n, 3))
    steps[0] = 0.0
    return start + np.cumsum(steps, axis=0)


def draw_noise(rng: np.random.Generator, duration_s: float, sensors: SensorParams,
               wind: WindParams, loop_rate_hz: float = 100.0) -> SensorNoise:
    """Draw all the noise of a flight of ``duration_s`` (fixed order: deterministic by seed)."""
    def n_of(rate: float) -> int:
        return int(np.floor(duration_s * rate + 1e-9)) + 1

    s = sensors
    n_imu, n_mag, n_son = n_of(s.imu_rate_hz), n_of(s.mag_rate_hz), n_of(s.sonar_rate_hz)
    n_flow, n_cam, n_loop = n_of(s.flow_rate_hz), n_of(s.camera_rate_hz), n_of(loop_rate_hz)
    dt_imu = 1.0 / s.imu_rate_hz
    gyro_bias = _random_walk(rng, n_imu, dt_imu, s.gyro_bias_init_rad_s,
                             s.gyro_bias_rw_rad_s_sqrt_s)
    gyro_white = rng.normal(0.0, s.gyro_noise_rad_s, (n_imu, 3))
    accel_bias = _random_walk(rng, n_imu, dt_imu, s.accel_bias_init_m_s2,
                              s.accel_bias_rw_m_s2_sqrt_s)
    accel_white = rng.normal(0.0, s.accel_noise_m_s2, (n_imu, 3))
    mag_white = rng.normal(0.0, s.mag_noise_t, (n_mag, 3))
    sonar_white = rng.normal(0.0, s.sonar_noise_m, n_son)
    sonar_dropout = rng.random(n_son) < s.sonar_dropout_prob
    sonar_spike = rng.random(n_son) < s.sonar_spike_prob
    sonar_spike_value = rng.uniform(s.sonar_min_m, s.sonar_max_m, n_son)
    flow_white = rng.normal(0.0, 1.0, (n_flow, 2))
    flow_garbage = rng.normal(0.0, 2.0, (n_flow, 2))
    flow_dropout = rng.random(n_flow) < s.flow_dropout_prob
    flow_jitter = np.clip(rng.normal(1.0, 0.08, n_flow), 0.5, 1.2)
    cam_white = rng.normal(0.0, s.camera_noise_m, (n_cam, 2))
    cam_dropout = rng.random(n_cam) < s.camera_dropout_prob
    # wind: mean plus first-order Gauss-Markov gusts, exact discretisation at the loop rate
    dt = 1.0 / loop_rate_hz
    a = np.exp(-dt / wind.gust_tau_s)
    std = wind.gust_std_m_s * np.array([1.0, 1.0, wind.vertical_ratio])
    e = rng.normal(0.0, 1.0, (n_loop, 3)) * std * np.sqrt(1 - a * a)
    g = np.empty((n_loop, 3))
    g[0] = rng.normal(0.0, 1.0, 3) * std
    for k in range(1, n_loop):
        g[k] = a * g[k - 1] + e[k]
    wind_W = g + np.array([wind.mean_x_m_s, wind.mean_y_m_s, 0.0])
    return SensorNoise(gyro_bias, gyro_white, accel_bias, accel_white, mag_white, sonar_white,
                       sonar_dropout, sonar_spike, sonar_spike_value, flow_white, flow_garbage,
                       flow_dropout, flow_jitter, cam_white, cam_dropout, wind_W)


"""Noise and gating parameters of the EKF (a frozen dataclass with units and checks).

The defaults fit the TAQS sensors as the profile logs record them (IMU at 100 Hz, sonar with a
few mm of noise, ADNS-class optical flow, a consumer magnetometer, a camera fix of about 2 cm):
the source of each default is in its comment. ``taqs ekf-replay --config NOISE.toml`` overrides
any field (the CLI reads the file; this module never does).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from taqs.flightlog import Flight
from taqs.flightlog import flight_record
from taqs.errors import ConfigError

__all__ = ["EkfConfig", "chi2_ppf"]


#: ``chi2_ppf`` of the defaults' probabilities (the gate 0.9999, the median 0.5, the 95 %
#: bounds) for the sensors' 1..3 degrees of freedom, as scipy computes them (the test
#: ``test_chi2_table_is_scipys`` checks each bit for bit): the EKF's set-up needs no
#: ``scipy.special`` (0.2-0.3 s of import, on the command's path before its compiled passes)
_CHI2_PPF: dict[tuple[float, int], float] = {
    (0.9999, 1): 15.136705226623606, (0.9999, 2): 18.420680743952584,
    (0.9999, 3): 21.107513466160444,
    (0.5, 1): 0.454936423119572, (0.5, 2): 1.386294361119891, (0.5, 3): 2.3659738843753377,
    (0.025000000000000022, 1): 0.0009820691171752583,
    (0.025000000000000022, 2): 0.050635615968579795,
    (0.025000000000000022, 3): 0.21579528262389797,
    (0.975, 1): 5.023886187314888, (0.975, 2): 7.377758908227871,
    (0.975, 3): 9.348403604496148,
}


def chi2_ppf(p: Any, dof: Any) -> Any:
    """Chi-square quantile ``p`` of ``dof`` degrees of freedom (float or array).

    ``2 gammaincinv(dof / 2, p)``: what ``scipy.stats.chi2.ppf`` computes, bit for bit, without
    importing ``scipy.stats`` (about a second of every command's start); a scalar ``p`` and
    ``dof`` of the defaults come from a table of scipy's values (``np.float64``, as scipy's)."""
    if isinstance(p, float) and isinstance(dof, int):
        hit = _CHI2_PPF.get((p, dof))
        if hit is not None:
            return np.float64(hit)
    from scipy.special import gammaincinv

    return 2.0 * gammaincinv(np.asarray(dof, float) / 2.0, p)


@dataclass(frozen=True)
class EkfConfig:
    """Parameters of :func:`estimation.run_ekf`.

    Noise densities are continuous-time (per sqrt(Hz)); measurement noises are one-sigma per
    sample. A ``gate_probability`` p rejects a measurement whose NIS exceeds the chi-square
    quantile p of its dimension.
    """

    # --- IMU (propagation) ---
    gravity_m_s2: float = 9.81                 #: W is z up; the profile's g
    accel_nsd_m_s2_rt_hz: float = 0.002        #: floor; 0.0023..0.0048 measured at rest (peer)
    gyro_nsd_rad_s_rt_hz: float = 0.0002       #: floor; 0.0003..0.0006 measured at rest (peer)
    imu_noise_from_static: bool = True         #: raise the two above to the noise at rest
    shock_accel_m_s2: float = 30.0             #: |specific force| above: an impact (~3 g)
    shock_velocity_sigma_m_s: float = 0.5      #: velocity uncertainty an impact adds
    accel_bias_rw_m_s3_rt_hz: float = 0.002    #: slow accelerometer bias drift
    gyro_bias_rw_rad_s2_rt_hz: float = 0.0005  #: slow gyro bias drift
    # --- sonar ---
    sonar_sigma_m: float = 0.008               #: peer logs: 6 mm robust std
    landed_height_m: float = 0.11              #: sonar reading on the ground (profile)
    # --- optical flow ---
    flow_sigma_rad_s: float = 0.06             #: peer logs: 0.05..0.09 rad/s
    flow_min_height_m: float = 0.15            #: below: lens out of focus (on the ground)
    flow_max_height_m: float = 4.0             #: above: texture too small to track
    flow_min_quality: int = 40                 #: below: garbage (samples: 20..40 -> 1.9 rad/s)
    flow_good_quality: int = 150               #: below: sigma * (good / quality) (samples)
    # --- magnetometer ---
    mag_sigma_t: float = 4e-7                  #: peer logs: 3e-7 T per axis
    mag_learn_s: float = 1.0                   #: first seconds of /mag that learn the field
    mag_vector: bool = False                   #: fuse the 3 axes against the learned field
    #: vector (tilt and yaw) instead of a tilt-compensated heading (yaw only)
    mag_vector_unaided_only: bool = True       #: with mag_vector: the 3 axes only away from
    #: position fixes (unaided_gap_s), the heading near them
    mag_refine_field: bool = True              #: with mag_vector: re-learn the field vector
    #: from the first (noise-calibration) pass
    # --- camera position ---
    position_sigma_m: float = 0.02             #: peer logs: 1.4..1.9 cm
    position_use_z: bool = False               #: profile: /position z is ignored; an imported
    #: PX4 log holds the GNSS altitude there (the only height aid without sonar or baro)
    position_z_sigma_m: float = 3.0            #: GNSS altitude noise
    # --- rotor drag (multicopter specific-force model; no sonar/flow: imported PX4 logs) ---
    drag_aiding: bool = False                  #: fuse f_xy = -k v_B,xy + b_a,xy in flight
    drag_learn: bool = True                    #: learn k from the first pass (GNSS-aided)
    drag_coefficient_1_s: float = 0.15         #: k when not learned (PX4 EKF2_MCOEF default)
    drag_sigma_m_s2: float = 0.3               #: per window; replaced by the fit's scatter
    drag_window_s: float = 0.1                 #: accelerometer mean over this (10 Hz events)
    drag_min_height_m: float = 1.0             #: in flight: between the first and last fix
    #: this high above W's origin
    unaided_gap_s: float = 3.0                 #: "no position aid": farther than this from
    #: a fix (drag and, with mag_vector_unaided_only, the 3-axis magnetometer only there)
    # --- barometer (profile 1.1 /baro: imported and outdoor flights) ---
    baro_aiding: bool = True                   #: fuse /baro as height when present
    baro_sigma_m: float = 0.5                  #: per sample; rotor wash and gusts (EKF2's
    #: EKF2_BARO_NOISE is 3.5 m at its 10 Hz fusion; this is fused at the logged rate)
    baro_offset_rw_m_rt_s: float = 0.02        #: random walk of the pressure-height offset
    #: (weather, temperature): ~0.2 m per 100 s; learned against the GNSS height when present
    # --- GNSS receiver (profile 1.1 /gnss) ---
    gnss_aiding: bool = True                   #: fuse /gnss (replaces a GNSS /position)
    gnss_sigma_h_m: float = 0.5                #: floor of the horizontal noise (EKF2_GPS_P_NOISE)
    gnss_sigma_v_m: float = 1.5                #: floor of the vertical noise (used without baro)
    gnss_latency_s: float = 0.11               #: fix time = stamp - latency (EKF2_GPS_DELAY)
    gnss_lever_x_m: float = 0.0                #: antenna position in B (FLU) from the IMU, m
    gnss_lever_y_m: float = 0.0
    gnss_lever_z_m: float = 0.0
    # --- no horizontal aiding (EKF2's fake position) ---
    fake_position_when_unaided: bool = False   #: hold the last position (noaid_sigma_m) where
    #: nothing aids the horizontal states for unaided_gap_s (imported logs; the TAQS has flow)
    noaid_sigma_m: float = 10.0                #: EKF2_NOAID_NOISE
    noaid_ground_sigma_m: float = 0.5          #: EKF2's fake-position noise on the ground
    fake_position_period_s: float = 0.2        #: one pseudo-measurement per this
    # --- health verdict ---
    health_max_speed_m_s: float = 40.0         #: a multicopter's speed above this: diverged
    health_max_position_sigma_m: float = 50.0  #: a position sigma above this: diverged
    health_max_rejected_fraction: float = 0.5  #: an absolute sensor rejected more: diverged
    # --- landed: zero velocity and (profile) level attitude ---
    zupt_sigma_m_s: float = 0.003             #: velocity while landed
    level_when_landed: bool = True             #: profile: the floor is flat and level
    level_sigma_rad: float = 0.002             #: ~0.1 deg: how level the landed vehicle sits              #: horizontal velocity while landed
    landed_tolerance_m: float = 0.02           #: sonar within this of landed_height_m
    stationary_gyro_rad_s: float = 0.1         #: |gyro| below this around the sample
    stationary_accel_m_s2: float = 0.5         #: | |accel| - g | below this around the sample
    stationary_window_s: float = 0.2           #: half width of the stationarity window
    # --- measurement noise adaptation (offline: re-run with NIS-calibrated noises) ---
    noise_adaptation_iterations: int = 1       #: 0 keeps the sigmas above; 2 changes < 1 %
    # --- gating ---
    gate_probability: float = 0.9999           #: chi-square gate on the NIS
    max_consecutive_rejections: int = 5        #: then re-acquire (sonar, position, zupt:
    #: inflate the position/velocity covariance so that the measurement is believed)
    # --- initialisation ---
    init_window_s: float = 1.0                 #: static samples that set the biases
    assume_level_start: bool = True            #: profile: roll = pitch = 0 on the ground
    init_sigma_attitude_rad: float = math.radians(0.5)  #: roll, pitch at a static start
    init_sigma_yaw_rad: float = math.radians(0.1)       #: profile: yaw 0 at the start of W
    init_sigma_velocity_m_s: float = 0.02
    init_sigma_position_m: float = 0.01
    init_sigma_position_landed_m: float = 0.001  #: on the ground: W's origin and 0.11 m exactly
    init_sigma_gyro_bias_rad_s: float = 0.005
    init_sigma_accel_bias_m_s2: float = 0.05
    # --- consistency ---
    nis_probability: float = 0.95              #: two-sided bounds reported for the NIS

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool):
                continue
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"EkfConfig.{f.name}: must be a finite number, not {v!r}")
            positive = f.name.startswith(("init_", "stationary_")) or f.name.endswith(
                ("_sigma_m", "_sigma_t", "_sigma_rad_s", "_sigma_m_s", "_sigma_rad", "_rt_hz",
                 "_m_s2", "_s"))
            if f.name == "gnss_latency_s":
                positive = False
                if v < 0:
                    raise ConfigError(f"EkfConfig.{f.name}: must be >= 0, not {v!r}")
            if positive and v <= 0:
                raise ConfigError(f"EkfConfig.{f.name}: must be > 0, not {v!r}")
        for name in ("gate_probability", "nis_probability"):
            p = getattr(self, name)
            if not 0.5 < p < 1.0:
                raise ConfigError(f"EkfConfig.{name}: must be in (0.5, 1), not {p!r}")
        if not 0 < self.flow_min_height_m < self.flow_max_height_m:
            raise ConfigError("EkfConfig.flow_min_height_m: must be > 0 and below "
                              "flow_max_height_m")
        if self.max_consecutive_rejections < 1:
            raise ConfigError("EkfConfig.max_consecutive_rejections: must be >= 1")
        if not 0 <= self.noise_adaptation_iterations <= 10:
            raise ConfigError("EkfConfig.noise_adaptation_iterations: must be in 0..10")
        if self.mag_learn_s <= 0:
            raise ConfigError("EkfConfig.mag_learn_s: must be > 0")
        if not 0 <= self.flow_min_quality <= 255 or not 1 <= self.flow_good_quality <= 255:
            raise ConfigError("EkfConfig.flow_min_quality, flow_good_quality: must be in 0..255")

    @classmethod
    def for_imported_px4(cls, **overrides: object) -> EkfConfig:
        """Defaults for a PX4 log brought in by ``flightlog.import_ulog`` (no sonar, no flow).

        The floor is not assumed level, nothing is "landed" on a sonar, /position is a GNSS
        fix (metres, its z the only height aid), and the IMU sees the vibration of spinning
        rotors (measured on the X500 log: ~0.3 m/s^2 and ~0.01 rad/s per sample at 200 Hz).
        Without flow or sonar nothing but the 1 Hz fixes holds the tilt, and they drop out:
        the magnetometer is fused as a 3-axis vector (its inclination holds roll and pitch)
        and, in flight away from fixes, the rotor-drag model (learned from the flight).
        """
        base: dict[str, object] = {
            "assume_level_start": False, "level_when_landed": False, "position_use_z": True,
            "position_sigma_m": 2.0, "position_z_sigma_m": 3.0,
            "accel_nsd_m_s2_rt_hz": 0.05, "gyro_nsd_rad_s_rt_hz": 0.003,
            "mag_vector": True, "drag_aiding": True, "fake_position_when_unaided": True}
        base.update(overrides)
        return cls(**base)  # type: ignore[arg-type]

    @classmethod
    def default_for(cls, flight: Flight) -> EkfConfig:
        """The defaults that fit ``flight``: :meth:`for_imported_px4` for a PX4 import
        (metadata ``taqs.flight`` ``source = px4_ulog``, as ``flightlog.import_ulog`` writes,
        kept through an MCAP round trip), else ``EkfConfig()``."""
        if flight_record(flight).imported_px4:
            return cls.for_imported_px4()
        return cls()

    @classmethod
    def from_mapping(cls, values: dict[str, object], base: EkfConfig | None = None,
                     source: str = "config") -> EkfConfig:
        """A config with ``values`` replacing fields of ``base`` (default: the defaults).

        Raises :class:`~taqs.errors.ConfigError` naming ``source`` and the key for an unknown
        key or a value of the wrong type.
        """
        base = base or cls()
        known = {f.name: f for f in fields(cls)}
        clean: dict[str, object] = {}
        for k, v in values.items():
            if k not in known:
                raise ConfigError(f"{source}: unknown EKF parameter {k!r}")
            default = getattr(base, k)
            if isinstance(default, bool):
                if not isinstance(v, bool):
                    raise ConfigError(f"{source}: {k} must be true or false, not {v!r}")
            elif isinstance(default, int):
                if isinstance(v, bool) or not isinstance(v, int):
                    raise ConfigError(f"{source}: {k} must be an integer, not {v!r}")
            elif isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{source}: {k} must be a number, not {v!r}")
            else:
                if isinstance(v, int) and abs(v) > 1e300:  # float() would overflow
                    raise ConfigError(f"{source}: {k} must be a finite number, not an integer "
                                      "that large")
                v = float(v)
            clean[k] = v
        return dataclasses.replace(base, **clean)  # type: ignore[arg-type]

    def gate(self, dof: int) -> float:
        """NIS gate (chi-square quantile ``gate_probability`` of ``dof`` degrees of freedom)."""
        return float(chi2_ppf(self.gate_probability, dof))

    def nis_bounds(self, dof: int) -> tuple[float, float]:
        """Two-sided ``nis_probability`` bounds of a single NIS sample of ``dof``."""
        a = (1.0 - self.nis_probability) / 2.0
        return float(chi2_ppf(a, dof)), float(chi2_ppf(1.0 - a, dof))


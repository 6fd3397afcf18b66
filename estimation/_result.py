"""Result dataclasses of the EKF replay (time on axis 0)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from taqs.estimation._config import EkfConfig
from taqs.estimation._health import EkfHealth

__all__ = [
    "ERROR_STATE_NAMES",
    "AccuracySummary",
    "EstimationResult",
    "InnovationTrace",
    "NeesSummary",
    "SensorConsistency",
    "StateTrajectory",
]

ERROR_STATE_NAMES = ("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s",
                     "dtheta_x_rad", "dtheta_y_rad", "dtheta_z_rad",
                     "bg_x_rad_s", "bg_y_rad_s", "bg_z_rad_s",
                     "ba_x_m_s2", "ba_y_m_s2", "ba_z_m_s2")


@dataclass(frozen=True)
class StateTrajectory:
    """Estimated states on the IMU time base (N samples).

    Attributes
    ----------
    t_s : (N,) s since the flight's ``t0_ns``.
    position_m_W, velocity_m_s_W : (N, 3) in W (z up).
    quaternion_WB : (N, 4) unit quaternion (w, x, y, z), body to W.
    euler_rad : (N, 3) ZYX Euler angles (phi, theta, psi).
    body_rates_rad_s : (N, 3) gyro minus estimated bias, B.
    gyro_bias_rad_s : (N, 3) B. accel_bias_m_s2 : (N, 3) B.
    sigma : (N, 15) one-sigma of the error state (``ERROR_STATE_NAMES``; attitude in rad).
    smoothed : whether this is the RTS-smoothed trajectory.
    """

    t_s: np.ndarray
    position_m_W: np.ndarray
    velocity_m_s_W: np.ndarray
    quaternion_WB: np.ndarray
    euler_rad: np.ndarray
    body_rates_rad_s: np.ndarray
    gyro_bias_rad_s: np.ndarray
    accel_bias_m_s2: np.ndarray
    sigma: np.ndarray
    smoothed: bool

    def to_frame(self) -> pd.DataFrame:
        """The ``/state_estimate`` columns (thrusts NaN) plus biases and sigmas, index ``t_s``."""
        cols: dict[str, np.ndarray] = {}
        for i, c in enumerate(("x_m", "y_m", "z_m")):
            cols[c] = self.position_m_W[:, i]
        for i, c in enumerate(("vx_m_s", "vy_m_s", "vz_m_s")):
            cols[c] = self.velocity_m_s_W[:, i]
        for i, c in enumerate(("phi_rad", "theta_rad", "psi_rad")):
            cols[c] = self.euler_rad[:, i]
        for i, c in enumerate(("p_rad_s", "q_rad_s", "r_rad_s")):
            cols[c] = self.body_rates_rad_s[:, i]
        for i in range(4):
            cols[f"thrust{i + 1}_n"] = np.full(self.t_s.size, np.nan)
        for i, c in enumerate(("qw", "qx", "qy", "qz")):
            cols[c] = self.quaternion_WB[:, i]
        for i, a in enumerate("xyz"):
            cols[f"bg_{a}_rad_s"] = self.gyro_bias_rad_s[:, i]
        for i, a in enumerate("xyz"):
            cols[f"ba_{a}_m_s2"] = self.accel_bias_m_s2[:, i]
        for i, n in enumerate(ERROR_STATE_NAMES):
            cols[f"sigma_{n}"] = self.sigma[:, i]
        return pd.DataFrame(cols, index=pd.Index(self.t_s, name="t_s"))


@dataclass(frozen=True)
class InnovationTrace:
    """Innovations of one sensor, one row per event (M).

    ``t_s`` (M,) stamp; ``innovation`` (M, dof) measured minus predicted (rad, rad/s, m, m/s
    as the sensor); ``nis`` (M,) ``y^T S^-1 y`` (NaN when out of range); ``status`` (M,)
    0 used, 1 rejected by the gate, 2 out of the sensor's working range, 3 accepted after
    ``max_consecutive_rejections``; ``gate`` the NIS gate; ``bounds`` the two-sided bounds.
    """

    sensor: str
    dof: int
    t_s: np.ndarray
    innovation: np.ndarray
    nis: np.ndarray
    status: np.ndarray
    gate: float
    bounds: tuple[float, float]


@dataclass(frozen=True)
class SensorConsistency:
    """Counts and NIS statistics of one sensor.

    ``n_used`` includes forced accepts; ``skipped`` counts what never reached the filter
    (no echo, quality 0, ...); ``within_bounds`` is the fraction of used events whose NIS lies
    in ``bounds``; ``nis_mean`` should be near ``dof`` for a consistent filter. ``pseudo``
    marks the landed constraints (``zupt``, ``level``: near-exact by construction) and the
    rotor-drag model (``drag``: sigma raised for correlated residuals); their NIS sits below
    the lower bound and is not a consistency check.
    """

    sensor: str
    dof: int
    n_events: int
    n_used: int
    n_rejected: int
    n_forced: int
    n_out_of_range: int
    skipped: dict[str, int]
    nis_mean: float
    within_bounds: float
    bounds: tuple[float, float]
    pseudo: bool = False


@dataclass(frozen=True)
class NeesSummary:
    """NEES of one state block (3 dof) against ground truth over ``n`` samples."""

    block: str
    n: int
    mean: float
    within_bounds: float
    bounds: tuple[float, float]


@dataclass(frozen=True)
class AccuracySummary:
    """RMS errors against ground truth over the airborne samples (``n``, truth z above
    ``airborne_height_m``): roll, pitch, yaw in degrees, horizontal speed error m/s, height m,
    horizontal position m."""

    n: int
    airborne_height_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    velocity_h_m_s: float
    height_m: float
    position_h_m: float


@dataclass(frozen=True)
class EstimationResult:
    """What :func:`estimation.run_ekf` returns.

    ``states`` is the smoothed trajectory when smoothing ran, else the filtered one;
    ``filtered`` is always the forward filter. ``innovations`` and ``consistency`` are keyed by
    sensor (``sonar``, ``flow``, ``mag``, ``position``, ``zupt``); ``nees`` and ``accuracy``
    (keyed ``filtered`` / ``smoothed``) are filled when the flight has ``/ground_truth``.
    ``noise`` holds the noise values the final pass used (the config's after the IMU noise at
    rest and the NIS-based measurement-noise adaptation), ``declination_rad`` the learned
    direction of the magnetic field in W.
    ``success`` is False with a ``message`` when the filter diverged (non-finite state).
    ``health`` is the run's verdict (:class:`estimation._health.EkfHealth`: ``ok``,
    ``degraded`` with the unobservable states and their spans, ``diverged``).
    """

    states: StateTrajectory
    filtered: StateTrajectory
    innovations: dict[str, InnovationTrace]
    consistency: dict[str, SensorConsistency]
    nees: dict[str, dict[str, NeesSummary]] = field(default_factory=dict)
    accuracy: dict[str, AccuracySummary] = field(default_factory=dict)
    declination_rad: float = 0.0
    noise: dict[str, float] = field(default_factory=dict)
    start: str = ""
    success: bool = True
    message: str = ""
    config: EkfConfig = field(default_factory=EkfConfig)
    health: EkfHealth = field(default_factory=EkfHealth)

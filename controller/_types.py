"""Inputs and output of :meth:`controller.RobustController.step` (frozen dataclasses).

Frames per ``docs/log-profile.md``: W is z-up with x the initial heading, B is FLU, Euler angles are
ZYX (``R_WB = Rz(psi) Ry(theta) Rx(phi)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from taqs.errors import ConfigError

__all__ = ["ControlOutput", "Setpoint", "StateEstimate"]


def _vec(obj: object, name: str, n: int = 3) -> None:
    value = np.asarray(getattr(obj, name), dtype=float)
    if value.shape != (n,):
        raise ConfigError(f"{type(obj).__name__}.{name}: expected shape ({n},), "
                          f"got {value.shape}")
    value.setflags(write=False)
    object.__setattr__(obj, name, value)


@dataclass(frozen=True, eq=False)
class StateEstimate:
    """The state the controller acts on (the onboard estimate, or the truth in tests).

    Attributes
    ----------
    position_m_W : ndarray, shape (3,)
        Position of the centre of mass in W, m (z = height above the ground).
    velocity_m_s_W : ndarray, shape (3,)
        Velocity in W, m/s.
    euler_rad : ndarray, shape (3,)
        ZYX Euler angles (phi, theta, psi), rad.
    body_rates_rad_s : ndarray, shape (3,)
        Angular velocity of B relative to W, expressed in B (p, q, r), rad/s.
    """

    position_m_W: np.ndarray
    velocity_m_s_W: np.ndarray
    euler_rad: np.ndarray
    body_rates_rad_s: np.ndarray

    def __post_init__(self) -> None:
        for name in ("position_m_W", "velocity_m_s_W", "euler_rad", "body_rates_rad_s"):
            _vec(self, name)

    @classmethod
    def at_rest(cls, position_m_W: tuple[float, float, float] = (0.0, 0.0, 0.11),
                yaw_rad: float = 0.0) -> StateEstimate:
        """A vehicle at rest, level, at ``position_m_W`` (default: on the ground)."""
        return cls(np.asarray(position_m_W, float), np.zeros(3), np.array([0.0, 0.0, yaw_rad]),
                   np.zeros(3))


@dataclass(frozen=True, eq=False)
class Setpoint:
    """References of the position loop (the ``/setpoint`` message).

    Attributes
    ----------
    position_m_W, velocity_m_s_W, acceleration_m_s2_W : ndarray, shape (3,)
        Desired position (m), velocity (m/s) and acceleration (m/s^2) in W.
    yaw_rad, yaw_rate_rad_s, yaw_acc_rad_s2 : float
        Desired yaw psi_d (rad) and its first two derivatives.
    """

    position_m_W: np.ndarray
    velocity_m_s_W: np.ndarray
    acceleration_m_s2_W: np.ndarray
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    yaw_acc_rad_s2: float = 0.0

    def __post_init__(self) -> None:
        for name in ("position_m_W", "velocity_m_s_W", "acceleration_m_s2_W"):
            _vec(self, name)
        for name in ("yaw_rad", "yaw_rate_rad_s", "yaw_acc_rad_s2"):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise ConfigError(f"Setpoint.{name}: must be finite, got {value!r}")
            object.__setattr__(self, name, value)

    @classmethod
    def hold(cls, position_m_W: tuple[float, float, float], yaw_rad: float = 0.0) -> Setpoint:
        """Hold a fixed position and yaw (zero velocity and acceleration)."""
        return cls(np.asarray(position_m_W, float), np.zeros(3), np.zeros(3), float(yaw_rad))


@dataclass(frozen=True, eq=False)
class ControlOutput:
    """What the controller commands at one step (mirrors the ``/control`` message).

    Attributes
    ----------
    t_s : float
        Time of the step, s.
    thrust_n : ndarray, shape (n_rotors,)
        Commanded rotor thrusts f_1..f_n after the mixer's limits, N.
    u_n : ndarray, shape (4,)
        ``u1..u4`` actually applied, i.e. ``M @ thrust_n`` (after saturation), N. For the '+'
        frame ``u1 = f2 - f4``, ``u2 = f1 - f3``, ``u3 = f1 - f2 + f3 - f4``, ``u4 = sum f``.
    attitude_setpoint_rad : ndarray, shape (3,)
        (phi_d, theta_d, psi_d), rad.
    u_pd_n : ndarray, shape (3,)
        PD part of the commanded u1..u3, N.
    u_sc_n : ndarray, shape (3,)
        Robust-compensator part of the commanded u1..u3, N (zeros without the compensator).
    armed : bool
        False before arming and after the landing cut-off (then all thrusts are 0).
    u_cmd_n : ndarray, shape (4,)
        ``u1..u4`` asked of the mixer before saturation (``u_pd + u_sc`` and the height law), N.
    saturated : bool
        True when the mixer had to change ``u_cmd_n`` to respect the thrust limits.
    """

    t_s: float
    thrust_n: np.ndarray
    u_n: np.ndarray
    attitude_setpoint_rad: np.ndarray
    u_pd_n: np.ndarray
    u_sc_n: np.ndarray
    armed: bool
    u_cmd_n: np.ndarray
    saturated: bool

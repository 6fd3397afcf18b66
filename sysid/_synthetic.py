"""A closed-form synthetic flight of the identification model, for tests and benchmarks.

Pure function of its parameters and an explicit ``np.random.Generator``: the attitude rates
follow ``omega' = b u_act + c w + d + process noise`` exactly (the model :mod:`sysid.attitude`
fits), under a PD attitude loop with a multisine excitation on top, with first-order motors and
a transport delay; the height follows ``a_z = u4_act (1 + k_ge / h^2) / m - k_z v_z``.
Gyro white noise is added to the measured rates. This is the first rung of the test ladder:
the truth is known exactly and the model is right, so the estimates must cover it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._actuator import actuator_response
from ._data import ChannelData

__all__ = ["SyntheticTruth", "synthetic_flight"]


@dataclass(frozen=True)
class SyntheticTruth:
    """True parameters of :func:`synthetic_flight` (units as in PARAMS.json)."""

    b: tuple[float, float, float] = (9.7, 9.9, 0.19)       # rad/s^2/N
    c: tuple[float, float, float] = (-0.7, 0.7, 0.0)        # 1
    d: tuple[float, float, float] = (0.05, -0.03, 0.01)     # rad/s^2
    tau_m_s: float = 0.03
    delay_s: float = 0.01
    mass_kg: float = 1.5
    drag_per_s: tuple[float, float, float] = (0.3, 0.3, 0.2)  # 1/s
    gyro_noise_rad_s: float = 0.005
    accel_noise_m_s2: float = 0.05
    process_noise_rad_s2: float = 0.5   # white angular-acceleration noise (turbulence), rms

    def __post_init__(self) -> None:
        if self.tau_m_s < 0 or self.delay_s < 0 or self.mass_kg <= 0:
            raise ValueError("tau_m_s, delay_s must be >= 0 and mass_kg > 0")


def synthetic_flight(truth: SyntheticTruth, rng: np.random.Generator, *, duration_s: float = 60.0,
                     rate_hz: float = 100.0, excitation: float = 1.0,
                     name: str = "synthetic") -> ChannelData:
    """Simulate a hovering vehicle with attitude excitation; see the module docstring.

    Parameters
    ----------
    excitation : float
        Multisine amplitude on u1..u3 relative to the default (0: plain hover under noise).
    """
    dt = 1.0 / rate_hz
    n = int(round(duration_s * rate_hz))
    t = dt * np.arange(n)
    g = 9.81
    hover = truth.mass_kg * g
    freqs = np.array([0.3, 0.7, 1.3, 2.1, 3.4, 5.0])
    phases = rng.uniform(0, 2 * np.pi, (3, freqs.size))
    amp = np.array([0.25, 0.25, 1.0]) * excitation
    exc = np.column_stack([amp[k] * np.sin(2 * np.pi * freqs[None, :] * t[:, None]
                                           + phases[k]).sum(axis=1) / np.sqrt(freqs.size)
                           for k in range(3)])
    b, c, d = np.array(truth.b), np.array(truth.c), np.array(truth.d)
    kp, kd = np.array([6.0, 6.0, 4.0]), np.array([2.0, 2.0, 2.0])
    ang = np.zeros(3)
    w = np.zeros(3)
    u_cmd = np.zeros((n, 4))
    rates = np.zeros((n, 3))
    alpha = np.exp(-dt / truth.tau_m_s) if truth.tau_m_s > 0 else 0.0
    kdel = int(round(truth.delay_s / dt))
    ua = np.zeros(4)
    ua[3] = hover
    hist = [np.array([0, 0, 0, hover])] * (kdel + 1)
    z, vz = 0.5, 0.0
    zs, vzs, acc_z = np.zeros(n), np.zeros(n), np.zeros(n)
    wn = truth.process_noise_rad_s2 * rng.standard_normal((n, 3))
    for i in range(n):
        rates[i] = w
        zs[i], vzs[i] = z, vz
        # PD on attitude (with the nominal b) plus the excitation, in newtons
        u = (-kp * ang - kd * w) / b + exc[i]
        u4 = hover + truth.mass_kg * (-2.5 * (z - 0.5) - 2.0 * vz)
        cmd = np.concatenate([u, [u4]])
        u_cmd[i] = cmd
        hist.append(cmd)
        delayed = hist[-1 - kdel]
        hist = hist[-(kdel + 2):]
        # first-order motor: the step is driven by the actual value at its end (the
        # convention of sysid.actuator_response's default)
        ua = alpha * ua + (1 - alpha) * delayed
        umean = ua
        coup = np.array([w[1] * w[2], w[0] * w[2], w[0] * w[1]])
        wdot = b * umean[:3] + c * coup + d + wn[i]
        w = w + wdot * dt
        ang = ang + w * dt
        az = umean[3] / truth.mass_kg - truth.drag_per_s[2] * vz
        acc_z[i] = az
        vz = vz + (az - g) * dt
        z = z + vz * dt
    gyro = rates + truth.gyro_noise_rad_s * rng.standard_normal((n, 3))
    accel = np.column_stack([np.zeros(n), np.zeros(n), acc_z])
    accel = accel + truth.accel_noise_m_s2 * rng.standard_normal((n, 3))
    v_W = np.column_stack([np.zeros(n), np.zeros(n), vzs])
    c1, c2, c3, c4 = u_cmd.T       # mixer inverse: f1..f4 from u1..u4
    thrust = 0.25 * np.column_stack([c4 + 2 * c2 + c3, c4 + 2 * c1 - c3, c4 - 2 * c2 + c3,
                                     c4 - 2 * c1 - c3])
    return ChannelData(t_s=t, rates_rad_s=gyro, u_cmd=u_cmd, thrust_cmd_n=thrust,
                       accel_B_m_s2=accel, v_W_m_s=v_W, euler_rad=np.zeros((n, 3)), z_m=zs,
                       armed=np.ones(n, bool), name=name, rate_source="synthetic gyro",
                       state_source="synthetic truth")


_ = actuator_response  # the simulator steps the same first-order lag inline (checked in tests)

"""Sampled-data analysis of the controller's loops with an actuator model.

Each loop is the continuous plant (double integrator with the true input gain, first-order
motor lag ``1/(tau p + 1)`` and a transport delay), driven through a zero-order hold at the
loop rate and closed by the controller exactly as :class:`controller.RobustController` runs it
(PD on the sampled angle and rate, the ZOH-discretised compensator of eq. 12 fed the same
input, the height and horizontal laws at the position rate). The delay ``d = N T + tau_f`` is
discretised exactly (Astrom and Wittenmark: ``x[k+1] = Phi x[k] + G0 u[k-N] + G1 u[k-N-1]``).
The horizontal loop is multirate: the attitude loop at 100 Hz inside, lifted over one position
period (``Phi^4``), closed by the position law at 25 Hz (linearised arcsin, small angles).

Results are :class:`LoopAnalysis`: discrete poles, their equivalent s-plane poles
``ln(z) / T``, natural frequency and damping of each, stability.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

from taqs.controller._compensator import compensator_state_space, discretize_zoh
from taqs.controller._params import ControllerGains, NominalVehicle, PositionGains
from taqs.errors import ConfigError

__all__ = [
    "LoopAnalysis",
    "PlantModel",
    "attitude_loop",
    "attitude_step",
    "excitation_response",
    "height_loop",
    "horizontal_loop",
    "sampled_plant",
]


@dataclass(frozen=True)
class PlantModel:
    """The plant a loop is analysed on (the truth, which may differ from the nominal values).

    Attributes
    ----------
    b : tuple of 3 float
        True input gains ``(b_phi, b_theta, b_psi)``, rad/s^2 per N.
    mass_kg : float
        True mass, kg.
    motor_time_constant_s : float
        First-order motor lag, s (0: none).
    delay_s : float
        Transport delay from command to thrust, s (computation, ESC, sampling of the estimate).
    g_m_s2 : float
        Gravity, m/s^2.
    """

    b: tuple[float, float, float] = (13.0, 13.0, 0.016 / 0.045)
    mass_kg: float = 1.5
    motor_time_constant_s: float = 0.035
    delay_s: float = 0.0
    g_m_s2: float = 9.81

    def __post_init__(self) -> None:
        b = tuple(float(v) for v in self.b)
        if len(b) != 3 or not all(v > 0 and math.isfinite(v) for v in b):
            raise ConfigError(f"PlantModel.b: expected 3 positive values, got {self.b!r}")
        object.__setattr__(self, "b", b)
        for name in ("mass_kg", "g_m_s2"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"PlantModel.{name}: must be positive")
        for name in ("motor_time_constant_s", "delay_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"PlantModel.{name}: must be finite and >= 0, got {v!r}")

    @classmethod
    def from_vehicle(cls, vehicle: NominalVehicle, **overrides: float) -> PlantModel:
        """The nominal vehicle as a plant (``b = b^N``, its motor lag and delay)."""
        kw: dict = dict(b=tuple(vehicle.b_n.tolist()), mass_kg=vehicle.mass_kg,
                        motor_time_constant_s=vehicle.motor_time_constant_s,
                        delay_s=vehicle.motor_delay_s, g_m_s2=vehicle.g_m_s2)
        kw.update(overrides)
        return cls(**kw)


@dataclass(frozen=True, eq=False)
class LoopAnalysis:
    """Closed-loop poles of one sampled loop.

    Attributes
    ----------
    name : str
    period_s : float
        Sample period of the (outer) loop, s.
    poles_z : ndarray, shape (n,)
        Discrete closed-loop poles.
    poles_s : ndarray, shape (n,)
        Equivalent continuous poles ``ln(z) / T``, rad/s (-inf for z = 0).
    wn_rad_s : ndarray, shape (n,)
        Natural frequency ``|s|``, rad/s.
    zeta : ndarray, shape (n,)
        Damping ``-Re(s) / |s|`` (1 for z = 0).
    design_poles_s : ndarray
        The continuous poles the gains were designed for (no sampling, lag or delay).
    """

    name: str
    period_s: float
    poles_z: np.ndarray
    poles_s: np.ndarray
    wn_rad_s: np.ndarray
    zeta: np.ndarray
    design_poles_s: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def spectral_radius(self) -> float:
        """``max |z|``: below 1 for a stable loop."""
        return float(np.max(np.abs(self.poles_z)))

    @property
    def stable(self) -> bool:
        return self.spectral_radius < 1.0

    @property
    def min_damping(self) -> float:
        """Smallest damping ratio over the closed-loop poles."""
        return float(np.min(self.zeta))

    def dominant(self) -> tuple[complex, float, float]:
        """The pole nearest the unit circle: (z, wn rad/s, zeta)."""
        i = int(np.argmax(np.abs(self.poles_z)))
        return complex(self.poles_z[i]), float(self.wn_rad_s[i]), float(self.zeta[i])


def _analysis(name: str, A_cl: np.ndarray, T: float, design: np.ndarray) -> LoopAnalysis:
    import control   # here, not at module load: attitude_step (the report's) never needs it

    sys = control.ss(A_cl, np.zeros((A_cl.shape[0], 1)), np.zeros((1, A_cl.shape[0])), 0, T)
    z = np.asarray(sys.poles(), complex)
    z = z[np.argsort(-np.abs(z))]
    with np.errstate(divide="ignore"):
        s = np.where(np.abs(z) > 1e-12, np.log(z.astype(complex)) / T, -np.inf + 0j)
    wn = np.abs(s)
    zeta = np.where(np.isfinite(wn) & (wn > 0), -s.real / np.where(wn > 0, wn, 1.0), 1.0)
    return LoopAnalysis(name, T, z, s, wn, zeta, np.asarray(design, complex))


def sampled_plant(Ac: np.ndarray, Bc: np.ndarray, T: float, delay_s: float
                  ) -> tuple[np.ndarray, list[np.ndarray]]:
    """ZOH discretisation of ``x' = Ac x + Bc u(t - d)`` with an exact delay.

    Returns
    -------
    Phi : ndarray, shape (n, n)
    G : list of ndarray, each shape (n,)
        ``G[j]`` multiplies ``u[k - j]``: ``x[k+1] = Phi x[k] + sum_j G[j] u[k - j]``.
    """
    n = Ac.shape[0]
    b = Bc.reshape(n, 1)
    N = int(math.floor(delay_s / T + 1e-9))
    tau = delay_s - N * T
    Phi = expm(Ac * T)
    G = [np.zeros(n) for _ in range(N + 2)]
    if tau < 1e-12:
        G[N] = discretize_zoh(Ac, b, T)[1].ravel()
        G.pop()
    else:
        G[N] = discretize_zoh(Ac, b, T - tau)[1].ravel()
        G[N + 1] = (expm(Ac * (T - tau)) @ discretize_zoh(Ac, b, tau)[1]).ravel()
    return Phi, G


def _close(Phi: np.ndarray, G: list[np.ndarray], Kx: np.ndarray, Kc: np.ndarray,
           Kr: float, Ac: np.ndarray, Bx: np.ndarray, Bu: np.ndarray, Br: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
    """Closed loop of the sampled plant with ``u = Kx x + Kc xi + Kr r`` and
    ``xi+ = Ac xi + Bx x + Bu u + Br r``. State ``(x, u[k-1..k-m], xi)``; returns (A, B_r)."""
    n, nc, m = Phi.shape[0], Ac.shape[0], len(G) - 1
    N = n + m + nc
    A = np.zeros((N, N))
    Br_cl = np.zeros(N)
    # u_k as a row on the state, plus Kr r
    u_row = np.zeros(N)
    u_row[:n] = Kx
    u_row[n + m:] = Kc
    A[:n, :n] = Phi
    A[:n, :] += np.outer(G[0], u_row)
    Br_cl[:n] += G[0] * Kr
    for j in range(1, m + 1):
        A[:n, n + j - 1] += G[j]
    if m:
        A[n, :] = u_row
        Br_cl[n] = Kr
        for j in range(1, m):
            A[n + j, n + j - 1] = 1.0
    if nc:
        A[n + m:, :n] += Bx
        A[n + m:, n + m:] += Ac
        A[n + m:, :] += np.outer(Bu, u_row)
        Br_cl[n + m:] += Bu * Kr + Br
    return A, Br_cl


def _attitude_plant(b: float, tau: float, extra_horizontal: float | None = None
                    ) -> tuple[np.ndarray, np.ndarray, int]:
    """Continuous plant (angle, rate[, motor]) or (X, VX, angle, rate[, motor]).

    Returns A, B and the index of the angle state."""
    lag = tau > 0
    n0 = 2 if extra_horizontal is None else 4
    n = n0 + (1 if lag else 0)
    A = np.zeros((n, n))
    B = np.zeros(n)
    ia = n0 - 2
    if extra_horizontal is not None:
        A[0, 1] = 1.0
        A[1, ia] = extra_horizontal
    A[ia, ia + 1] = 1.0
    if lag:
        A[ia + 1, n - 1] = b
        A[n - 1, n - 1] = -1.0 / tau
        B[n - 1] = 1.0 / tau
    else:
        B[ia + 1] = b
    return A, B, ia


def _attitude_controller(gains: ControllerGains, channel: int, b_n: float, T: float,
                         n: int, ia: int, use_compensator: bool):
    ag, cg = gains.attitude, gains.compensator
    kp, kd = float(ag.kp[channel]), float(ag.kd[channel])
    Kx = np.zeros(n)
    Kx[ia], Kx[ia + 1] = -kp, -kd
    Kr = kp
    if not use_compensator:
        z = np.zeros((0, 0))
        return Kx, np.zeros(0), Kr, z, np.zeros((0, n)), np.zeros(0), np.zeros(0)
    g1, g2 = float(cg.g1[channel]), float(cg.g2[channel])
    A, B, _, _ = compensator_state_space(g1, g2, b_n)
    Ad, Bd = discretize_zoh(A, B, T)
    k = g1 * g2 / b_n
    Kx[ia] -= k
    Kr += k
    Kc = np.array([0.0, k])
    Bx = np.zeros((2, n))
    Bx[:, ia] = Bd[:, 0]
    return Kx, Kc, Kr, Ad, Bx, Bd[:, 1], -Bd[:, 0]


def attitude_loop(gains: ControllerGains, vehicle: NominalVehicle, plant: PlantModel, *,
                  channel: int = 0, rate_hz: float = 100.0,
                  use_compensator: bool = True) -> LoopAnalysis:
    """Discrete closed-loop poles of one attitude channel (0 roll, 1 pitch, 2 yaw).

    The design poles are the roots of ``p^2 + b^N k_d p + b^N k_p`` (PD alone, continuous).
    """
    if channel not in (0, 1, 2):
        raise ConfigError(f"channel: expected 0, 1 or 2, got {channel!r}")
    T = 1.0 / rate_hz
    b_n = float(vehicle.b_n[channel])
    Ac, Bc, ia = _attitude_plant(plant.b[channel], plant.motor_time_constant_s)
    Phi, G = sampled_plant(Ac, Bc, T, plant.delay_s)
    Kx, Kc, Kr, Acz, Bx, Bu, Br = _attitude_controller(gains, channel, b_n, T, Ac.shape[0], ia,
                                                       use_compensator)
    A_cl, _ = _close(Phi, G, Kx, Kc, Kr, Acz, Bx, Bu, Br)
    kp, kd = float(gains.attitude.kp[channel]), float(gains.attitude.kd[channel])
    design = np.roots([1.0, b_n * kd, b_n * kp])
    name = ("roll", "pitch", "yaw")[channel] + (" PD+SC" if use_compensator else " PD")
    return _analysis(name, A_cl, T, design)


def attitude_step(gains: ControllerGains, vehicle: NominalVehicle, plant: PlantModel, *,
                  channel: int = 0, rate_hz: float = 100.0, use_compensator: bool = True,
                  duration_s: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Unit step response of one attitude channel: angle setpoint (rad) to angle (rad).

    The sampled loop of :func:`attitude_loop` (plant with motor lag and exact delay, PD and
    compensator as the controller runs them), driven by a unit step of the setpoint at
    ``t = 0`` from rest.

    Returns
    -------
    t_s : ndarray, shape (n,)
        0, T, 2T, ... up to ``duration_s``.
    angle : ndarray, shape (n,)
        The angle (rad per rad of setpoint step) at those samples.
    """
    if channel not in (0, 1, 2):
        raise ConfigError(f"channel: expected 0, 1 or 2, got {channel!r}")
    if not duration_s > 0:
        raise ConfigError(f"duration_s must be > 0, not {duration_s!r}")
    T = 1.0 / rate_hz
    Ac, Bc, ia = _attitude_plant(plant.b[channel], plant.motor_time_constant_s)
    Phi, G = sampled_plant(Ac, Bc, T, plant.delay_s)
    Kx, Kc, Kr, Acz, Bx, Bu, Br = _attitude_controller(gains, channel, float(vehicle.b_n[channel]),
                                                       T, Ac.shape[0], ia, use_compensator)
    A_cl, B_r = _close(Phi, G, Kx, Kc, Kr, Acz, Bx, Bu, Br)
    n = round(duration_s / T) + 1
    x = np.zeros(A_cl.shape[0])
    y = np.empty(n)
    for k in range(n):
        y[k] = x[ia]
        x = A_cl @ x + B_r
    return T * np.arange(n), y


def excitation_response(gains: ControllerGains, vehicle: NominalVehicle, plant: PlantModel,
                        freqs_hz: np.ndarray, *, channel: int = 0, rate_hz: float = 100.0,
                        use_compensator: bool = True
                        ) -> tuple[np.ndarray, np.ndarray, float]:
    """Closed-loop response to an input added to ``u_k`` (an identification excitation).

    The sampled loop of :func:`attitude_loop` with ``r`` added to the controller's output
    (the compensator is fed the applied input, excitation included, as the controller runs
    it). Returns the complex responses at ``freqs_hz`` (N per N) from ``r`` to the applied
    command ``u_k`` and to the actuated input (the motor's output; the delayed command
    without a lag), and the loop's spectral radius (``>= 1``: unstable, no steady state).
    """
    if channel not in (0, 1, 2):
        raise ConfigError(f"channel: expected 0, 1 or 2, got {channel!r}")
    T = 1.0 / rate_hz
    Ac, Bc, ia = _attitude_plant(plant.b[channel], plant.motor_time_constant_s)
    n = Ac.shape[0]
    Phi, G = sampled_plant(Ac, Bc, T, plant.delay_s)
    Kx, Kc, _, Acz, Bx, Bu, Br = _attitude_controller(gains, channel, float(vehicle.b_n[channel]),
                                                      T, n, ia, use_compensator)
    A, B = _close(Phi, G, Kx, Kc, 1.0, Acz, Bx, Bu, np.zeros_like(Br))
    m = len(G) - 1
    u_row = np.zeros(A.shape[0])
    u_row[:n] = Kx
    u_row[n + m:] = Kc
    z = np.exp(2j * np.pi * np.asarray(freqs_hz, float) * T)
    eye = np.eye(A.shape[0])
    h_u = np.empty(z.size, complex)
    h_a = np.empty(z.size, complex)
    for i, zi in enumerate(z):
        x = np.linalg.solve(zi * eye - A, B)
        h_u[i] = u_row @ x + 1.0
        h_a[i] = x[n - 1] if plant.motor_time_constant_s > 0 else h_u[i] * np.exp(
            -2j * np.pi * freqs_hz[i] * plant.delay_s)
    return h_u, h_a, float(np.max(np.abs(np.linalg.eigvals(A))))


def height_loop(position: PositionGains, plant: PlantModel, *, rate_hz: float = 25.0,
                mass_nominal_kg: float | None = None) -> LoopAnalysis:
    """Discrete closed-loop poles of the height loop (height law at ``rate_hz``).

    Plant ``z'' = (u4 - m g) / m`` through the motor lag and delay; law
    ``u4 = m^N (-kzp e - kzd e' + g)`` linearised at hover (level).
    """
    T = 1.0 / rate_hz
    tau = plant.motor_time_constant_s
    m_n = plant.mass_kg if mass_nominal_kg is None else mass_nominal_kg
    if tau > 0:
        Ac = np.array([[0, 1, 0], [0, 0, 1 / plant.mass_kg], [0, 0, -1 / tau]], float)
        Bc = np.array([0, 0, 1 / tau])
    else:
        Ac = np.array([[0, 1], [0, 0]], float)
        Bc = np.array([0, 1 / plant.mass_kg])
    Phi, G = sampled_plant(Ac, Bc, T, plant.delay_s)
    Kx = np.zeros(Ac.shape[0])
    Kx[0], Kx[1] = -m_n * position.kzp, -m_n * position.kzd
    A_cl, _ = _close(Phi, G, Kx, np.zeros(0), 0.0, np.zeros((0, 0)),
                     np.zeros((0, Ac.shape[0])), np.zeros(0), np.zeros(0))
    return _analysis("height", A_cl, T, np.roots([1.0, position.kzd, position.kzp]))


def horizontal_loop(gains: ControllerGains, vehicle: NominalVehicle, plant: PlantModel, *,
                    axis: str = "x", attitude_rate_hz: float = 100.0,
                    position_rate_hz: float = 25.0, use_compensator: bool = True
                    ) -> LoopAnalysis:
    """Discrete closed-loop poles of the horizontal loop with the attitude loop inside.

    ``x'' = g theta`` (``y'' = -g phi``), theta driven by the pitch (roll) channel at the
    attitude rate, theta_d = -(kxp e + kxd e') / g from the simplified law at the position
    rate (held in between). The attitude rate must be an integer multiple of the position
    rate. Design poles: roots of ``p^2 + kxd p + kxp``.
    """
    if axis not in ("x", "y"):
        raise ConfigError(f"axis: expected 'x' or 'y', got {axis!r}")
    ratio = attitude_rate_hz / position_rate_hz
    n_in = int(round(ratio))
    if abs(ratio - n_in) > 1e-9 or n_in < 1:
        raise ConfigError("horizontal_loop: attitude_rate_hz must be an integer multiple of "
                          "position_rate_hz")
    channel = 1 if axis == "x" else 0
    T = 1.0 / attitude_rate_hz
    # y'' = -g phi and phi_d = +(kyp e + kyd e')/g: the same loop as x with the sign folded in
    Ac, Bc, ia = _attitude_plant(plant.b[channel], plant.motor_time_constant_s,
                                 extra_horizontal=plant.g_m_s2)
    Phi, G = sampled_plant(Ac, Bc, T, plant.delay_s)
    Kx, Kc, Kr, Acz, Bx, Bu, Br = _attitude_controller(gains, channel,
                                                       float(vehicle.b_n[channel]), T,
                                                       Ac.shape[0], ia, use_compensator)
    A_in, B_in = _close(Phi, G, Kx, Kc, Kr, Acz, Bx, Bu, Br)
    A_lift = np.linalg.matrix_power(A_in, n_in)
    B_lift = sum(np.linalg.matrix_power(A_in, j) @ B_in for j in range(n_in))
    pg = gains.position
    kp, kd = (pg.kxp, pg.kxd) if axis == "x" else (pg.kyp, pg.kyd)
    K_out = np.zeros(A_in.shape[0])
    K_out[0], K_out[1] = -kp / vehicle.g_m_s2, -kd / vehicle.g_m_s2
    A_cl = A_lift + np.outer(B_lift, K_out)
    return _analysis(f"horizontal {axis}" + (" PD+SC" if use_compensator else " PD"), A_cl,
                     n_in * T, np.roots([1.0, kd, kp]))

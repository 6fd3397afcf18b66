"""Analysis of the controller with python-control (offline; never called by the step).

Continuous design (paper Sections 3 and 4)

- :func:`attitude_matrices` -- A, B, K and ``A_H = A - B K`` of the PD attitude loop (6 states)
- :func:`is_hurwitz` -- all eigenvalues in the open left half plane
- :func:`place_attitude_gains`, :func:`place_position_gains` -- pole placement (Remark 4)
- :func:`compensator_filter`, :func:`filter_bandwidth` -- F_i(p) and its -3 dB bandwidth
- :func:`gamma_theorem1` -- gamma of Theorem 1, the L1 norm (max row sum) of the impulse
  response of ``(pI - A_H)^{-1} B (I - F)``

Sampled-data loops with actuator (:mod:`controller.loops`) are re-exported here:
:class:`PlantModel`, :class:`LoopAnalysis`, :func:`attitude_loop`, :func:`height_loop`,
:func:`horizontal_loop`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np

from taqs.controller._loops import (
    LoopAnalysis, PlantModel, attitude_loop, height_loop, horizontal_loop,
)
from taqs.controller._params import AttitudeGains, CompensatorGains, PositionGains
from taqs.errors import ConfigError

__all__ = [
    "GammaResult",
    "LoopAnalysis",
    "PlantModel",
    "attitude_loop",
    "attitude_matrices",
    "compensator_filter",
    "filter_bandwidth",
    "gamma_theorem1",
    "height_loop",
    "horizontal_loop",
    "is_hurwitz",
    "place_attitude_gains",
    "place_position_gains",
]


def attitude_matrices(gains: AttitudeGains, b_n: Sequence[float]
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Matrices of the attitude error dynamics ``x' = A x + B u`` with ``u = -K x``.

    Parameters
    ----------
    gains : AttitudeGains
        PD gains, N/rad and N s/rad.
    b_n : sequence of 3 float
        Nominal input gains ``(b_phi^N, b_theta^N, b_psi^N)``, rad/s^2 per N.

    Returns
    -------
    A : ndarray, shape (6, 6)
        ``[[0, I], [0, 0]]`` on ``x = (x1, x2, x3, x4, x5, x6)``.
    B : ndarray, shape (6, 3)
        Rows 4 to 6 carry ``diag(b^N)``.
    K : ndarray, shape (3, 6)
        ``[diag(kp), diag(kd)]`` (row 1, column 4 is ``k1d``).
    A_H : ndarray, shape (6, 6)
        ``A - B K``.
    """
    b = np.asarray(b_n, float)
    if b.shape != (3,) or not np.all(b > 0):
        raise ConfigError(f"b_n: expected 3 positive values, got {b_n!r}")
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    B = np.zeros((6, 3))
    B[3:, :] = np.diag(b)
    K = np.hstack([np.diag(gains.kp), np.diag(gains.kd)])
    return A, B, K, A - B @ K


def is_hurwitz(A: np.ndarray, margin: float = 0.0) -> bool:
    """True when every eigenvalue of ``A`` has real part below ``-margin``."""
    return bool(np.all(np.linalg.eigvals(np.asarray(A, float)).real < -margin))


def _place2(b: float, poles: Sequence[complex]) -> tuple[float, float]:
    """(kp, kd) of ``u = -kp x - kd x'`` on ``x'' = b u`` placing ``poles`` (python-control)."""
    p = np.asarray(poles, complex)
    if p.shape != (2,):
        raise ConfigError(f"poles: expected 2 per channel, got {poles!r}")
    if not (np.all(p.real < 0) and np.isclose(p[0].imag, -p[1].imag)
            and (p[0].imag == 0) == (p[1].imag == 0)):
        raise ConfigError(f"poles: need a stable real pair or conjugate pair, got {poles!r}")
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [b]])
    K = np.asarray(control.acker(A, B, p), float).ravel()
    return float(K[0]), float(K[1])


def place_attitude_gains(poles: Sequence[Sequence[complex]], b_n: Sequence[float]
                         ) -> AttitudeGains:
    """PD gains that put the poles of each attitude channel where asked (Remark 4).

    Channel i obeys ``x_i'' = b_i^N u_i`` with ``u_i = -k_ip x_i - k_id x_i'``, so its poles
    are the roots of ``p^2 + b k_id p + b k_ip``.

    Parameters
    ----------
    poles : (3, 2) complex
        Desired closed-loop poles per channel (roll, pitch, yaw), rad/s.
    b_n : sequence of 3 float
        Nominal input gains, rad/s^2 per N.
    """
    gains = [_place2(float(b), pc) for b, pc in zip(b_n, poles, strict=True)]
    return AttitudeGains(k1p=gains[0][0], k1d=gains[0][1], k2p=gains[1][0], k2d=gains[1][1],
                         k3p=gains[2][0], k3d=gains[2][1])


def place_position_gains(poles_xy: Sequence[complex], poles_z: Sequence[complex],
                         c_sat: float = 0.5) -> PositionGains:
    """Position gains from desired poles (Remark 4), for ``e'' + kd e' + kp e = 0``.

    Parameters
    ----------
    poles_xy : 2 complex
        Poles of the x and y channels (same for both), rad/s.
    poles_z : 2 complex
        Poles of the height channel, rad/s.
    c_sat : float
        Saturation margin carried into the result.
    """
    kxp, kxd = _place2(1.0, poles_xy)
    kzp, kzd = _place2(1.0, poles_z)
    return PositionGains(kxp=kxp, kxd=kxd, kyp=kxp, kyd=kxd, kzp=kzp, kzd=kzd, c_sat=c_sat)


def compensator_filter(g1: float, g2: float) -> control.TransferFunction:
    """``F(p) = g1 g2 / ((p + g1)(p + g2))`` as a python-control transfer function."""
    if not (g1 > 0 and g2 > 0):
        raise ConfigError(f"compensator gains: must be positive, got g1={g1!r}, g2={g2!r}")
    return control.tf([g1 * g2], [1.0, g1 + g2, g1 * g2])


def filter_bandwidth(g1: float, g2: float) -> float:
    """-3 dB bandwidth of F, rad/s (python-control ``bandwidth``)."""
    return float(control.bandwidth(compensator_filter(g1, g2)))


@dataclass(frozen=True)
class GammaResult:
    """gamma of Theorem 1 and how it was obtained.

    Attributes
    ----------
    gamma : float
        ``max_i sum_j int_0^inf |g_ij(t)| dt`` (the induced inf-norm of the system), with
        ``g_ij`` the impulse response of ``(pI - A_H)^{-1} B (I - F)`` from the compensator
        channel j to the error state i. Units: of the rows (rad or rad/s) per N.
    row_sums : ndarray, shape (6,)
        ``sum_j int |g_ij|`` per error state (x1..x6).
    t_s : ndarray, shape (n,)
        The longest of the per-channel time grids of the impulse response, s.
    tail : float
        Largest ``|g_ij|`` at the end of the grid relative to its peak (truncation check).
    success : bool
        True when ``A_H`` is Hurwitz and the response has decayed (tail < 1e-6).
    message : str
    """

    gamma: float
    row_sums: np.ndarray
    t_s: np.ndarray
    tail: float
    success: bool
    message: str


def gamma_theorem1(attitude: AttitudeGains, compensator: CompensatorGains,
                   b_n: Sequence[float], *, points_per_fastest: float = 40.0,
                   decay_factor: float = 30.0, max_points: int = 400_000) -> GammaResult:
    """gamma of Theorem 1, computed numerically with python-control.

    The system is block diagonal by channel; each channel's impulse response is sampled on a
    uniform grid of step ``1 / (points_per_fastest |p_max|)`` up to ``decay_factor /
    |Re p_min|`` (p the poles of that channel's A_H block and F_i) and integrated in absolute
    value by the trapezoid rule.

    Parameters
    ----------
    attitude, compensator : AttitudeGains, CompensatorGains
    b_n : sequence of 3 float
        Nominal input gains, rad/s^2 per N.
    """
    _, B, _, A_H = attitude_matrices(attitude, b_n)
    if not is_hurwitz(A_H):
        return GammaResult(float("inf"), np.full(6, np.inf), np.zeros(0), float("nan"), False,
                           "A_H is not Hurwitz: gamma is unbounded")
    # A_H, B and F are block diagonal by channel: rows (x_i, x_{i+3}) see only input i, so
    # each channel is integrated on its own grid (same result, far fewer points)
    row_sums = np.zeros(6)
    tails = []
    t_longest = np.zeros(0)
    for i, (g1, g2) in enumerate(zip(compensator.g1, compensator.g2)):
        idx = [i, i + 3]
        lhs = control.ss(A_H[np.ix_(idx, idx)], B[idx, i:i + 1], np.eye(2), np.zeros((2, 1)))
        i_minus_f = control.ss(control.tf([1.0, g1 + g2, 0.0], [1.0, g1 + g2, g1 * g2]))
        G = control.series(i_minus_f, lhs)
        p = np.concatenate([np.linalg.eigvals(A_H[np.ix_(idx, idx)]), [-g1, -g2]])
        dt = 1.0 / (points_per_fastest * float(np.max(np.abs(p))))
        t_end = decay_factor / float(np.min(-p.real))
        n = int(min(max_points, np.ceil(t_end / dt) + 1))
        t = np.linspace(0.0, t_end, n)
        y = np.abs(np.asarray(control.impulse_response(G, timepts=t, squeeze=False).outputs))
        row_sums[idx] = np.trapezoid(y[:, 0, :], t, axis=-1)
        tails.append(float(y[..., -1].max()) / (float(y.max()) or 1.0))
        if t.size > t_longest.size:
            t_longest = t
    tail = max(tails)
    ok = tail < 1e-6
    return GammaResult(float(row_sums.max()), row_sums, t_longest, tail, ok,
                       "ok" if ok else f"impulse response not decayed (tail {tail:.2e})")

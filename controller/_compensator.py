"""The robust compensator (paper eq. 11 and 12): realization, exact ZOH discretisation, start.

Per channel i (roll, pitch, yaw), with ``x`` the angle error (rad), ``u`` the total input
actually applied (N) and ``b = b_i^N``::

    z1' = -g2 z1 - g2^2 x + b u
    z2' = -g1 z2 + (g1 + g2) x + z1
    u_sc = g1 g2 (z2 - x) / b

so ``u_sc = -F(p) Delta`` with ``F = g1 g2 / ((p + g1)(p + g2))`` and ``Delta = (x'' - b u)/b``
(the equivalent disturbance ``q_i / b_i^N``; by Laplace transform, zero initial filter state).

Discretisation: the state equations ``z' = A z + B [x, u]`` are discretised exactly under a
zero-order hold of both inputs over the loop period T (``Ad = e^{AT}``,
``Bd = int_0^T e^{As} ds B``, computed once with the matrix exponential of the augmented
matrix). The applied u is piecewise constant, so its path is exact; x is sampled, so the x path
carries an O(T) error (half a sample of delay on the high-pass path ``-p^2/((p+g1)(p+g2))``).

Bumpless start: with ``z2 = x`` and ``z1 = x' - g2 x`` at arming, ``u_sc`` starts at 0 with zero
slope, which is the realization's state for a filter F at rest (``e = z2 - x`` and ``e'`` zero).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

__all__ = ["bumpless_state", "compensator_state_space", "discretize_zoh"]


def compensator_state_space(g1: float, g2: float, b_n: float
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Continuous realization of eq. 12 for one channel.

    Parameters
    ----------
    g1, g2 : float
        Filter corner frequencies g_i1, g_i2, rad/s.
    b_n : float
        Nominal input gain b_i^N, rad/s^2 per N.

    Returns
    -------
    A : ndarray, shape (2, 2)
        State matrix of ``z = (z1, z2)``.
    B : ndarray, shape (2, 2)
        Input matrix for the inputs ``(x, u)`` (rad, N).
    C : ndarray, shape (1, 2)
        Output matrix of ``u_sc`` (N).
    D : ndarray, shape (1, 2)
        Feedthrough of ``(x, u)`` into ``u_sc``.
    """
    A = np.array([[-g2, 0.0], [1.0, -g1]])
    B = np.array([[-g2 * g2, b_n], [g1 + g2, 0.0]])
    k = g1 * g2 / b_n
    C = np.array([[0.0, k]])
    D = np.array([[-k, 0.0]])
    return A, B, C, D


def discretize_zoh(A: np.ndarray, B: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation ``z[k+1] = Ad z[k] + Bd w[k]``.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
    dt_s : float
        Sample period, s.

    Returns
    -------
    Ad : ndarray, shape (n, n)
        ``expm(A dt)``.
    Bd : ndarray, shape (n, m)
        ``int_0^dt expm(A s) ds @ B``.
    """
    n, m = B.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A
    aug[:n, n:] = B
    E = expm(aug * dt_s)
    return E[:n, :n].copy(), E[:n, n:].copy()


def bumpless_state(x: float, x_dot: float, g2: float) -> tuple[float, float]:
    """Compensator state ``(z1, z2)`` at arming that gives ``u_sc = 0`` and ``u_sc' = 0``.

    Parameters
    ----------
    x : float
        Angle error at arming, rad.
    x_dot : float
        Its rate, rad/s.
    g2 : float
        g_i2, rad/s.
    """
    return x_dot - g2 * x, x

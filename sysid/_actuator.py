"""Actuator dynamics between commanded and actual thrust: a first-order lag and a delay.

``u_act(s) = exp(-s T) / (tau_m s + 1) u_cmd(s)``, the same for every rotor, so it applies
to u1..u4 directly (they are linear in the rotor thrusts).
"""

from __future__ import annotations

import numpy as np

__all__ = ["actuator_response"]


def actuator_response(u_cmd: np.ndarray, dt_s: float, tau_m_s: float, delay_s: float,
                      u0: np.ndarray | float | None = None, *,
                      interval_mean: bool = False) -> np.ndarray:
    """Actual input from the commanded one (pure function).

    Parameters
    ----------
    u_cmd : ndarray, shape (N,) or (N, k)
        Commanded input, held over each sample step (zero-order hold), time on axis 0.
    dt_s : float
        Sample step (s).
    tau_m_s : float
        Motor time constant (s), >= 0; 0 means no lag.
    delay_s : float
        Transport delay (s), >= 0; fractional delays are interpolated linearly.
    u0 : array or float, optional
        Initial actual input; default the first command (at rest on it).
    interval_mean : bool
        False (default): row i is ``y_{i+1} = a y_i + (1 - a) v_i``, the actual input at the
        end of the step the command was held over (tau -> 0 gives the command itself; any
        half-step offset is absorbed by the delay). True: the mean over the step. On the
        simulator's flights the default fits better (b within 1 % vs 4 %), because its
        stamps put the command at the start of the plant's delay line.

    Returns
    -------
    ndarray, same shape as ``u_cmd``.

    Notes
    -----
    With the (delayed) command ``v_i`` held over the step and ``y_i`` the actual value at
    ``t_i``: ``y_{i+1} = a y_i + (1 - a) v_i`` with ``a = exp(-dt / tau)``, and the mean over
    the step is ``v_i + (y_i - v_i) (tau / dt) (1 - a)``.
    """
    u = np.asarray(u_cmd, float)
    if tau_m_s < 0 or delay_s < 0:
        raise ValueError("tau_m_s and delay_s must be >= 0")
    if delay_s > 0:
        shift = delay_s / dt_s
        k = int(np.floor(shift))
        frac = shift - k
        pad = np.repeat(u[:1], k + 1, axis=0)
        up = np.concatenate([pad, u], axis=0)
        n = u.shape[0]
        a = up[1: n + 1]          # u[i - k]
        b = up[0: n]              # u[i - k - 1]
        u = (1.0 - frac) * a + frac * b
    if tau_m_s <= 0:
        return u
    alpha = float(np.exp(-dt_s / tau_m_s))
    init = np.asarray(u[0] if u0 is None else u0, float) * np.ones(u.shape[1:])
    # y_i (value at the start of step i): y_0 = init, y_{i+1} = a y_i + (1 - a) v_i
    zi = np.reshape(alpha * init, (1,) + u.shape[1:])
    from ._signal import lfilter_iir   # scipy.signal's, without its import

    y_next, _ = lfilter_iir([1.0 - alpha], [1.0, -alpha], u, 0, zi)
    if not interval_mean:
        return y_next
    y = np.concatenate([init[None, ...], y_next[:-1]], axis=0)
    c = (tau_m_s / dt_s) * (1.0 - alpha)
    return u + (y - u) * c

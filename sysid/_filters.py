"""The differentiating filter: one zero-phase low-pass applied alike to outputs and regressors.

Equation error needs angular acceleration. Differentiating a noisy gyro amplifies noise, so the
gyro is low-passed first; to keep the equation exact, the *same* linear filter is applied to
every regressor (a linear time-invariant filter commutes with the linear model, so
``H[p'] = b H[u] + c H[qr] + d H[1]`` holds with the same parameters).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["differentiate", "lowpass", "lowpass_sos"]


@lru_cache(maxsize=64)
def _sos(wn: float, order: int) -> np.ndarray:
    from ._signal import butter_sos   # scipy.signal's, without its import

    return butter_sos(order, wn)


def lowpass_sos(fs_hz: float, cutoff_hz: float, order: int = 4) -> np.ndarray:
    """Butterworth low-pass sections; the cutoff is clipped below 0.45 fs (cached)."""
    wn = min(cutoff_hz, 0.45 * fs_hz) / (0.5 * fs_hz)
    return _sos(round(float(wn), 12), int(order))


def lowpass(x: np.ndarray, fs_hz: float, cutoff_hz: float, order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0.

    Parameters
    ----------
    x : ndarray, shape (N,) or (N, k)
        Signals sampled at ``fs_hz`` (time on axis 0). NaN is not allowed.
    fs_hz, cutoff_hz : float
        Sample rate and corner (Hz).

    Returns
    -------
    ndarray, same shape as ``x``.
    """
    x = np.asarray(x, float)
    sos = lowpass_sos(fs_hz, cutoff_hz, order)
    padlen = min(x.shape[0] - 1, 3 * (2 * sos.shape[0] + 1) * 4)
    from ._signal import sosfiltfilt   # scipy.signal's, without its import

    return sosfiltfilt(sos, x, padlen)


def differentiate(x: np.ndarray, dt_s: float) -> np.ndarray:
    """Central-difference derivative along axis 0 (second order; one-sided at the ends)."""
    return np.gradient(np.asarray(x, float), dt_s, axis=0)

"""Parameter uncertainty with coloured residuals: a Newey-West (HAC) sandwich.

The Cramer-Rao bound ``s^2 (J'J)^-1`` assumes white residuals. Filtered, closed-loop flight
data never has them, and the naive bound is then several times too small. We use the
heteroskedasticity- and autocorrelation-consistent sandwich of Newey and West (1987) with
Bartlett weights::

    C = (J'J)^-1 [ sum_{|l| <= L} w_l sum_t r_t r_{t-l} j_t j_{t-l}' ] (J'J)^-1,
    w_l = 1 - |l| / (L + 1)

which is the same correction Morelli and Klein give for equation/output error (their
residual-autocorrelation sum), truncated at lag L with positive-definite weights. L is chosen
from the residual autocorrelation: three times the lag where it first falls below 0.05,
and at least the Newey-West rule ``4 (N/100)^(2/9)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["choose_bandwidth", "correlation_from_cov", "hac_covariance", "naive_covariance"]


def choose_bandwidth(r: np.ndarray, max_lag: int | None = None) -> int:
    """Lag window L (samples) from the residual autocorrelation (see module docstring)."""
    r = np.asarray(r, float)
    n = r.size
    floor = int(np.ceil(4.0 * (n / 100.0) ** (2.0 / 9.0)))
    if n < 8:
        return max(0, n - 2)
    cap = max_lag or min(n // 4, 2000)
    rc = r - r.mean()
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    f = np.fft.rfft(rc, nfft)
    acf = np.fft.irfft(f * np.conj(f), nfft)[: cap + 1]
    if acf[0] <= 0:
        return floor
    acf = acf / acf[0]
    below = np.nonzero(np.abs(acf) < 0.05)[0]
    first = int(below[0]) if below.size else cap
    return int(min(max(floor, 3 * first), cap))


def _bartlett_meat(S: np.ndarray, L: int) -> np.ndarray:
    """sum_{|l|<=L} (1 - |l|/(L+1)) Gamma_l for score rows S (N, p), Gamma_l = sum_t s_{t+l} s_t'.

    The Bartlett window is a boxcar convolved with itself, so the sum equals
    ``B'B / (L + 1)`` with ``B`` the moving sums of L + 1 consecutive scores (zero-padded at
    both ends): O(N p^2) whatever L is.
    """
    n, p = S.shape
    L = int(min(L, n - 1))
    if L <= 0:
        return S.T @ S
    C = np.zeros((n + L + 1, p))
    np.cumsum(np.vstack([S, np.zeros((L, p))]), axis=0, out=C[1:])
    B = C[L + 1:] - C[: n]          # rows t = L..n+L-1: sum of S[t-L .. t]
    B = np.vstack([C[1: L + 1], B])  # the partial sums at the start
    return (B.T @ B) / (L + 1.0)


def hac_covariance(J: np.ndarray, r: np.ndarray, bandwidth: int | None = None,
                   segments: list[slice] | None = None) -> tuple[np.ndarray, int]:
    """Newey-West covariance of least-squares parameters.

    Parameters
    ----------
    J : ndarray, shape (N, p)
        Jacobian of the residuals (or the regressor matrix) at the solution.
    r : ndarray, shape (N,)
        Residuals at the solution.
    bandwidth : int, optional
        Lag window L (samples); chosen by :func:`choose_bandwidth` when None.
    segments : list of slice, optional
        Contiguous pieces of the rows; lags never cross a piece boundary.

    Returns
    -------
    cov : ndarray, shape (p, p)
    bandwidth : int
        The L used.
    """
    J = np.asarray(J, float)
    r = np.asarray(r, float)
    L = choose_bandwidth(r) if bandwidth is None else int(bandwidth)
    S = J * r[:, None]
    if segments:
        meat = sum((_bartlett_meat(S[s], L) for s in segments), np.zeros((J.shape[1],) * 2))
    else:
        meat = _bartlett_meat(S, L)
    bread = np.linalg.pinv(J.T @ J)
    cov = bread @ meat @ bread
    return 0.5 * (cov + cov.T), L


def naive_covariance(J: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The white-residual Cramer-Rao bound ``s^2 (J'J)^-1`` (for comparison and reports)."""
    n, p = J.shape
    s2 = float(r @ r) / max(n - p, 1)
    return s2 * np.linalg.pinv(J.T @ J)


def correlation_from_cov(cov: np.ndarray) -> np.ndarray:
    """Correlation matrix of a covariance (zero-variance rows give 0 off the diagonal)."""
    d = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        c = cov / np.outer(d, d)
    c = np.where(np.isfinite(c), c, 0.0)
    np.fill_diagonal(c, 1.0)
    return c

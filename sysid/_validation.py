"""Fit metrics: variance accounted for, normalised RMS error and Theil's inequality U."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["FitMetrics", "fit_metrics", "nrmse", "theil_u", "vaf_pct"]


def vaf_pct(y: np.ndarray, yhat: np.ndarray) -> float:
    """Variance accounted for, ``100 (1 - var(y - yhat) / var(y))`` (%)."""
    v = float(np.var(y))
    return float(100.0 * (1.0 - np.var(y - yhat) / v)) if v > 0 else float("nan")


def nrmse(y: np.ndarray, yhat: np.ndarray) -> float:
    """RMS error over the standard deviation of ``y`` (1)."""
    s = float(np.std(y))
    return float(np.sqrt(np.mean((y - yhat) ** 2)) / s) if s > 0 else float("nan")


def theil_u(y: np.ndarray, yhat: np.ndarray) -> float:
    """Theil's U1: ``rms(y - yhat) / (rms(y) + rms(yhat))``, 0 perfect, 1 worthless."""
    den = float(np.sqrt(np.mean(y ** 2)) + np.sqrt(np.mean(yhat ** 2)))
    return float(np.sqrt(np.mean((y - yhat) ** 2)) / den) if den > 0 else float("nan")


@dataclass(frozen=True)
class FitMetrics:
    """How well a model output matches a measured one on a set of samples."""

    vaf_pct: float
    nrmse: float
    theil_u: float
    n_samples: int

    def to_dict(self) -> dict[str, float | int | None]:
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                for k, v in asdict(self).items()}


def fit_metrics(y: np.ndarray, yhat: np.ndarray) -> FitMetrics:
    """All three metrics for measured ``y`` and predicted ``yhat`` (shape (N,))."""
    y = np.asarray(y, float)
    yhat = np.asarray(yhat, float)
    ok = np.isfinite(y) & np.isfinite(yhat)
    y, yhat = y[ok], yhat[ok]
    if y.size < 2:
        return FitMetrics(float("nan"), float("nan"), float("nan"), int(y.size))
    return FitMetrics(vaf_pct(y, yhat), nrmse(y, yhat), theil_u(y, yhat), int(y.size))

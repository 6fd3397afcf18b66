"""Stochastic models of what a replay cannot take from the model: noise and the air.

Two kinds of coloured noise, each fitted per channel on a uniform time base and realised with an
explicit ``np.random.Generator``:

* :class:`GaussMarkov` -- a first-order Gauss-Markov process (AR(1) when sampled): stationary
  mean, standard deviation ``sigma`` and correlation time ``tau_s``, each with its standard
  error. Fitted by :func:`fit_gauss_markov` (the correlation time where the masked
  autocorrelation first falls below 1/e), realised by :func:`realise_gauss_markov`. The disturbance process of
  :mod:`replay.disturbance` is one per axis.
* :class:`SpectralNoise` -- a per-channel one-sided power spectral density (Welch), realised by
  random-phase synthesis with the same spectrum (:func:`fit_spectral_noise`). The flight
  computer's estimate error is coloured in ways an AR(1) misses (white gyro noise on the
  rates, slow drift on the attitude), so the replay uses the spectrum where it must go beyond
  the recorded series (:mod:`replay.feedback`).

The AR(1) standard errors are the large-sample ones: ``var(phi_hat) = (1 - phi^2) / n``, carried
to ``tau = -dt / ln(phi)`` by the delta method; the variance of the sample variance of an
AR(1) is ``2 sigma^4 (1 + phi^2) / ((1 - phi^2) n)``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from taqs.errors import ConfigError

__all__ = [
    "GaussMarkov",
    "SpectralNoise",
    "fit_gauss_markov",
    "fit_spectral_noise",
    "realise_gauss_markov",
]

#: fewer valid samples than this and a fit is not attempted (the process is zero)
MIN_SAMPLES = 32


@dataclass(frozen=True)
class GaussMarkov:
    """A first-order Gauss-Markov process ``x' = -(x - mean) / tau + w``.

    Attributes
    ----------
    mean : float
        Stationary mean (the channel's unit).
    sigma : float
        Stationary standard deviation (the channel's unit).
    tau_s : float
        Correlation time, s.
    sigma_std, tau_std_s : float
        One standard error of ``sigma`` and ``tau_s`` (large-sample, AR(1)).
    n : int
        Samples fitted.
    dt_s : float
        Sample interval of the fit, s.
    """

    mean: float
    sigma: float
    tau_s: float
    sigma_std: float = float("nan")
    tau_std_s: float = float("nan")
    n: int = 0
    dt_s: float = 0.01

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sigma) and self.sigma >= 0):
            raise ConfigError(f"GaussMarkov.sigma must be >= 0, not {self.sigma!r}")
        if not (math.isfinite(self.tau_s) and self.tau_s > 0):
            raise ConfigError(f"GaussMarkov.tau_s must be positive, not {self.tau_s!r}")

    def phi(self, dt_s: float) -> float:
        """The AR(1) coefficient at sample interval ``dt_s``."""
        return math.exp(-dt_s / self.tau_s)

    @property
    def mean_std(self) -> float:
        """One standard error of ``mean`` (the channel's unit): the sample mean of ``n``
        AR(1) samples has variance ``sigma^2 / n (1 + phi) / (1 - phi)`` (about
        ``sigma^2 2 tau / T`` for ``tau`` much longer than a sample); NaN without a fit."""
        if self.n < 2 or not (self.sigma > 0):
            return float("nan")
        phi = min(self.phi(self.dt_s), 1.0 - 1e-9)
        return float(self.sigma * math.sqrt((1.0 + phi) / (1.0 - phi) / self.n))

    def with_mean_drawn(self, rng: np.random.Generator) -> GaussMarkov:
        """This process with its mean drawn from ``N(mean, mean_std^2)``: the fitted mean is
        one flight's estimate (the parameter uncertainty of the air, propagated)."""
        se = self.mean_std
        if not math.isfinite(se):
            return self
        return dataclasses.replace(self, mean=self.mean + se * float(rng.standard_normal()))

    def to_dict(self) -> dict[str, float | int]:
        return {"mean": self.mean, "mean_std": self.mean_std, "sigma": self.sigma,
                "sigma_std": self.sigma_std,
                "tau_s": self.tau_s, "tau_std_s": self.tau_std_s, "n": self.n,
                "dt_s": self.dt_s}


def _valid_pairs(x: np.ndarray, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    ok = np.isfinite(x)
    if mask is not None:
        ok &= np.asarray(mask, bool)
    return ok, ok[1:] & ok[:-1]


def fit_gauss_markov(x: np.ndarray, dt_s: float, mask: np.ndarray | None = None
                     ) -> GaussMarkov:
    """Fit a :class:`GaussMarkov` to a uniformly sampled series.

    Parameters
    ----------
    x : ndarray, shape (n,)
        The series (any unit); NaN samples are skipped.
    dt_s : float
        Sample interval, s.
    mask : ndarray of bool, shape (n,), optional
        Samples to fit (e.g. airborne); the lag-1 products use only neighbours both inside.

    Returns
    -------
    GaussMarkov
        Zero (sigma 0, tau one sample) when fewer than :data:`MIN_SAMPLES` samples are valid.
    """
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ConfigError(f"fit_gauss_markov: dt_s must be positive, not {dt_s!r}")
    x = np.asarray(x, float)
    ok, pair = _valid_pairs(x, mask)
    n = int(ok.sum())
    if n < MIN_SAMPLES or int(pair.sum()) < MIN_SAMPLES:
        return GaussMarkov(0.0, 0.0, dt_s, float("nan"), float("nan"), n, dt_s)
    mean = float(np.mean(x[ok]))
    xc = np.where(ok, x - mean, 0.0)
    var = float(np.mean(xc[ok] ** 2))
    if var <= 0:
        return GaussMarkov(mean, 0.0, dt_s, 0.0, float("nan"), n, dt_s)
    # the correlation time: where the autocorrelation first falls below 1/e (the integral
    # scale a loop sees), from the masked autocorrelation; white below one sample
    m = ok.astype(float)
    nfft = 1 << math.ceil(math.log2(2 * x.size))
    fx = np.fft.rfft(xc * m, nfft)
    fm = np.fft.rfft(m, nfft)
    num = np.fft.irfft(fx * np.conj(fx), nfft)[:x.size]
    cnt = np.fft.irfft(fm * np.conj(fm), nfft)[:x.size]
    lags = np.nonzero(cnt > max(MIN_SAMPLES, 0.25 * n))[0]
    acf = num[lags] / np.maximum(cnt[lags], 1.0) / var
    below = np.nonzero(acf < math.exp(-1.0))[0]
    if below.size and below[0] > 0:
        j = int(below[0])
        a0, a1 = float(acf[j - 1]), float(acf[j])
        frac = (a0 - math.exp(-1.0)) / (a0 - a1) if a0 != a1 else 0.0
        lag = float(lags[j - 1]) + frac * float(lags[j] - lags[j - 1])
        tau = max(lag, 1.0) * dt_s
    else:
        tau = dt_s                  # white: below 1/e from the first lag
        if not below.size:          # never decorrelates within the record: its length
            tau = float(lags[-1]) * dt_s if lags.size else dt_s
    phi = min(max(math.exp(-dt_s / tau), math.exp(-1.0)), 1.0 - 1.0 / n)
    tau = -dt_s / math.log(phi)
    phi_se = math.sqrt(max(1.0 - phi * phi, 1e-12) / n)
    tau_se = dt_s / (phi * math.log(phi) ** 2) * phi_se
    sigma = math.sqrt(var)
    sigma_se = sigma * math.sqrt((1.0 + phi * phi) / max(1.0 - phi * phi, 1e-12) / (2.0 * n))
    return GaussMarkov(mean, sigma, tau, sigma_se, tau_se, n, dt_s)


def realise_gauss_markov(models: tuple[GaussMarkov, ...] | list[GaussMarkov], n: int,
                         dt_s: float, rng: np.random.Generator, *,
                         include_mean: bool = True) -> np.ndarray:
    """One realisation, shape (n, len(models)), sampled at ``dt_s``, started stationary."""
    from scipy.signal import lfilter

    out = np.zeros((n, len(models)))
    if n == 0:
        return out
    w = rng.standard_normal((n, len(models)))
    for j, m in enumerate(models):
        if m.sigma <= 0:
            out[:, j] = m.mean if include_mean else 0.0
            continue
        phi = m.phi(dt_s)
        q = m.sigma * math.sqrt(1.0 - phi * phi)
        e = w[:, j] * q
        e[0] = w[0, j] * m.sigma                      # the stationary start
        out[:, j] = lfilter([1.0], [1.0, -phi], e)
        if include_mean:
            out[:, j] += m.mean
    return out


@dataclass(frozen=True)
class SpectralNoise:
    """Per-channel coloured noise given by its one-sided PSD.

    Attributes
    ----------
    f_hz : ndarray, shape (m,)
        Frequencies of the PSD, Hz (0 .. Nyquist).
    psd : ndarray, shape (m, k)
        One-sided PSD of each channel (unit^2 / Hz), mean removed.
    mean : ndarray, shape (k,)
        Mean of each channel.
    std : ndarray, shape (k,)
        Standard deviation of each channel as fitted.
    dt_s : float
        Sample interval of the fit, s.
    names : tuple of str
    """

    f_hz: np.ndarray = field(repr=False)
    psd: np.ndarray = field(repr=False)
    mean: np.ndarray
    std: np.ndarray
    dt_s: float
    names: tuple[str, ...] = ()

    def realise(self, n: int, dt_s: float, rng: np.random.Generator, *,
                include_mean: bool = True) -> np.ndarray:
        """A realisation (n, k) sampled at ``dt_s``: random phases on the fitted spectrum,
        scaled to the fitted standard deviation (stationary, Gaussian in the limit)."""
        k = self.psd.shape[1]
        out = np.zeros((n, k))
        if n < 2:
            return out + (self.mean if include_mean else 0.0)
        m = 1 << max(math.ceil(math.log2(n)), 4)
        f = np.fft.rfftfreq(m, dt_s)
        for j in range(k):
            s = np.interp(f, self.f_hz, self.psd[:, j], right=0.0)
            amp = np.sqrt(np.maximum(s, 0.0))
            spec = amp * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
            spec[0] = 0.0
            y = np.fft.irfft(spec, m)[:n]
            sd = float(np.std(y))
            if sd > 0 and self.std[j] > 0:
                y *= self.std[j] / sd
            else:
                y[:] = 0.0
            out[:, j] = y
        if include_mean:
            out += self.mean
        return out

    def to_dict(self) -> dict[str, object]:
        return {"model": "welch_psd", "dt_s": self.dt_s,
                "channels": {nm: {"mean": float(self.mean[j]), "std": float(self.std[j])}
                             for j, nm in enumerate(self.names)}}


def fit_spectral_noise(x: np.ndarray, dt_s: float, mask: np.ndarray | None = None, *,
                       names: tuple[str, ...] = (), segment_s: float = 20.0) -> SpectralNoise:
    """Fit a :class:`SpectralNoise` to (n, k) samples at ``dt_s``.

    The longest run of valid samples (``mask`` and finite in every channel) is used; its mean
    is removed and the Welch PSD (Hann, segments of ``segment_s`` or the run, half overlap)
    kept. Fewer than :data:`MIN_SAMPLES` valid samples give a zero process.
    """
    from scipy.signal import welch

    x = np.atleast_2d(np.asarray(x, float))
    if x.shape[0] == 1 and x.shape[1] != 1:
        x = x.T
    k = x.shape[1]
    ok = np.all(np.isfinite(x), axis=1)
    if mask is not None:
        ok &= np.asarray(mask, bool)
    # the longest valid run: the PSD needs contiguous samples
    best, start = (0, 0), None
    for i, v in enumerate(np.append(ok, False)):
        if v and start is None:
            start = i
        elif not v and start is not None:
            if i - start > best[1] - best[0]:
                best = (start, i)
            start = None
    seg = x[best[0]:best[1]]
    if seg.shape[0] < MIN_SAMPLES:
        return SpectralNoise(np.array([0.0, 0.5 / dt_s]), np.zeros((2, k)), np.zeros(k),
                             np.zeros(k), dt_s, names)
    # mean and std over every valid sample; the spectrum's shape from the longest run
    mean = np.mean(x[ok], axis=0)
    std = np.std(x[ok], axis=0)
    nper = int(min(seg.shape[0], max(MIN_SAMPLES, round(segment_s / dt_s))))
    f, p = welch(seg - seg.mean(axis=0), fs=1.0 / dt_s, nperseg=nper, axis=0)
    return SpectralNoise(f, np.asarray(p).reshape(f.size, k), mean, std, dt_s, names)

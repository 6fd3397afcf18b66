"""Comparison metrics between two trajectories: per channel RMS, max and 95th percentile error.

The two trajectories are time-aligned first: the test trajectory is linearly interpolated onto
the reference's time base, over the interval where both exist (no extrapolation), optionally
after removing a known lag. Angle channels are compared on the circle (the difference is
wrapped to [-pi, pi)), so a yaw of +179 deg against -179 deg is a 2 deg error, not 358.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from taqs.errors import ConfigError
from taqs.rotation import wrap_angle

__all__ = ["ChannelError", "Comparison", "compare_trajectories", "error_stats", "wrap_angle"]


@dataclass(frozen=True)
class ChannelError:
    """Error statistics of one channel (test minus reference), in the channel's unit.

    ``rms``, ``max_abs`` and ``p95_abs`` are of the error over the aligned samples; ``bias`` is
    its mean. ``n`` counts the finite samples used; with ``n == 0`` every figure is NaN.
    """

    name: str
    unit: str
    rms: float
    max_abs: float
    p95_abs: float
    bias: float
    n: int

    def as_dict(self) -> dict[str, float | int | str]:
        return {"unit": self.unit, "rms": self.rms, "max_abs": self.max_abs,
                "p95_abs": self.p95_abs, "bias": self.bias, "n": self.n}


@dataclass(frozen=True)
class Comparison:
    """Per channel errors of a test trajectory against a reference, on a common time base.

    Attributes
    ----------
    channels : tuple of ChannelError
        One entry per compared channel, in the order asked.
    t_s : ndarray, shape (n,)
        The common time base (s): the reference's samples inside the overlap.
    error : ndarray, shape (n, k)
        Test minus reference at ``t_s`` (angles wrapped), in each channel's unit.
    lag_s : float
        The lag applied to the test trajectory before the comparison.
    """

    channels: tuple[ChannelError, ...]
    t_s: np.ndarray = field(repr=False)
    error: np.ndarray = field(repr=False)
    lag_s: float = 0.0

    def __getitem__(self, name: str) -> ChannelError:
        for ch in self.channels:
            if ch.name == name:
                return ch
        raise KeyError(name)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.channels]

    def as_dict(self) -> dict[str, object]:
        """JSON-ready: ``{"t_start_s", "t_end_s", "lag_s", "channels": {name: {...}}}``."""
        t0 = float(self.t_s[0]) if self.t_s.size else float("nan")
        t1 = float(self.t_s[-1]) if self.t_s.size else float("nan")
        return {"t_start_s": t0, "t_end_s": t1, "lag_s": self.lag_s,
                "channels": {c.name: c.as_dict() for c in self.channels}}


def error_stats(name: str, unit: str, err: np.ndarray) -> ChannelError:
    """Statistics of an error series (NaNs ignored).

    Parameters
    ----------
    err : ndarray, shape (n,)
        Error samples in ``unit``.
    """
    e = np.asarray(err, dtype=float)
    e = e[np.isfinite(e)]
    if e.size == 0:
        nan = float("nan")
        return ChannelError(name, unit, nan, nan, nan, nan, 0)
    a = np.abs(e)
    return ChannelError(name=name, unit=unit, rms=float(np.sqrt(np.mean(e * e))),
                        max_abs=float(a.max()), p95_abs=float(np.percentile(a, 95.0)),
                        bias=float(e.mean()), n=int(e.size))


def _interp_columns(t_new: np.ndarray, t: np.ndarray, y: np.ndarray,
                    angle: np.ndarray) -> np.ndarray:
    out = np.empty((t_new.size, y.shape[1]))
    for j in range(y.shape[1]):
        col = y[:, j]
        if angle[j]:  # interpolate on the unwrapped angle so a wrap does not smear
            good = np.isfinite(col)
            c = np.full_like(col, np.nan)
            c[good] = np.unwrap(col[good])
            col = c
        out[:, j] = np.interp(t_new, t, col, left=np.nan, right=np.nan)
    return out


def _as_2d(a: np.ndarray, n: int, k: int) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.size == 0 and n == 0:
        return np.empty((0, k))
    return arr.reshape(n, -1)


def compare_trajectories(
    t_ref_s: np.ndarray,
    ref: np.ndarray,
    t_test_s: np.ndarray,
    test: np.ndarray,
    names: Sequence[str],
    units: Sequence[str],
    *,
    angle_channels: Sequence[str] = (),
    window_s: tuple[float, float] | None = None,
    lag_s: float = 0.0,
) -> Comparison:
    """Compare ``test`` with ``ref`` channel by channel after aligning them in time.

    Parameters
    ----------
    t_ref_s : ndarray, shape (n,)
        Reference time stamps (s), increasing.
    ref : ndarray, shape (n, k)
        Reference channels.
    t_test_s : ndarray, shape (m,)
        Test time stamps (s), increasing.
    test : ndarray, shape (m, k)
        Test channels, in the same units and order as ``ref``.
    names, units : sequence of str, length k
        Channel names and units.
    angle_channels : sequence of str
        Names of channels in radians compared on the circle.
    window_s : (float, float), optional
        Restrict the comparison to reference times in ``[start, end]`` (s).
    lag_s : float
        How far the test trails the reference (s): its stamps are moved back by ``lag_s``
        before the comparison, so ``test(t + lag_s)`` is compared with ``ref(t)``.

    Returns
    -------
    Comparison
    """
    t_ref = np.asarray(t_ref_s, dtype=float)
    t_test = np.asarray(t_test_s, dtype=float) - float(lag_s)
    k = len(names)
    r = _as_2d(ref, t_ref.size, k)
    x = _as_2d(test, t_test.size, k)
    if r.shape[1] != k or x.shape[1] != k or len(units) != k:
        raise ConfigError(f"compare_trajectories: {k} names but reference has {r.shape[1]} "
                          f"channels, test {x.shape[1]}, units {len(units)}")
    if t_ref.size and np.any(np.diff(t_ref) < 0) or t_test.size and np.any(np.diff(t_test) < 0):
        raise ConfigError("compare_trajectories: time stamps must be non-decreasing")
    angle = np.array([n in set(angle_channels) for n in names], dtype=bool)
    if t_test.size == 0 or t_ref.size == 0:
        keep = np.zeros(t_ref.size, dtype=bool)
    else:
        keep = (t_ref >= t_test[0]) & (t_ref <= t_test[-1])
    if window_s is not None:
        keep &= (t_ref >= window_s[0]) & (t_ref <= window_s[1])
    t = t_ref[keep]
    x_on_ref = _interp_columns(t, t_test, x, angle) if t.size else np.empty((0, k))
    err = x_on_ref - r[keep]
    if angle.any():
        err[:, angle] = wrap_angle(err[:, angle])
    chans = tuple(error_stats(n, u, err[:, j]) for j, (n, u) in enumerate(zip(names, units)))
    return Comparison(channels=chans, t_s=t, error=err, lag_s=float(lag_s))

"""Identification inputs: doublets and Schroeder-phased multisines added to u1..u3.

The excitation enters the controller as ``u_offset_n`` (``RobustController.step``), so it is
part of the input actually applied -- which the robust compensator is fed -- and it is in the
``/control`` message's ``u``. The PD loop and the compensator fight it only through the
attitude it causes, so the closed loop stays near hover.

The plan (times relative to ``t_start_s``; channels u1, u2, u3):

1. doublets on u1, then u2, then u3: ``+A`` for ``w``, ``-A`` for ``w``, every 2 s;
2. simultaneous multisines on all three channels, on interleaved harmonics of ``1 / period_s``
   (channel i takes harmonics ``k = 3 j + i``), so the channels are orthogonal over a
   period; Schroeder phases keep the peak factor low; each scaled to its amplitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from taqs.errors import ConfigError

__all__ = ["ExcitationPlan", "TableExcitation", "multisine"]


def multisine(t_s: np.ndarray, harmonics: np.ndarray, period_s: float,
              amplitude: float) -> np.ndarray:
    """Schroeder-phased multisine with peak ``amplitude`` (over one period) at times ``t_s``."""
    k = np.asarray(harmonics, float)
    n = len(k)
    phase = -np.pi * np.arange(1, n + 1) * np.arange(n) / n
    t = np.asarray(t_s, float)
    w = 2 * np.pi * k / period_s
    s = np.cos(np.multiply.outer(t, w) + phase).sum(axis=-1)
    tt = np.linspace(0.0, period_s, 4001)
    peak = np.abs(np.cos(np.multiply.outer(tt, w) + phase).sum(axis=-1)).max()
    return amplitude * s / peak


@dataclass(frozen=True)
class ExcitationPlan:
    """Doublets then multisines on u1..u3 (N), from ``t_start_s``."""

    t_start_s: float = 14.0
    doublet_amplitude_n: tuple[float, float, float] = (0.35, 0.35, 0.6)
    doublet_width_s: tuple[float, float, float] = (0.25, 0.25, 0.6)
    doublets_per_channel: int = 4
    doublet_spacing_s: float = 2.0
    multisine_amplitude_n: tuple[float, float, float] = (0.3, 0.3, 0.6)
    multisine_period_s: float = 10.0
    multisine_harmonics: tuple[int, int] = (2, 60)   # 0.2 Hz to 6 Hz
    multisine_duration_s: float = 36.0

    def __post_init__(self) -> None:
        if self.doublets_per_channel < 0 or self.doublet_spacing_s <= 0:
            raise ConfigError("ExcitationPlan: bad doublet count or spacing")
        if self.multisine_period_s <= 0 or self.multisine_duration_s < 0:
            raise ConfigError("ExcitationPlan: bad multisine period or duration")
        lo, hi = self.multisine_harmonics
        if not 1 <= lo < hi:
            raise ConfigError("ExcitationPlan.multisine_harmonics must be 1 <= lo < hi")

    @property
    def doublet_end_s(self) -> float:
        return self.t_start_s + 3 * self.doublets_per_channel * self.doublet_spacing_s

    @property
    def t_end_s(self) -> float:
        return self.doublet_end_s + self.multisine_duration_s

    def table(self, loop_rate_hz: float = 100.0) -> tuple[float, np.ndarray]:
        """The whole signal sampled at the loop rate: (t of row 0, array (n, 3) N)."""
        dt = 1.0 / loop_rate_hz
        n = math.ceil((self.t_end_s - self.t_start_s) / dt) + 1
        t = self.t_start_s + dt * np.arange(n)
        out = np.zeros((n, 3))
        rel = t - self.t_start_s
        span = self.doublets_per_channel * self.doublet_spacing_s
        for ch in range(3):
            a, w = self.doublet_amplitude_n[ch], self.doublet_width_s[ch]
            r = rel - ch * span
            inside = (r >= 0) & (r < span)
            ph = np.mod(r, self.doublet_spacing_s)
            out[inside & (ph < w), ch] = a
            out[inside & (ph >= w) & (ph < 2 * w), ch] = -a
        lo, hi = self.multisine_harmonics
        ms = t >= self.doublet_end_s
        tm = t[ms] - self.doublet_end_s
        for ch in range(3):
            harm = np.arange(lo, hi + 1)
            harm = harm[harm % 3 == ch]
            out[ms, ch] = multisine(tm, harm, self.multisine_period_s,
                                    self.multisine_amplitude_n[ch])
        return float(t[0]), out

    def as_function(self, loop_rate_hz: float = 100.0):
        """``f(t_s) -> (du1, du2, du3)`` or None outside the plan (for the closed loop)."""
        t0, tab = self.table(loop_rate_hz)
        dt = 1.0 / loop_rate_hz
        rows = [tuple(r) for r in tab.tolist()]
        n = len(rows)

        def f(t_s: float):
            i = round((t_s - t0) / dt)
            if 0 <= i < n:
                return rows[i]
            return None

        return f


@dataclass(frozen=True, eq=False)
class TableExcitation:
    """A designed input played as a flight computer plays a file: row ``i`` of ``u_n``
    (N on u1..u3) from ``t_start_s + i / rate_hz`` (``identify-params --plan``'s CSV)."""

    u_n: np.ndarray
    rate_hz: float = 100.0
    t_start_s: float = 14.0

    def __post_init__(self) -> None:
        u = np.asarray(self.u_n, float)
        if u.ndim != 2 or u.shape[1] != 3 or u.shape[0] < 2 or not np.all(np.isfinite(u)):
            raise ConfigError("TableExcitation.u_n must be a finite (n >= 2, 3) array")
        if not self.rate_hz > 0:
            raise ConfigError("TableExcitation.rate_hz must be > 0")
        object.__setattr__(self, "u_n", u)

    @classmethod
    def from_csv(cls, path: str, t_start_s: float = 14.0) -> TableExcitation:
        """Read a plan file (header ``t_s,u1_n,u2_n,u3_n``, uniform times from 0)."""
        from pathlib import Path
        lines = Path(path).read_text().splitlines()
        if not lines or lines[0].strip() != "t_s,u1_n,u2_n,u3_n":
            raise ConfigError(f"{path}: not a plan file (header t_s,u1_n,u2_n,u3_n expected)")
        try:
            tab = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:] if ln],
                           float).reshape(-1, 4)
        except ValueError as exc:
            raise ConfigError(f"{path}: plan row not four numbers: {exc}") from None
        dt = np.diff(tab[:, 0])
        if tab.shape[0] < 2 or abs(tab[0, 0]) > 1e-9 or np.ptp(dt) > 1e-6 or dt[0] <= 0:
            raise ConfigError(f"{path}: t_s must start at 0 and be uniformly spaced")
        return cls(tab[:, 1:], float(round(1.0 / dt[0], 6)), t_start_s)

    @property
    def doublet_end_s(self) -> float:
        return self.t_start_s

    @property
    def t_end_s(self) -> float:
        return self.t_start_s + (self.u_n.shape[0] - 1) / self.rate_hz

    def as_function(self, loop_rate_hz: float = 100.0):
        """``f(t_s) -> (du1, du2, du3)`` or None outside the table (zero-order hold)."""
        rows = [tuple(r) for r in self.u_n.tolist()]
        n, t0, r = len(rows), self.t_start_s, self.rate_hz

        def f(t_s: float):
            i = math.floor((t_s - t0) * r + 1e-6)
            return rows[i] if 0 <= i < n else None

        return f

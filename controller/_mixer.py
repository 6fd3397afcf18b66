"""Mixer: from u1..u4 to rotor thrusts within their limits, with a stated priority.

Without saturation ``f = pinv(M) u`` (exact for four rotors). When that breaks a limit the
mixer keeps, in order of priority (default ``"attitude"``):

1. roll and pitch (u1, u2): kept whole if some collective thrust makes them fit; otherwise
   scaled down together (direction kept) by the largest factor that fits;
2. the collective u4: the feasible value nearest the command;
3. yaw (u3): scaled down by the largest factor in [0, 1] that fits in what is left.

With ``priority="thrust"`` steps 1 and 2 swap (u4 first, clipped to what the rotors can give,
then roll/pitch scaled). Yaw is always last: it is the weakest and least urgent axis of a
quadrotor. The thrusts returned always satisfy ``thrust_min <= f_i <= thrust_max``; the
input actually applied is ``M @ f``, which is what the robust compensator must be fed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from taqs.controller._geometry import RotorGeometry
from taqs.errors import ConfigError

__all__ = ["Mixer"]

_INF = float("inf")


class Mixer:
    """Saturating control allocation for a :class:`~controller.RotorGeometry`.

    Parameters
    ----------
    geometry : RotorGeometry
        Rotor layout (gives M and pinv(M)).
    thrust_min_n, thrust_max_n : float or sequence of float
        Per-rotor thrust limits, N (a scalar applies to every rotor).
    priority : {"attitude", "thrust"}
        What to keep first when saturating (see the module docstring).
    """

    def __init__(self, geometry: RotorGeometry, thrust_min_n: float | Sequence[float] = 0.0,
                 thrust_max_n: float | Sequence[float] = 8.0,
                 priority: str = "attitude") -> None:
        n = geometry.n_rotors
        lo = np.broadcast_to(np.asarray(thrust_min_n, float), (n,)).copy()
        hi = np.broadcast_to(np.asarray(thrust_max_n, float), (n,)).copy()
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
            raise ConfigError("Mixer: thrust limits must be finite with thrust_min_n < "
                              f"thrust_max_n, got {lo} and {hi}")
        if priority not in ("attitude", "thrust"):
            raise ConfigError(f"Mixer.priority: expected 'attitude' or 'thrust', got {priority!r}")
        self.geometry = geometry
        self.priority = priority
        self.thrust_min_n = lo
        self.thrust_max_n = hi
        self._n = n
        self._lo = lo.tolist()
        self._hi = hi.tolist()
        self._lo_min, self._hi_max = max(self._lo), min(self._hi)
        self._uniform = bool(np.all(lo == lo[0]) and np.all(hi == hi[0]))
        P = geometry.mixing_matrix
        self._p = [P[:, j].tolist() for j in range(4)]
        self._M = geometry.allocation_matrix.tolist()

    # ------------------------------------------------------------------------------------
    def _interval(self, f0: list[float], d: list[float]) -> tuple[float, float]:
        """Interval of t with lo <= f0 + t d <= hi (empty when lo > hi)."""
        t_lo, t_hi = -_INF, _INF
        for f, di, lo, hi in zip(f0, d, self._lo, self._hi):
            if di > 0.0:
                t_lo = max(t_lo, (lo - f) / di)
                t_hi = min(t_hi, (hi - f) / di)
            elif di < 0.0:
                t_lo = max(t_lo, (hi - f) / di)
                t_hi = min(t_hi, (lo - f) / di)
            elif f < lo - 1e-12 or f > hi + 1e-12:
                return _INF, -_INF
        return t_lo, t_hi

    def _rp_scale_with_free_collective(self, frp: list[float]) -> float:
        """Largest a in [0, 1] such that some collective c puts a*frp + c*p4 within limits."""
        p4 = self._p[3]
        # need max_j (lo_j - a frp_j)/p4_j <= min_i (hi_i - a frp_i)/p4_i for every pair i, j
        a_max = 1.0
        n = self._n
        for i in range(n):
            ai, bi = self._hi[i] / p4[i], frp[i] / p4[i]
            for j in range(n):
                cj, dj = self._lo[j] / p4[j], frp[j] / p4[j]
                slope = bi - dj            # (ai - a bi) - (cj - a dj) >= 0
                if slope > 0.0:
                    a_max = min(a_max, (ai - cj) / slope)
        return max(a_max, 0.0)

    def mix(self, u_n: Sequence[float]) -> tuple[list[float], bool]:
        """Rotor thrusts for the input ``u_n`` = (u1, u2, u3, u4), N.

        Returns
        -------
        thrust_n : list of float, length n
            Thrusts within the limits, N.
        saturated : bool
            True when ``M @ thrust_n`` differs from ``u_n``.
        """
        u1, u2, u3, u4 = (float(v) for v in u_n)
        p1, p2, p3, p4 = self._p
        frp = [a * u1 + b * u2 for a, b in zip(p1, p2)]
        fy = [c * u3 for c in p3]
        f = [r + y + u4 * w for r, y, w in zip(frp, fy, p4)]
        if ((self._uniform and min(f) >= self._lo_min and max(f) <= self._hi_max)
                or (not self._uniform
                    and all(lo <= fi <= hi for fi, lo, hi in zip(f, self._lo, self._hi)))):
            return f, False                      # fast path: nothing saturates
        saturated = False
        if self.priority == "attitude":
            c_lo, c_hi = self._interval(frp, p4)
            if c_lo <= c_hi:
                c = min(max(u4, c_lo), c_hi)
            else:
                a = self._rp_scale_with_free_collective(frp)
                frp = [a * v for v in frp]
                c_lo, c_hi = self._interval(frp, p4)
                c = min(max(u4, c_lo), c_hi) if c_lo <= c_hi else 0.5 * (c_lo + c_hi)
                saturated = True
        else:
            c_lo, c_hi = self._interval([0.0] * self._n, p4)
            c = min(max(u4, c_lo), c_hi)
            base = [c * v for v in p4]
            a_lo, a_hi = self._interval(base, frp)
            a = min(max(1.0, a_lo), a_hi) if a_lo <= a_hi else 0.0
            a = min(max(a, 0.0), 1.0)
            if a < 1.0:
                saturated = True
            frp = [a * v for v in frp]
        if c != u4:
            saturated = True
        f = [r + c * w for r, w in zip(frp, p4)]
        y_lo, y_hi = self._interval(f, fy)
        b = min(1.0, y_hi) if y_lo <= y_hi else 0.0
        b = max(b, 0.0)
        if b < 1.0 and u3 != 0.0:
            saturated = True
        f = [min(max(fi + b * yi, lo), hi) for fi, yi, lo, hi in zip(f, fy, self._lo, self._hi)]
        return f, saturated

    def applied_u(self, thrust_n: Sequence[float]) -> list[float]:
        """``M @ thrust_n``: u1..u4 actually produced by the thrusts, N."""
        out = []
        for row in self._M:
            acc = 0.0
            for m, f in zip(row, thrust_n):
                acc += m * f
            out.append(acc)
        return out

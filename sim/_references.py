"""The paper's reference trajectories (Section 5) with their exact derivatives.

Each axis of the square (Table 2) and the take-off and landing height follow one family::

    i_d(t) = d0                                                 t < t1
           = d1 + d2 (1 + w1 (t - t1)) exp(-w1 (t - t1))        t1 <= t <= t2
           = d0 - d2 (1 + w2 (t - t2)) exp(-w2 (t - t2))        t > t2

with ``d2 = d0 - d1`` for continuity (paper-notes: hence ``z_d2 = -0.39``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from taqs.errors import ConfigError

__all__ = [
    "SQUARE_X",
    "SQUARE_Y",
    "SQUARE_Z",
    "TAKEOFF_LANDING_Z",
    "PaperAxis",
    "Reference",
    "hover_z",
]


@dataclass(frozen=True)
class PaperAxis:
    """One axis of the paper's references: value (m), rate (m/s) and acceleration (m/s^2)."""

    d0: float
    d1: float
    d2: float
    w1: float      # rad/s
    w2: float      # rad/s
    t1: float      # s
    t2: float      # s

    def __post_init__(self) -> None:
        if not (self.w1 > 0 and self.w2 > 0):
            raise ConfigError("PaperAxis.w1 and w2 must be positive")
        if not self.t1 <= self.t2:
            raise ConfigError("PaperAxis.t1 must not be after t2")

    def __call__(self, t_s: float) -> tuple[float, float, float]:
        """(i_d, i_d', i_d'') at ``t_s``."""
        if t_s < self.t1:
            return self.d0, 0.0, 0.0
        if t_s <= self.t2:
            tau = t_s - self.t1
            e = math.exp(-self.w1 * tau)
            w = self.w1
            return (self.d1 + self.d2 * (1 + w * tau) * e, -self.d2 * w * w * tau * e,
                    -self.d2 * w * w * (1 - w * tau) * e)
        tau = t_s - self.t2
        e = math.exp(-self.w2 * tau)
        w = self.w2
        return (self.d0 - self.d2 * (1 + w * tau) * e, self.d2 * w * w * tau * e,
                self.d2 * w * w * (1 - w * tau) * e)


#: Table 2, x axis
SQUARE_X = PaperAxis(0.0, -2.0, 2.0, 0.9, 1.4, 37.0, 71.0)
#: Table 2, y axis
SQUARE_Y = PaperAxis(0.0, -2.0, 2.0, 1.0, 1.0, 21.0, 54.0)
#: Table 2, z axis with z_d2 = -0.39 (paper-notes)
SQUARE_Z = PaperAxis(0.11, 0.5, -0.39, 1.5, 1.5, 8.0, 80.0)
#: Case 3: take-off at 10 s, landing from 80 s
TAKEOFF_LANDING_Z = PaperAxis(0.11, 0.5, -0.39, 1.2, 0.6, 10.0, 80.0)


def hover_z(t_takeoff_s: float, t_land_s: float, height_m: float = 0.5) -> PaperAxis:
    """Take-off and landing of the hover flights: Case 3's profile, shifted in time."""
    return PaperAxis(0.11, height_m, 0.11 - height_m, 1.2, 0.6, t_takeoff_s, t_land_s)


_ZERO = PaperAxis(0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0)


@dataclass(frozen=True)
class Reference:
    """A position reference in W (yaw zero, as in all of the paper's flights)."""

    x: PaperAxis = field(default=_ZERO)
    y: PaperAxis = field(default=_ZERO)
    z: PaperAxis = field(default=_ZERO)

    def at(self, t_s: float) -> np.ndarray:
        """Rows (position, velocity, acceleration) by column x, y, z: shape (3, 3), SI, W."""
        out = np.empty((3, 3))
        for j, ax in enumerate((self.x, self.y, self.z)):
            out[:, j] = ax(t_s)
        return out

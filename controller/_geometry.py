"""Rotor geometry and the allocation matrix ``u = M f`` for any rotor layout.

``u1 = tau_x / l``, ``u2 = tau_y / l``, ``u3 = tau_z / k_f``, ``u4 = sum f`` (N), with
``tau = sum r_i x (0, 0, f_i) + k_f sum s_i f_i e_z`` in B (FLU): a rotor at ``(x_i, y_i)``
contributes ``y_i f_i`` to tau_x and ``-x_i f_i`` to tau_y; ``s_i`` (+1/-1) is the sign of its
reaction torque about +z_B. For the profile's '+' frame this gives exactly
``u1 = f2 - f4``, ``u2 = f1 - f3``, ``u3 = f1 - f2 + f3 - f4``, ``u4 = f1 + f2 + f3 + f4``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from taqs.errors import ConfigError

__all__ = ["RotorGeometry"]


@dataclass(frozen=True, eq=False)
class RotorGeometry:
    """Positions and spin signs of the rotors.

    Attributes
    ----------
    positions_m_B : ndarray, shape (n, 2)
        Rotor hub positions (x, y) in B (FLU) relative to the centre of mass, m.
    spin : ndarray, shape (n,)
        Sign (+1/-1) of each rotor's reaction torque about +z_B.
    arm_length_m : float
        The length l that scales u1 and u2 (``u1 = tau_x / l``), m.
    k_f_m : float
        Yaw reaction torque per newton of thrust, m (``u3 = tau_z / k_f``).
    frame : str
        ``"plus"``, ``"x"`` or ``"custom"`` (informational).
    """

    positions_m_B: np.ndarray
    spin: np.ndarray
    arm_length_m: float
    k_f_m: float
    frame: str = "custom"

    def __post_init__(self) -> None:
        pos = np.array(self.positions_m_B, dtype=float)
        if pos.ndim != 2 or pos.shape[1] not in (2, 3) or pos.shape[0] < 4:
            raise ConfigError("RotorGeometry.positions_m_B: expected shape (n, 2) with n >= 4, "
                              f"got {pos.shape}")
        pos = pos[:, :2].copy()
        spin = np.array(self.spin, dtype=float)
        if spin.shape != (pos.shape[0],) or not np.all(np.isin(spin, (-1.0, 1.0))):
            raise ConfigError(f"RotorGeometry.spin: expected {pos.shape[0]} values of +1/-1, "
                              f"got {self.spin!r}")
        if not np.all(np.isfinite(pos)):
            raise ConfigError("RotorGeometry.positions_m_B: must be finite")
        for name in ("arm_length_m", "k_f_m"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"RotorGeometry.{name}: must be finite and positive, got {v!r}")
            object.__setattr__(self, name, v)
        pos.setflags(write=False)
        spin.setflags(write=False)
        object.__setattr__(self, "positions_m_B", pos)
        object.__setattr__(self, "spin", spin)
        M = self._allocation()
        if np.linalg.matrix_rank(M) < 4:
            raise ConfigError("RotorGeometry: the rotors cannot produce independent roll, pitch, "
                              "yaw and thrust (allocation matrix rank < 4)")
        P = np.linalg.pinv(M)
        if not np.all(P[:, 3] > 1e-9):
            raise ConfigError("RotorGeometry: a rotor gets no positive share of the collective "
                              "thrust (centre of mass outside the rotors?)")
        M.setflags(write=False)
        P.setflags(write=False)
        object.__setattr__(self, "_M", M)
        object.__setattr__(self, "_P", P)

    def _allocation(self) -> np.ndarray:
        x, y = self.positions_m_B[:, 0], self.positions_m_B[:, 1]
        return np.vstack([y / self.arm_length_m, -x / self.arm_length_m, self.spin,
                          np.ones_like(x)])

    # -- constructors ------------------------------------------------------------------------
    @classmethod
    def plus(cls, arm_length_m: float = 0.325, k_f_m: float = 0.016) -> RotorGeometry:
        """The profile's '+' frame: r1 = (-l, 0), r2 = (0, +l), r3 = (+l, 0), r4 = (0, -l);
        rotors 1 and 3 have reaction torque +z_B, 2 and 4 -z_B."""
        l = float(arm_length_m)
        return cls(np.array([[-l, 0.0], [0.0, l], [l, 0.0], [0.0, -l]]),
                   np.array([1.0, -1.0, 1.0, -1.0]), l, k_f_m, "plus")

    @classmethod
    def x(cls, arm_length_m: float = 0.325, k_f_m: float = 0.016) -> RotorGeometry:
        """An X frame: the '+' frame turned +45 deg about z_B, numbering and spins kept
        (r1 rear-right, r2 rear-left, r3 front-left, r4 front-right), so that
        ``u1 = (-f1 + f2 + f3 - f4) / sqrt(2)``, ``u2 = (f1 + f2 - f3 - f4) / sqrt(2)``,
        ``u3 = f1 - f2 + f3 - f4``, ``u4 = sum f``."""
        l = float(arm_length_m)
        a = l / math.sqrt(2.0)
        return cls(np.array([[-a, -a], [-a, a], [a, a], [a, -a]]),
                   np.array([1.0, -1.0, 1.0, -1.0]), l, k_f_m, "x")

    @classmethod
    def from_metadata(cls, metadata: Mapping[str, Any]) -> RotorGeometry:
        """Geometry from the ``taqs.vehicle`` record (docs/architecture.md).

        Keys: ``arm_length_m``, ``k_f_m``, ``frame`` (``plus`` | ``x`` | ``custom``), and
        optionally ``rotor_count`` with ``rotor{i}_x_m``, ``rotor{i}_y_m``, ``rotor{i}_spin``
        (i = 1..n), which take precedence over ``frame``. Accepts the whole ``Flight.metadata``
        or the record itself.

        Raises
        ------
        taqs.errors.ConfigError
            A missing or malformed key.
        """
        rec: Any = metadata.get("taqs.vehicle", metadata)

        def num(key: str, default: float | None = None) -> float:
            if key not in rec:
                if default is None:
                    raise ConfigError(f"taqs.vehicle: {key}: missing")
                return default
            try:
                return float(rec[key])
            except (TypeError, ValueError):
                raise ConfigError(f"taqs.vehicle: {key}: not a number: {rec[key]!r}") from None

        l = num("arm_length_m")
        k_f = num("k_f_m", 0.016)
        frame = str(rec.get("frame", "plus")).strip().lower()
        if "rotor_count" in rec or "rotor1_x_m" in rec:
            n = int(num("rotor_count", 4))
            pos = [[num(f"rotor{i}_x_m"), num(f"rotor{i}_y_m")] for i in range(1, n + 1)]
            spin = [num(f"rotor{i}_spin") for i in range(1, n + 1)]
            try:
                return cls(np.array(pos), np.array(spin), l, k_f,
                           frame if frame in ("plus", "x") else "custom")
            except ConfigError as exc:
                raise ConfigError(f"taqs.vehicle: {exc}") from None
        if frame == "plus":
            return cls.plus(l, k_f)
        if frame == "x":
            return cls.x(l, k_f)
        raise ConfigError(f"taqs.vehicle: frame: {frame!r} needs rotor{{i}}_x_m/_y_m/_spin keys"
                          if frame == "custom" else f"taqs.vehicle: frame: unknown {frame!r}")

    # -- matrices ----------------------------------------------------------------------------
    @property
    def n_rotors(self) -> int:
        return int(self.positions_m_B.shape[0])

    @property
    def allocation_matrix(self) -> np.ndarray:
        """M, shape (4, n): ``u = M @ f`` (u in N, f in N)."""
        return self._M  # type: ignore[attr-defined, no-any-return]

    @property
    def mixing_matrix(self) -> np.ndarray:
        """pinv(M), shape (n, 4): the minimum-norm thrusts for a given u (no limits)."""
        return self._P  # type: ignore[attr-defined, no-any-return]

    def u_from_thrust(self, thrust_n: np.ndarray) -> np.ndarray:
        """``M @ f``: u1..u4 (N) from rotor thrusts ``thrust_n`` of shape (n,) or (T, n)."""
        return np.asarray(thrust_n, float) @ self._M.T  # type: ignore[attr-defined]

    def to_metadata(self) -> dict[str, str]:
        """The geometry as ``taqs.vehicle`` keys (strings), read back by :meth:`from_metadata`."""
        out = {"frame": self.frame, "arm_length_m": repr(self.arm_length_m),
               "k_f_m": repr(self.k_f_m), "rotor_count": str(self.n_rotors)}
        for i, ((x, y), s) in enumerate(zip(self.positions_m_B, self.spin), start=1):
            out[f"rotor{i}_x_m"] = repr(float(x))
            out[f"rotor{i}_y_m"] = repr(float(y))
            out[f"rotor{i}_spin"] = str(int(s))
        return out

"""Gains and nominal vehicle data of the robust tracking controller (frozen dataclasses).

Every field carries its unit; defaults are the paper's experimental values (Section 5) for the
gains and X650-class values for the vehicle (the paper's Table 1 is not in the text; see
``docs/controller.md``). Gains can be read from a flat mapping of strings (a log's metadata
record, a config file) with :meth:`ControllerGains.from_metadata` or
:meth:`ControllerGains.from_dict` and written back with :meth:`ControllerGains.to_metadata`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from taqs.errors import ConfigError

__all__ = [
    "GAINS_RECORD",
    "VEHICLE_RECORD",
    "AttitudeGains",
    "CompensatorGains",
    "ControllerGains",
    "NominalVehicle",
    "PositionGains",
]

#: Name of the MCAP metadata record that carries the controller gains (flat ``field -> str``).
GAINS_RECORD = "taqs.controller"
#: Name of the MCAP metadata record with the nominal vehicle data (docs/architecture.md).
VEHICLE_RECORD = "taqs.vehicle"


def _check_positive(obj: object, names: tuple[str, ...], *, allow_zero: bool = False) -> None:
    for name in names:
        v = getattr(obj, name)
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise ConfigError(f"{type(obj).__name__}.{name}: expected a number, got {v!r}")
        if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
            kind = "non-negative" if allow_zero else "positive"
            raise ConfigError(f"{type(obj).__name__}.{name}: must be finite and {kind}, got {v!r}")
        object.__setattr__(obj, name, float(v))


@dataclass(frozen=True)
class PositionGains:
    """Gains of the position loop (paper eq. 4 to 6; Section 5 values).

    Attributes
    ----------
    kxp, kyp : float
        Horizontal proportional gains, 1/s^2 (m/s^2 of commanded acceleration per m of error).
    kxd, kyd : float
        Horizontal derivative gains, 1/s (m/s^2 per m/s).
    kzp : float
        Height proportional gain, 1/s^2, of the dimensionally consistent law
        ``u4 = m (-kzp e - kzd e' + z_d'' + g) / (cos phi cos theta)``.
    kzd : float
        Height derivative gain, 1/s.
    c_sat : float
        Saturation margin, dimensionless in (0, 1): the arcsine argument is limited to
        ``1 - c_sat``, so the largest commanded tilt is ``arcsin(1 - c_sat)``. The paper gives no
        value; 0.5 (30 deg) is this project's choice.
    """

    kxp: float = 0.49
    kxd: float = 4.9
    kyp: float = 0.49
    kyd: float = 4.9
    kzp: float = 2.5
    kzd: float = 45.0
    c_sat: float = 0.5

    def __post_init__(self) -> None:
        _check_positive(self, ("kxp", "kxd", "kyp", "kyd", "kzp", "kzd"), allow_zero=True)
        _check_positive(self, ("c_sat",))
        if not self.c_sat < 1.0:
            raise ConfigError(f"PositionGains.c_sat: must lie in (0, 1), got {self.c_sat!r}")


@dataclass(frozen=True)
class AttitudeGains:
    """PD attitude gains (paper eq. 9; Section 5 values).

    ``u_i^PD = -k_ip x_i - k_id x_{i+3}`` with ``x_i`` the angle error (rad) and ``x_{i+3}`` its
    rate (rad/s), ``u_i`` in N (``u1 = f2 - f4``, ``u2 = f1 - f3``, ``u3 = f1 - f2 + f3 - f4``).

    Attributes
    ----------
    k1p, k2p, k3p : float
        Roll, pitch, yaw proportional gains, N/rad.
    k1d, k2d, k3d : float
        Roll, pitch, yaw derivative gains, N s/rad.
    """

    k1p: float = 6.0
    k1d: float = 2.0
    k2p: float = 6.0
    k2d: float = 2.0
    k3p: float = 4.0
    k3d: float = 2.0

    def __post_init__(self) -> None:
        _check_positive(self, ("k1p", "k1d", "k2p", "k2d", "k3p", "k3d"), allow_zero=True)

    @property
    def kp(self) -> np.ndarray:
        """Proportional gains (k1p, k2p, k3p), shape (3,), N/rad."""
        return np.array([self.k1p, self.k2p, self.k3p])

    @property
    def kd(self) -> np.ndarray:
        """Derivative gains (k1d, k2d, k3d), shape (3,), N s/rad."""
        return np.array([self.k1d, self.k2d, self.k3d])


@dataclass(frozen=True)
class CompensatorGains:
    """Robust-compensator filter gains (paper eq. 11 and 12; Section 5 values).

    ``F_i(p) = g_i1 g_i2 / ((p + g_i1)(p + g_i2))``, so both are corner frequencies in rad/s
    (1/s). F is symmetric in the pair; the realization (eq. 12) is not, but gives the same
    input-output map.

    Attributes
    ----------
    g11, g12 : float
        Roll channel, rad/s.
    g21, g22 : float
        Pitch channel, rad/s.
    g31, g32 : float
        Yaw channel, rad/s.
    """

    g11: float = 4.0
    g12: float = 20.0
    g21: float = 5.0
    g22: float = 20.0
    g31: float = 8.0
    g32: float = 30.0

    def __post_init__(self) -> None:
        _check_positive(self, ("g11", "g12", "g21", "g22", "g31", "g32"))

    @property
    def g1(self) -> np.ndarray:
        """(g11, g21, g31), shape (3,), rad/s."""
        return np.array([self.g11, self.g21, self.g31])

    @property
    def g2(self) -> np.ndarray:
        """(g12, g22, g32), shape (3,), rad/s."""
        return np.array([self.g12, self.g22, self.g32])


_GROUPS: dict[str, type] = {
    "position": PositionGains,
    "attitude": AttitudeGains,
    "compensator": CompensatorGains,
}


@dataclass(frozen=True)
class ControllerGains:
    """All gains of the controller, grouped by loop. Defaults: the paper's Section 5."""

    position: PositionGains = field(default_factory=PositionGains)
    attitude: AttitudeGains = field(default_factory=AttitudeGains)
    compensator: CompensatorGains = field(default_factory=CompensatorGains)

    def __post_init__(self) -> None:
        for name, cls in _GROUPS.items():
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(f"ControllerGains.{name}: expected {cls.__name__}, "
                                  f"got {type(getattr(self, name)).__name__}")

    # -- (de)serialisation ------------------------------------------------------------------
    def to_dict(self) -> dict[str, dict[str, float]]:
        """Nested ``{"position": {...}, "attitude": {...}, "compensator": {...}}`` of floats."""
        return {name: asdict(getattr(self, name)) for name in _GROUPS}

    def to_metadata(self) -> dict[str, str]:
        """Flat ``field -> repr(float)`` mapping, the form of an MCAP metadata record
        (record name :data:`GAINS_RECORD`). Round-trips through :meth:`from_metadata`."""
        return {k: repr(float(v)) for group in self.to_dict().values() for k, v in group.items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "gains") -> ControllerGains:
        """Gains from a mapping, nested by group or flat by field name; missing fields keep
        their defaults.

        Parameters
        ----------
        data : mapping
            Either ``{"position": {"kxp": 0.5, ...}, "attitude": {...}, ...}`` or flat
            ``{"kxp": 0.5, "k1p": 6, ...}``; values numbers or numeric strings.
        source : str
            Named in error messages (a file name, a metadata record).

        Raises
        ------
        taqs.errors.ConfigError
            An unknown group or field, a value that is not a number, or a value out of range.
        """
        if not isinstance(data, Mapping):
            raise ConfigError(f"{source}: expected a mapping of gains, got {type(data).__name__}")
        flat: dict[str, Any] = {}
        for key, value in data.items():
            if key in _GROUPS:
                if not isinstance(value, Mapping):
                    raise ConfigError(f"{source}: {key}: expected a mapping, got {value!r}")
                for k, v in value.items():
                    if k not in {f.name for f in fields(_GROUPS[key])}:
                        raise ConfigError(f"{source}: {key}.{k}: unknown gain")
                    flat[k] = v
            else:
                flat[key] = value
        return cls._from_flat(flat, source=source, strict=True)

    @classmethod
    def from_metadata(cls, metadata: Mapping[str, Any], *, strict: bool = False,
                      source: str | None = None) -> ControllerGains:
        """Gains from a log's metadata.

        Parameters
        ----------
        metadata : mapping
            Either the whole ``Flight.metadata`` (record name -> record), from which the
            :data:`GAINS_RECORD` record is taken, or that record itself (flat, string values).
            Fields absent keep their defaults.
        strict : bool
            Raise on keys that are not gain names (default: ignore them, metadata records may
            carry other information).
        source : str, optional
            Named in error messages; defaults to the record name.
        """
        record: Any = metadata.get(GAINS_RECORD, metadata) if isinstance(metadata, Mapping) \
            else metadata
        if not isinstance(record, Mapping):
            raise ConfigError(f"{source or GAINS_RECORD}: expected a mapping, "
                              f"got {type(record).__name__}")
        return cls._from_flat(dict(record), source=source or GAINS_RECORD, strict=strict)

    @classmethod
    def _from_flat(cls, flat: dict[str, Any], *, source: str, strict: bool) -> ControllerGains:
        groups: dict[str, dict[str, float]] = {name: {} for name in _GROUPS}
        owner = {f.name: name for name, gcls in _GROUPS.items() for f in fields(gcls)}
        for key, value in flat.items():
            if key not in owner:
                if strict:
                    raise ConfigError(f"{source}: {key}: unknown gain "
                                      f"(known: {', '.join(sorted(owner))})")
                continue
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise ConfigError(f"{source}: {key}: not a number: {value!r}") from None
            groups[owner[key]][key] = number
        try:
            return cls(**{name: _GROUPS[name](**vals) for name, vals in groups.items()})
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None


@dataclass(frozen=True)
class NominalVehicle:
    """Nominal (design) values of the vehicle the controller is tuned for.

    Defaults are an X650-class '+' quadrotor chosen by this project (the paper's Table 1 is
    missing): 1.5 kg, 0.325 m arms, 8 N per rotor (thrust-to-weight 2.2), k_f = 0.016 m,
    I = diag(0.025, 0.025, 0.045) kg m^2, so ``b_phi^N = b_theta^N = l / I_xx = 13.0`` and
    ``b_psi^N = k_f / I_zz = 0.356`` (rad/s^2 per N of u).

    Attributes
    ----------
    mass_kg : float
        Mass, kg.
    arm_length_m : float
        Distance l from the centre of mass to each rotor, m (the u1, u2 scale).
    ixx_kg_m2, iyy_kg_m2, izz_kg_m2 : float
        Principal moments of inertia about x_B, y_B, z_B, kg m^2.
    k_f_m : float
        Yaw reaction torque per newton of thrust, m (N m / N).
    thrust_min_n, thrust_max_n : float
        Limits of each rotor's thrust, N (the mixer keeps every f_i within them).
    motor_time_constant_s : float
        First-order motor lag, s. Not used by the control law; the analysis uses it as the
        nominal actuator model.
    motor_delay_s : float
        Transport delay from command to rotor, s (analysis only).
    g_m_s2 : float
        Gravity, m/s^2.
    b_phi_n, b_theta_n, b_psi_n : float or None
        Nominal input gains ``b_i^N`` of the attitude model (rad/s^2 per N). ``None`` (the
        default) derives them: ``l / I_xx``, ``l / I_yy``, ``k_f / I_zz``.
    """

    mass_kg: float = 1.5
    arm_length_m: float = 0.325
    ixx_kg_m2: float = 0.025
    iyy_kg_m2: float = 0.025
    izz_kg_m2: float = 0.045
    k_f_m: float = 0.016
    thrust_min_n: float = 0.0
    thrust_max_n: float = 8.0
    motor_time_constant_s: float = 0.035
    motor_delay_s: float = 0.0
    g_m_s2: float = 9.81
    b_phi_n: float | None = None
    b_theta_n: float | None = None
    b_psi_n: float | None = None

    def __post_init__(self) -> None:
        _check_positive(self, ("mass_kg", "arm_length_m", "ixx_kg_m2", "iyy_kg_m2",
                               "izz_kg_m2", "k_f_m", "thrust_max_n", "g_m_s2"))
        _check_positive(self, ("thrust_min_n", "motor_time_constant_s", "motor_delay_s"),
                        allow_zero=True)
        if not self.thrust_min_n < self.thrust_max_n:
            raise ConfigError("NominalVehicle.thrust_min_n: must be below thrust_max_n "
                              f"({self.thrust_min_n} >= {self.thrust_max_n})")
        derived = {"b_phi_n": self.arm_length_m / self.ixx_kg_m2,
                   "b_theta_n": self.arm_length_m / self.iyy_kg_m2,
                   "b_psi_n": self.k_f_m / self.izz_kg_m2}
        for name, value in derived.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
            else:
                _check_positive(self, (name,))

    @property
    def b_n(self) -> np.ndarray:
        """``(b_phi^N, b_theta^N, b_psi^N)``, shape (3,), rad/s^2 per N."""
        return np.array([self.b_phi_n, self.b_theta_n, self.b_psi_n], dtype=float)

    @property
    def hover_thrust_n(self) -> float:
        """Total thrust that balances gravity, N."""
        return self.mass_kg * self.g_m_s2

    @classmethod
    def from_metadata(cls, metadata: Mapping[str, Any], **overrides: float) -> NominalVehicle:
        """Nominal vehicle from the ``taqs.vehicle`` record (docs/architecture.md).

        Reads ``mass_kg``, ``arm_length_m``, ``k_f_m``, ``ixx_kg_m2``, ``iyy_kg_m2``,
        ``izz_kg_m2`` and, where present, ``thrust_min_n``, ``thrust_max_n``,
        ``motor_time_constant_s``, ``motor_delay_s``; absent keys keep the defaults. Accepts
        the whole ``Flight.metadata`` or the record itself. Keyword ``overrides`` win.
        """
        record: Any = metadata.get(VEHICLE_RECORD, metadata)
        names = {f.name for f in fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, value in record.items():
            if key in names:
                try:
                    kwargs[key] = float(value)
                except (TypeError, ValueError):
                    raise ConfigError(f"{VEHICLE_RECORD}: {key}: not a number: {value!r}") \
                        from None
        kwargs.update(overrides)
        try:
            return cls(**kwargs)
        except ConfigError as exc:
            raise ConfigError(f"{VEHICLE_RECORD}: {exc}") from None

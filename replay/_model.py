"""The identified model as a plant: the simulator's 6-DOF plant configured from PARAMS.json.

Replay does not write a second plant. The paper's attitude model ``eta_i'' = b_i u_i + q_i`` is
the simulator's rigid body with inertias ``I_xx = l / b_phi``, ``I_yy = l / b_theta``,
``I_zz = k_f / b_psi`` (so ``a_i1 = 1 / I``), motors of the identified time constant and delay,
and the identified constant disturbance accelerations ``d_i`` (trim) as the torque of an offset
centre of mass (roll, pitch) and of canted motors (yaw) at hover thrust. The identified
ground effect ``1 / (1 - kappa / h^2)`` is the simulator's Cheeseman-Bennett factor with rotor
radius ``R = 4 sqrt(kappa)``, the identified drag (per unit mass) times the mass its drag.
Whatever the identification did not estimate comes from the log's nominal ``taqs.vehicle`` record, and what
that lacks (landing gear, rotor radius, drag) from the simulator's X650-class defaults; the
:class:`IdentifiedModel` lists where each value came from, and the report shows it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from taqs.sim import GRAVITY_M_S2, PARAM_INDEX as P, VehicleParams, pack_params
from taqs.sysid import IdentifiedParams, ParamValue, load_params
from taqs.errors import ConfigError

__all__ = [
    "VEHICLE_ALIASES",
    "IdentifiedModel",
    "ParamsLike",
    "as_identified_params",
    "identified_model",
    "param_value",
    "scaled_model",
    "vehicle_record",
]

#: what the replay takes as parameters: the typed result, a PARAMS.json document (or its
#: ``parameters`` object), or nothing (the nominal vehicle)
ParamsLike = IdentifiedParams | Mapping[str, Any] | None


def as_identified_params(params: ParamsLike) -> IdentifiedParams | None:
    """``params`` as :class:`sysid.IdentifiedParams`.

    A document with a ``schema`` is checked by ``sysid.load_params``; a bare mapping (a
    ``parameters`` object, or a document without schema: tests, hand-written files) is taken
    by the schema's names only (``docs/params-schema.md``), entries ``{"value": x, ...}`` or
    plain numbers; a value that is not a finite number counts as not identified.
    """
    if params is None or isinstance(params, IdentifiedParams):
        return params
    if "schema" in params:
        return load_params(params)
    table = params.get("parameters", params)
    out: dict[str, ParamValue] = {}
    for name, entry in (table.items() if isinstance(table, Mapping) else ()):
        e = entry if isinstance(entry, Mapping) else {"value": entry}
        out[str(name)] = ParamValue(_finite_or_none(e.get("value")),
                                    _finite_or_none(e.get("std")), str(e.get("unit", "")),
                                    str(e.get("status", "identified")))
    return IdentifiedParams(parameters=out, document=params)


def _finite_or_none(v: Any) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if np.isfinite(f) else None


def param_value(params: ParamsLike, name: str) -> float | None:
    """The value of PARAMS.json parameter ``name`` (``docs/params-schema.md``; only the names
    sysid writes), None when absent, not identified or not finite."""
    p = as_identified_params(params)
    v = p.get(name) if p is not None else None
    return v if v is not None and np.isfinite(v) else None


@dataclass(frozen=True)
class IdentifiedModel:
    """A plant for replay.

    Attributes
    ----------
    vehicle : sim.VehicleParams
        The vehicle the plant flies.
    packed : ndarray, shape (N_PARAMS,)
        ``vehicle`` packed for the compiled plant, with the log's rotor geometry.
    delay_s : float
        Transport delay from command to motor, s.
    b : ndarray, shape (3,)
        ``(b_phi, b_theta, b_psi)`` of the model, rad/s^2 per N.
    sources : dict
        Quantity -> ``"identified"`` | ``"metadata"`` | ``"assumed"``.
    """

    vehicle: VehicleParams
    packed: np.ndarray = field(repr=False)
    delay_s: float
    b: np.ndarray
    sources: dict[str, str]


#: other spellings of ``taqs.vehicle`` keys written by other recorders -> the architecture's
VEHICLE_ALIASES = {"ixx_kgm2": "ixx_kg_m2", "iyy_kgm2": "iyy_kg_m2", "izz_kgm2": "izz_kg_m2",
                   "f_max_n": "thrust_max_n", "b_phi_n": "b_phi_n", "b_theta_n": "b_theta_n",
                   "b_psi_n": "b_psi_n", "gravity_mps2": "g_m_s2"}


def vehicle_record(metadata: Mapping[str, Any] | None) -> dict[str, Any]:
    """The ``taqs.vehicle`` record with other recorders' key spellings mapped to ours.

    Accepts the whole ``Flight.metadata`` or the record itself; keys already spelt our way
    win over aliases.
    """
    md = dict(metadata or {})
    rec = md.get("taqs.vehicle", md)
    rec = dict(rec) if isinstance(rec, Mapping) else {}
    for k, v in list(rec.items()):
        name = VEHICLE_ALIASES.get(k.lower())
        if name is not None and name != k and name not in rec:
            rec[name] = v
    return rec


def _md_float(record: Mapping[str, Any], key: str) -> float | None:
    try:
        v = float(record[key])
    except (KeyError, TypeError, ValueError):
        return None
    return v if np.isfinite(v) and v > 0 else None


def identified_model(params: ParamsLike, metadata: Mapping[str, Any] | None = None,
                     *, geometry: Any = None, b_scale: tuple[float, float, float] = (1, 1, 1)
                     ) -> IdentifiedModel:
    """The replay plant of an identification result.

    Parameters
    ----------
    params : sysid.IdentifiedParams, PARAMS.json mapping, or None
        The identified parameters (:func:`as_identified_params`). None flies the nominal
        vehicle of the metadata (a model check of the nominal values).
    metadata : mapping, optional
        ``Flight.metadata`` (or its ``taqs.vehicle`` record).
    geometry : controller.RotorGeometry, optional
        Rotor layout (default: from the metadata, else the profile's '+' frame).
    b_scale : (float, float, float)
        Multiply each ``b_i`` (the robustness sweep moves each by ``1 +/- rho``).

    Raises
    ------
    ConfigError
        A non-positive b_i, or a model the simulator's checks refuse (cannot lift its mass).
    """
    from taqs.controller import RotorGeometry  # controller imports nothing of replay

    params = as_identified_params(params)
    md = dict(metadata or {})
    rec = vehicle_record(md)
    if geometry is None:
        try:
            geometry = RotorGeometry.from_metadata(md) if rec else RotorGeometry.plus()
        except ConfigError:
            geometry = RotorGeometry.plus()
    default = VehicleParams()
    pick = _Picker(rec)
    src = pick.sources
    kw: dict[str, Any] = {}
    l_m, kf = geometry.arm_length_m, geometry.k_f_m
    src["arm_length_m"] = src["k_f_m"] = "metadata" if rec else "assumed"
    kw["mass_kg"] = pick("mass_kg", param_value(params, "mass_eff"), "mass_kg", default.mass_kg)
    inertia = {}
    for i, (b_key, axis, md_key, lever) in enumerate(
            (("b_phi", "ixx_kg_m2", "ixx_kg_m2", l_m), ("b_theta", "iyy_kg_m2", "iyy_kg_m2", l_m),
             ("b_psi", "izz_kg_m2", "izz_kg_m2", kf))):
        b_id = param_value(params, b_key)
        if b_id is not None and b_id <= 0:
            raise ConfigError(f"PARAMS: {b_key} must be positive, got {b_id}")
        j = lever / b_id if b_id is not None else None
        j = pick(axis, j, md_key, getattr(default, axis))
        inertia[axis] = j / float(b_scale[i])
    kw.update(inertia)
    kw["ixz_kg_m2"] = 0.0
    src["products_of_inertia"] = "assumed"
    kw["motor_tau_s"] = pick("motor_tau_s", param_value(params, "tau_m"),
                             "motor_time_constant_s", default.motor_tau_s)
    kw["motor_tau_s"] = max(kw["motor_tau_s"], 1e-3)  # the plant needs tau > 0
    delay = pick("motor_delay_s", param_value(params, "delay"), "motor_delay_s", 0.0)
    kw["motor_delay_s"] = delay
    thrust_hover = kw["mass_kg"] * GRAVITY_M_S2
    d = [param_value(params, k) for k in ("d_phi", "d_theta", "d_psi")]
    kw["com_offset_y_m"] = -(d[0] or 0.0) * inertia["ixx_kg_m2"] / thrust_hover
    kw["com_offset_x_m"] = (d[1] or 0.0) * inertia["iyy_kg_m2"] / thrust_hover
    kw["yaw_cant_m"] = (d[2] or 0.0) * inertia["izz_kg_m2"] / thrust_hover
    src["trim"] = "identified" if any(v is not None for v in d) else "assumed (zero)"
    kw.update(_drag_and_ground(params, kw["mass_kg"], pick, default))
    kw["thrust_max_n"] = pick("thrust_max_n", None, "thrust_max_n", default.thrust_max_n)
    kw["arm_length_m"] = l_m
    kw["k_f_m"] = kf
    normalised = str(rec.get("control_units", "newton")).strip().lower() == "normalised"
    if normalised:
        _per_unit_mass(kw, src, default)
    try:
        vehicle = dataclasses.replace(default, **kw)
    except ConfigError as exc:
        raise ConfigError(f"PARAMS: the identified model is not flyable: {exc}") from None
    packed = _packed_on(vehicle, geometry, normalised, src)
    b = np.array([l_m / inertia["ixx_kg_m2"], l_m / inertia["iyy_kg_m2"],
                  kf / inertia["izz_kg_m2"]])
    return IdentifiedModel(vehicle=vehicle, packed=packed, delay_s=float(delay), b=b,
                           sources=src)


class _Picker:
    """The identified value, else the metadata's, else the assumed one; records which."""

    def __init__(self, rec: Mapping[str, Any]) -> None:
        self.rec = rec
        self.sources: dict[str, str] = {}

    def __call__(self, name: str, ident: float | None, md_key: str | None,
                 fallback: float) -> float:
        if ident is not None:
            self.sources[name] = "identified"
            return ident
        v = _md_float(self.rec, md_key) if md_key else None
        if v is not None:
            self.sources[name] = "metadata"
            return v
        self.sources[name] = "assumed"
        return fallback


def _drag_and_ground(params: Any, mass: float, pick: _Picker, default: VehicleParams
                     ) -> dict[str, float]:
    """Drag (N s/m) and the ground effect's rotor radius (m) of the identification."""
    kw: dict[str, float] = {}
    dxy = [param_value(params, f"drag_{a}_n_s_m") for a in "xy"]
    dxy = [v if v is not None else (None if param_value(params, f"drag_{a}") is None
                                    else param_value(params, f"drag_{a}") * mass)  # type: ignore[operator]
           for v, a in zip(dxy, "xy")]
    got = [v for v in dxy if v is not None and v >= 0]
    kw["drag_xy_n_s_m"] = pick("drag_xy_n_s_m", float(np.mean(got)) if got else None, None,
                               default.drag_xy_n_s_m)
    dz = param_value(params, "drag_z")
    kw["drag_z_n_s_m"] = pick("drag_z_n_s_m", dz * mass if dz is not None and dz >= 0 else None,
                              None, default.drag_z_n_s_m)
    kappa = param_value(params, "ground_effect_kappa")
    kw["rotor_radius_m"] = pick("ground_effect", 4.0 * float(np.sqrt(kappa))
                                if kappa is not None and kappa > 0 else None, None,
                                default.rotor_radius_m)
    return kw


def _per_unit_mass(kw: dict[str, Any], src: Mapping[str, str], default: VehicleParams) -> None:
    """Rotor-command units: forces are in full motor commands, so what is assumed in
    newtons (landing gear, unidentified drag) keeps its dynamics per unit of mass."""
    ratio = kw["mass_kg"] / default.mass_kg
    for name in ("gear_stiffness_n_m", "gear_damping_n_s_m", "gear_viscous_n_s_m"):
        kw[name] = getattr(default, name) * ratio
    for name in ("drag_xy_n_s_m", "drag_z_n_s_m"):
        if src.get(name) == "assumed":
            kw[name] = getattr(default, name) * ratio


def _packed_on(vehicle: VehicleParams, geometry: Any, normalised: bool,
               src: dict[str, str]) -> np.ndarray:
    """The plant's packed parameters with the log's rotor layout."""
    packed = pack_params(vehicle)
    # the log's rotor layout (the simulator's VehicleParams knows only the '+' frame)
    pos = geometry.positions_m_B
    if pos.shape[0] != 4:
        raise ConfigError(f"replay: the simulator's plant has 4 rotors, the log's vehicle "
                          f"{pos.shape[0]}")
    off = np.array([vehicle.com_offset_x_m, vehicle.com_offset_y_m])
    for i in range(4):
        packed[P["r1x"] + 3 * i] = pos[i, 0] - off[0]
        packed[P["r1y"] + 3 * i] = pos[i, 1] - off[1]
        packed[P["s1"] + i] = geometry.spin[i]
    if normalised:
        # rotor-command units (replay.normalised): the inertias are l / b, k_f / b per unit of
        # a full motor command, not kg m^2, and their ratios are not the airframe's; the
        # gyroscopic term w x J w is left out (J isotropic in it), as in the paper's model
        for name in ("jxx", "jyy", "jzz"):
            packed[P[name]] = 1.0
        for name in ("jxy", "jxz", "jyz"):
            packed[P[name]] = 0.0
        src["gyroscopic_coupling"] = "none (normalised units)"
    return packed


def scaled_model(params: ParamsLike, metadata: Mapping[str, Any] | None,
                 channel: int, factor: float, *, geometry: Any = None) -> IdentifiedModel:
    """:func:`identified_model` with ``b[channel]`` multiplied by ``factor``."""
    scale = [1.0, 1.0, 1.0]
    scale[channel] = float(factor)
    return identified_model(params, metadata, geometry=geometry,
                            b_scale=(scale[0], scale[1], scale[2]))

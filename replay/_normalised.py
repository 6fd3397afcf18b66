"""Replay of flights whose control inputs are in normalised units (PX4 imports).

A PX4 log's ``/control`` holds PX4's normalised torque setpoints u1..u3 (-1..1) and collective
u4 (0..1, the per-motor mean), and identification on it gives ``b_i`` in rad/s^2 per normalised
unit and ``thrust_to_mass`` in m/s^2 per unit (``docs/params-schema.md``). The replay runs such a
flight in **rotor-command units**: one "newton" of the plant, the controller and the mixer is one
full motor command (each rotor in 0..1), with the log's rotor geometry (``CA_ROTOR*``). The
identified model is carried into those units through PX4's own allocation:

* PX4 maps u to motor commands with the normalised pseudo-inverse ``f = A u`` of its
  effectiveness matrix (``ControlAllocationPseudoInverse::normalizeControlAllocationMatrix``:
  roll and pitch columns scaled together by ``max_j sqrt(|col_j|^2 / (nnz_j / 2))``, yaw by its
  column's maximum, thrust by the mean magnitude of its column) -- :func:`px4_allocation`;
* the plant's ``u = M f`` (``controller.RotorGeometry``) is then ``D u_px4`` with ``D`` diagonal
  (``M A = D`` for four rotors, and for more whenever M has full row rank), so the model's
  ``b_i`` per rotor-command unit is ``b_i / D_i`` and its (virtual) mass ``D_4 /
  thrust_to_mass``;
* the paper's PD gains (in N/rad on its vehicle, ``b^N`` = 13, 13, 0.356) are rescaled by
  ``b^N_paper / b^N_vehicle`` so that each attitude channel keeps the paper's closed-loop poles
  ``s^2 + b k_d s + b k_p`` (the pole-placement design of ``controller.analysis``, Remark 4,
  which for this model is exactly the rescale); the compensator corners and the position gains
  are vehicle-independent and stay the paper's.

The recorded ``/control`` is replayed as ``A u`` (the torque setpoints at their own 50 Hz rate,
the input identification used), not the 10 Hz ``actuator_motors`` samples that the importer
holds onto them.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from taqs.flightlog import vehicle_record
from taqs.replay._model import ParamsLike, as_identified_params, param_value
from taqs.sim import GRAVITY_M_S2
from taqs.errors import ConfigError

__all__ = [
    "NormalisedUnits",
    "control_units",
    "normalised_control",
    "normalised_replay_inputs",
    "px4_allocation",
    "rescaled_gains",
]


def control_units(metadata: Mapping[str, Any] | None) -> str:
    """``"newton"`` (the default) or the ``taqs.vehicle`` record's ``control_units``."""
    return vehicle_record(metadata or {}).control_units


def px4_allocation(geometry: Any) -> tuple[np.ndarray, np.ndarray]:
    """PX4's normalised control allocation of a rotor geometry.

    Parameters
    ----------
    geometry : controller.RotorGeometry
        Rotor positions (B, FLU, any length unit), spins and ``k_f_m``.

    Returns
    -------
    A : ndarray, shape (n, 4)
        Motor command (0..1 scale) per normalised u1..u4 (u in FLU, as imported).
    D : ndarray, shape (4,)
        ``diag(M A)``: the geometry's u (``M f``) per normalised unit.

    Raises
    ------
    ConfigError
        ``M A`` is not diagonal (the geometry cannot realise PX4's axes independently).
    """
    pos = np.asarray(geometry.positions_m_B, float)
    spin = np.asarray(geometry.spin, float)
    # effectiveness (torque per unit thrust coefficient): roll y f, pitch -x f, yaw k_f spin f
    eff = np.vstack([pos[:, 1], -pos[:, 0], geometry.k_f_m * spin, np.ones(pos.shape[0])])
    mix = np.linalg.pinv(eff)
    mix[np.abs(mix) < 1e-9] = 0.0
    nnz = [max(int(np.count_nonzero(mix[:, j])), 1) for j in range(4)]
    rp = max(float(np.sqrt(mix[:, j] @ mix[:, j] / (nnz[j] / 2.0))) for j in (0, 1))
    scale = np.array([rp, rp, float(np.max(mix[:, 2])), float(np.abs(mix[:, 3]).sum() / nnz[3])])
    if not np.all(scale > 0):
        raise ConfigError("replay: the rotor geometry gives PX4's allocation a zero axis")
    A = mix / scale
    MA = np.asarray(geometry.allocation_matrix, float) @ A
    D = np.diag(MA).copy()
    if np.max(np.abs(MA - np.diag(D))) > 1e-9 * max(1.0, float(np.max(np.abs(D)))) \
            or not np.all(D > 0):
        raise ConfigError("replay: the rotor geometry does not realise PX4's roll, pitch, yaw "
                          "and thrust independently (M A not diagonal and positive)")
    return A, D


@dataclass(frozen=True)
class NormalisedUnits:
    """How a flight in normalised units is replayed (rotor-command units, module docstring).

    Attributes
    ----------
    allocation : ndarray, shape (n, 4)
        PX4's allocation ``A``: motor command per normalised u.
    u_scale : ndarray, shape (4,)
        ``D``: the replay's u (``M f``, rotor-command units) per normalised unit.
    b_normalised : ndarray, shape (3,)
        Identified b_phi, b_theta, b_psi, rad/s^2 per normalised unit.
    b_replay : ndarray, shape (3,)
        The same per rotor-command unit of the replay's u, ``b_normalised / D[:3]``.
    mass_virtual : float
        ``D_4 / thrust_to_mass``: rotor-command units per m/s^2 of specific force.
    thrust_to_mass : float
        m/s^2 per normalised unit of u4 (identified, else ``g / hover_thrust_normalised``).
    hover_thrust_normalised : float or None
        From the log (``taqs.vehicle``), for comparison with ``g / thrust_to_mass``.
    gain_scale : ndarray, shape (3,)
        ``b^N_paper / b_replay``: the factor on the paper's PD gains.
    sources : dict
        Quantity -> where it came from.
    """

    allocation: np.ndarray = field(repr=False)
    u_scale: np.ndarray
    b_normalised: np.ndarray
    b_replay: np.ndarray
    mass_virtual: float
    thrust_to_mass: float
    hover_thrust_normalised: float | None
    gain_scale: np.ndarray
    sources: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (lists and floats)."""
        return {"units": "rotor command (one newton of the replay = one full motor command)",
                "u_scale": [float(v) for v in self.u_scale],
                "b_normalised": [float(v) for v in self.b_normalised],
                "b_replay": [float(v) for v in self.b_replay],
                "mass_virtual": float(self.mass_virtual),
                "thrust_to_mass": float(self.thrust_to_mass),
                "hover_thrust_normalised": self.hover_thrust_normalised,
                "gain_scale": [float(v) for v in self.gain_scale],
                "sources": dict(self.sources)}


def normalised_replay_inputs(params: ParamsLike, metadata: Mapping[str, Any],
                             geometry: Any) -> tuple[dict[str, Any], dict[str, Any],
                                                     NormalisedUnits]:
    """PARAMS.json and metadata carried into rotor-command units, and the conversion.

    Parameters
    ----------
    params : mapping
        PARAMS.json content identified on the normalised ``/control`` (b_i per unit).
    metadata : mapping
        ``Flight.metadata`` with ``control_units = normalised``.
    geometry : controller.RotorGeometry
        The log's rotor geometry.

    Returns
    -------
    params_replay : dict
        A copy of ``params`` with b_i per rotor-command unit and ``mass_eff`` the virtual mass
        (what :func:`replay.identified_model` reads).
    metadata_replay : dict
        ``metadata`` whose ``taqs.vehicle`` gives the controller's nominal vehicle in those
        units: mass, inertias ``l / b``, ``k_f / b``, rotor limits 0..1.
    units : NormalisedUnits

    Raises
    ------
    ConfigError
        No identification, a b_i not identified (a model of a normalised flight cannot be
        borrowed from the nominal vehicle), or neither ``thrust_to_mass`` nor
        ``hover_thrust_normalised``.
    """
    from taqs.controller import NominalVehicle

    typed = as_identified_params(params)
    if typed is None or not typed.parameters:
        raise ConfigError("replay: a flight in normalised units needs its identified model "
                          "(PARAMS.json): the nominal vehicle is in newtons")
    A, D = px4_allocation(geometry)
    src: dict[str, str] = {}
    b = []
    for key in ("b_phi", "b_theta", "b_psi"):
        v = param_value(params, key)
        if v is None or v <= 0:
            raise ConfigError(f"PARAMS: {key} is not identified: a flight in normalised units "
                              "cannot be replayed without it")
        b.append(v)
        src[key] = "identified"
    b_norm = np.array(b)
    rec = dict(vehicle_record(metadata or {}).raw)
    hover: float | None = None
    try:
        h = float(rec["hover_thrust_normalised"])
        hover = h if np.isfinite(h) and 0 < h < 1 else None
    except (KeyError, TypeError, ValueError):
        hover = None
    ttm = param_value(params, "thrust_to_mass")
    if ttm is not None and ttm > 0:
        src["thrust_to_mass"] = "identified"
    elif hover is not None:
        ttm = GRAVITY_M_S2 / hover
        src["thrust_to_mass"] = "metadata (g / hover_thrust_normalised)"
    else:
        raise ConfigError("replay: normalised units need thrust_to_mass (PARAMS) or "
                          "hover_thrust_normalised (taqs.vehicle)")
    b_rep = b_norm / D[:3]
    mass_v = float(D[3] / ttm)
    p2: dict[str, Any] = copy.deepcopy(dict(typed.document))
    table = p2.setdefault("parameters", {}) if "parameters" in p2 else p2
    for key, v, d in zip(("b_phi", "b_theta", "b_psi"), b_rep, D[:3]):
        entry = table.get(key)
        entry = dict(entry) if isinstance(entry, Mapping) else {}
        std = entry.get("std")
        entry.update(value=float(v), unit="rad/s^2 per rotor-command unit",
                     std=None if std is None else float(std) / float(d))
        table[key] = entry
    for key in ("mass_eff", "mass_kg", "mass_eff_kg"):
        table.pop(key, None)
    table["mass_eff"] = {"value": mass_v, "unit": "rotor-command unit / (m/s^2)"}
    l_m, kf = float(geometry.arm_length_m), float(geometry.k_f_m)
    rec_v = dict(rec)
    rec_v.update(mass_kg=repr(mass_v), ixx_kg_m2=repr(float(l_m / b_rep[0])),
                 iyy_kg_m2=repr(float(l_m / b_rep[1])), izz_kg_m2=repr(float(kf / b_rep[2])),
                 thrust_min_n="0.0", thrust_max_n="1.0")
    tau = param_value(params, "tau_m")
    if tau is not None:
        rec_v["motor_time_constant_s"] = repr(float(max(tau, 0.0)))
    md2 = {k: dict(v) if isinstance(v, Mapping) else v for k, v in (metadata or {}).items()}
    md2["taqs.vehicle"] = rec_v
    gain_scale = NominalVehicle().b_n / b_rep
    units = NormalisedUnits(allocation=A, u_scale=D, b_normalised=b_norm, b_replay=b_rep,
                            mass_virtual=mass_v, thrust_to_mass=float(ttm),
                            hover_thrust_normalised=hover, gain_scale=gain_scale, sources=src)
    return p2, md2, units


def normalised_control(ctl: pd.DataFrame, units: NormalisedUnits) -> pd.DataFrame:
    """The recorded ``/control`` with ``thrust1..4_n`` replaced by PX4's allocation of u.

    Parameters
    ----------
    ctl : DataFrame
        ``/control`` in normalised units (u1..u4 columns), index ``t_s``.
    units : NormalisedUnits

    Returns
    -------
    DataFrame
        A copy whose ``thrust{i}_n`` are ``clip(A u, 0, 1)`` (rotor commands, the replay's
        "newtons"); rows without a finite u keep NaN.
    """
    need = [f"u{i}_n" for i in range(1, 5)]
    missing = [c for c in need if c not in ctl.columns]
    if missing:
        raise ConfigError(f"/control: {', '.join(missing)} missing (normalised replay needs u)")
    u = ctl[need].to_numpy(float)
    f = np.clip(u @ units.allocation.T, 0.0, 1.0)
    out = ctl.copy()
    for i in range(min(4, f.shape[1])):
        out[f"thrust{i + 1}_n"] = f[:, i]
    return out


def rescaled_gains(gains: Any, units: NormalisedUnits) -> Any:
    """The paper's PD gains rescaled to this vehicle: ``k * b^N_paper / b_replay`` per channel
    (same closed-loop poles); compensator and position gains unchanged."""
    ag = gains.attitude
    s = units.gain_scale
    att = dataclasses.replace(ag, k1p=ag.k1p * s[0], k1d=ag.k1d * s[0], k2p=ag.k2p * s[1],
                              k2d=ag.k2d * s[1], k3p=ag.k3p * s[2], k3d=ag.k3d * s[2])
    return dataclasses.replace(gains, attitude=att)

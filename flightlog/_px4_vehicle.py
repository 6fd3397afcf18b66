"""The vehicle in a PX4 log: is it a multicopter, and where are its rotors.

PX4 (v1.13 and later, control allocation) stores the rotor layout in the parameters
``CA_ROTOR_COUNT`` and ``CA_ROTOR{i}_PX``, ``_PY`` (position of rotor i relative to the
centre of gravity, FRD, nominally metres) and ``_KM`` (reaction moment per unit thrust;
PX4's allocation adds ``-CT * KM * axis`` with the thrust axis ``(0, 0, -1)`` FRD, so a
positive KM is a reaction torque about +z FRD, i.e. a counter-clockwise propeller seen from
above). The profile's ``rotor{i}_spin`` is the sign of the reaction torque about +z of FLU,
so ``spin = -sign(KM)``; positions go FRD to FLU by ``y -> -y``; PX4's motor i (0-based)
becomes the profile's rotor i + 1.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = ["MAV_TYPE_NAMES", "MULTICOPTER_MAV_TYPES", "rotor_geometry_metadata", "vehicle_kind"]

#: MAV_TYPE values of multicopters (MAVLink common.xml)
MULTICOPTER_MAV_TYPES: frozenset[int] = frozenset({2, 3, 13, 14, 15, 29, 35})

MAV_TYPE_NAMES: dict[int, str] = {
    0: "generic", 1: "fixed wing", 2: "quadrotor", 3: "coaxial helicopter", 4: "helicopter",
    10: "ground rover", 11: "surface boat", 12: "submarine", 13: "hexarotor", 14: "octorotor",
    15: "tricopter", 19: "VTOL tailsitter (duo)", 20: "VTOL tailsitter (quad)",
    21: "VTOL tiltrotor", 22: "VTOL fixed rotor", 23: "VTOL tailsitter", 24: "VTOL tiltwing",
    25: "VTOL reserved", 29: "dodecarotor", 35: "decarotor",
}


def vehicle_kind(params: Mapping[str, float]) -> tuple[bool | None, str]:
    """Whether the log's vehicle is a multicopter, from its ``MAV_TYPE`` parameter.

    Returns
    -------
    (is_multicopter, description)
        ``is_multicopter`` is None when the log has no ``MAV_TYPE``.
    """
    if "MAV_TYPE" not in params:
        return None, "no MAV_TYPE parameter"
    t = int(params["MAV_TYPE"])
    name = MAV_TYPE_NAMES.get(t, "unknown type")
    return t in MULTICOPTER_MAV_TYPES, f"MAV_TYPE={t} ({name})"


def _classify(x: np.ndarray, y: np.ndarray) -> str:
    """``plus`` or ``x`` for 4 rotors on equal arms at 0/90/180/270 or 45/135/... degrees."""
    if x.size != 4:
        return "custom"
    r = np.hypot(x, y)
    if r.min() <= 0 or (r.max() - r.min()) > 1e-3 * r.max():
        return "custom"
    ang = np.sort(np.mod(np.degrees(np.arctan2(y, x)), 360.0))
    if np.allclose(ang, [0, 90, 180, 270], atol=1.0):
        return "plus"
    if np.allclose(ang, [45, 135, 225, 315], atol=1.0):
        return "x"
    return "custom"


def rotor_geometry_metadata(params: Mapping[str, float]) -> tuple[dict[str, str], list[str]]:
    """``taqs.vehicle`` rotor keys from a PX4 log's ``CA_ROTOR*`` parameters.

    Parameters
    ----------
    params : mapping
        The log's initial parameters.

    Returns
    -------
    (metadata, notes)
        ``metadata`` has ``rotor_count``, ``rotor{i}_x_m``, ``rotor{i}_y_m`` (FLU, the
        parameters' units), ``rotor{i}_spin`` (+1/-1), ``frame`` (``x``/``plus``/``custom``),
        ``arm_length_m`` (mean distance of the rotors from the centre) and ``k_f_m`` (mean
        ``|KM|``, m); empty when the log has no ``CA_ROTOR_COUNT``. ``notes`` are
        human-readable remarks for findings (positions that look normalised, rotors tilted).
    """
    notes: list[str] = []
    if "CA_ROTOR_COUNT" not in params:
        return {}, ["no CA_ROTOR_COUNT parameter (PX4 before v1.13): rotor geometry unknown"]
    n = int(params["CA_ROTOR_COUNT"])
    if n < 1:
        return {}, [f"CA_ROTOR_COUNT={n}: no rotors"]
    x = np.array([float(params.get(f"CA_ROTOR{i}_PX", np.nan)) for i in range(n)])
    y_frd = np.array([float(params.get(f"CA_ROTOR{i}_PY", np.nan)) for i in range(n)])
    km = np.array([float(params.get(f"CA_ROTOR{i}_KM", np.nan)) for i in range(n)])
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y_frd)) and np.all(np.isfinite(km))):
        return {}, [f"CA_ROTOR_COUNT={n} but some CA_ROTOR{{i}}_PX/PY/KM are missing"]
    if np.any(km == 0):
        notes.append("a CA_ROTOR{i}_KM is 0: its spin direction is unknown (taken as +1)")
    y = -y_frd
    spin = np.where(km > 0, -1, 1)
    md: dict[str, str] = {"rotor_count": str(n)}
    for i in range(n):
        md[f"rotor{i + 1}_x_m"] = repr(float(x[i]))
        md[f"rotor{i + 1}_y_m"] = repr(float(y[i]))
        md[f"rotor{i + 1}_spin"] = str(int(spin[i]))
    md["frame"] = _classify(x, y)
    arm = float(np.mean(np.hypot(x, y)))
    md["arm_length_m"] = repr(arm)
    md["k_f_m"] = repr(float(np.mean(np.abs(km))))
    if arm > 0.9:
        notes.append(f"CA_ROTOR positions have a mean arm of {arm:.3g}: they look normalised, "
                     "not metres (PX4's allocation only needs their ratios); arm_length_m and "
                     "rotor{i}_x_m/_y_m are in the parameters' units")
    tilted = [i for i in range(n)
              if abs(float(params.get(f"CA_ROTOR{i}_AZ", -1.0)) + 1.0) > 1e-3
              or abs(float(params.get(f"CA_ROTOR{i}_AX", 0.0))) > 1e-3
              or abs(float(params.get(f"CA_ROTOR{i}_AY", 0.0))) > 1e-3]
    if tilted:
        notes.append(f"rotors {[i + 1 for i in tilted]} have a tilted thrust axis "
                     "(CA_ROTOR{i}_AX/AY/AZ): the planar geometry ignores the tilt")
    return md, notes

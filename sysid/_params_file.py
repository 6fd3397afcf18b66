"""PARAMS.json: the documented, stable form of an identification (docs/params-schema.md).

:func:`params_to_dict` turns an :class:`IdentificationResult` into the schema's dict (the CLI
writes it atomically); :func:`load_params` reads it back for the controller and the replay.
``load_params`` is the one place in ``sysid`` that may open a file: it reads the JSON the
command wrote, read-only, and accepts an already-parsed dict as well.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from taqs import __version__
from taqs.errors import ConfigError
from taqs.userfiles import load_json_file

from ._result import IdentificationResult
from ._validation import FitMetrics

__all__ = ["SCHEMA", "IdentifiedParams", "ParamValue", "load_params", "params_to_dict"]

#: schema identifier written to and required from every PARAMS.json
SCHEMA = "taqs.params/1"


def _num(x: float | None, digits: int = 8) -> float | None:
    if x is None or not math.isfinite(float(x)):
        return None
    return float(f"{float(x):.{digits}g}")


def _metrics(m: FitMetrics | None) -> dict[str, Any] | None:
    if m is None:
        return None
    return {"vaf_pct": _num(m.vaf_pct, 5), "nrmse": _num(m.nrmse, 5),
            "theil_u": _num(m.theil_u, 5), "n_samples": m.n_samples}


def params_to_dict(result: IdentificationResult, logs: Sequence[Mapping[str, str]],
                   vehicle: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The PARAMS.json document of ``result``.

    Parameters
    ----------
    result : IdentificationResult
    logs : sequence of {"path": str, "sha256": str}
        The source logs, in the order they were given.
    vehicle : mapping, optional
        The vehicle constants used (arm length, k_f, control units), recorded for reference.
    """
    params = {}
    for name, p in result.parameters.items():
        entry: dict[str, Any] = {"value": _num(p.value), "std": _num(p.std, 4),
                                 "unit": p.unit, "status": p.status, "method": p.method}
        if p.std_naive is not None:
            entry["std_white"] = _num(p.std_naive, 4)
        if p.note:
            entry["note"] = p.note
        if p.upper_limit is not None:
            entry["upper_limit"] = _num(p.upper_limit, 4)
        params[name] = entry
    units = "rad/s^2/unit" if (vehicle or {}).get("control_units") == "normalised" else "rad/s^2/N"
    for name in _REQUIRED:  # always named: null when not identified (load_params requires it)
        params.setdefault(name, {"value": None, "std": None, "unit": units,
                                 "status": "not_identified", "method": None})
    fit = {}
    for ch, f in result.fits.items():
        fit[ch] = {"method": f.method,
                   "train": {"output": _metrics(f.train), "accel": _metrics(f.train_accel)},
                   "validation": {"output": _metrics(f.validation),
                                  "accel": _metrics(f.validation_accel)},
                   "residual_rms": _num(f.residual_rms, 5), "hac_bandwidth": f.hac_bandwidth}
    corr = {k: {"names": names, "matrix": [[_num(x, 4) for x in row] for row in mat.tolist()]}
            for k, (names, mat) in result.correlation.items()}
    return {
        "schema": SCHEMA,
        "parameters": params,
        "fit": fit,
        "segments": [s.to_dict() for s in result.segments],
        "warnings": [{"code": w.code, "message": w.message,
                      **({"channel": w.channel} if w.channel else {}),
                      **({"flight": w.flight} if w.flight else {})} for w in result.warnings],
        "correlation": corr,
        "trims": {k: [_num(v) for v in vals] for k, vals in result.trims.items()},
        "method": result.method_settings,
        "vehicle": dict(vehicle or {}),
        "source": {"logs": [{"path": str(l["path"]), "sha256": str(l["sha256"])} for l in logs],
                   "version": __version__, "tool": "taqs identify-params"},
    }


@dataclass(frozen=True)
class ParamValue:
    """One parameter as loaded: value (None when not identified), std, unit, status."""

    value: float | None
    std: float | None
    unit: str
    status: str


@dataclass(frozen=True)
class IdentifiedParams:
    """A loaded PARAMS.json. ``parameters`` by name; the raw document in ``document``."""

    parameters: Mapping[str, ParamValue]
    document: Mapping[str, Any]

    def get(self, name: str, default: float | None = None) -> float | None:
        """Value of ``name`` if identified, else ``default``."""
        p = self.parameters.get(name)
        return default if p is None or p.value is None else p.value

    def require(self, name: str) -> float:
        """Value of ``name``; ConfigError if absent or not identified."""
        v = self.get(name)
        if v is None:
            raise ConfigError(f"PARAMS: parameters.{name}: not identified in this file")
        return v

    @property
    def b(self) -> tuple[float | None, float | None, float | None]:
        """(b_phi, b_theta, b_psi), None where not identified."""
        return (self.get("b_phi"), self.get("b_theta"), self.get("b_psi"))

    @property
    def warnings(self) -> list[Mapping[str, Any]]:
        return list(self.document.get("warnings", []))


def load_params(path_or_dict: str | os.PathLike[str] | Mapping[str, Any]) -> IdentifiedParams:
    """Load a PARAMS.json (path) or its parsed dict, checking the schema.

    Raises
    ------
    ConfigError
        Unreadable, not JSON, wrong schema, or a malformed parameter (the message names the
        file and the field).
    """
    where = "PARAMS"
    if not isinstance(path_or_dict, (str, os.PathLike)):
        doc: Any = path_or_dict  # a parsed document (checked below: an object)
    else:
        where = os.fspath(path_or_dict)
        doc = load_json_file(where, "PARAMS")  # size, UTF-8, depth and integer limits
    if not isinstance(doc, Mapping):
        raise ConfigError(f"{where}: expected a JSON object")
    if doc.get("schema") != SCHEMA:
        raise ConfigError(f"{where}: schema: expected {SCHEMA!r}, found {doc.get('schema')!r}")
    raw = doc.get("parameters")
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where}: parameters: missing or not an object")
    out = {}
    for name, p in raw.items():
        if not isinstance(p, Mapping) or "value" not in p or "unit" not in p:
            raise ConfigError(f"{where}: parameters.{name}: needs 'value' and 'unit'")
        val, std = p.get("value"), p.get("std")
        for fld, v in (("value", val), ("std", std)):
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                                  or not math.isfinite(v) or abs(v) > 1e300):
                raise ConfigError(f"{where}: parameters.{name}.{fld}: not a finite number")
        out[name] = ParamValue(None if val is None else float(val),
                               None if std is None else float(std), str(p["unit"]),
                               str(p.get("status", "identified")))
    missing = [k for k in _REQUIRED if k not in out]
    if missing:
        raise ConfigError(f"{where}: parameters.{missing[0]}: missing (identify-params always "
                          "writes it, null when not identified); nothing is filled in")
    for block, kind in (("fit", Mapping), ("segments", list), ("warnings", list)):
        if doc.get(block) is not None and not isinstance(doc[block], kind):
            want = "an object" if kind is Mapping else "a list"
            raise ConfigError(f"{where}: {block}: expected {want}, found "
                              f"{type(doc[block]).__name__}")
    for ch, f in (doc.get("fit") or {}).items():
        if not isinstance(f, Mapping) or not all(
                isinstance(f.get(k, {}), Mapping) for k in ("train", "validation")):
            raise ConfigError(f"{where}: fit.{ch}: expected an object with 'train' and "
                              "'validation' objects")
    for i, w in enumerate(doc.get("warnings") or []):
        if not isinstance(w, Mapping):
            raise ConfigError(f"{where}: warnings[{i}]: expected an object")
    return IdentifiedParams(parameters=out, document=doc)


#: parameters a PARAMS.json must name (their value may be null: not identified)
_REQUIRED = ("b_phi", "b_theta", "b_psi")


_ = json.dumps  # the CLI serialises with json.dumps(params_to_dict(...), indent=2)

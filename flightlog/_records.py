"""Typed accessors for the profile's metadata records (``Flight.metadata``).

The records are string maps (MCAP metadata): ``taqs.vehicle`` (nominal constants, rotor
geometry, ``control_units``), ``taqs.flight`` (``case``, ``controller``, ``source``, ...) and
``taqs.controller`` (gains). Code reads them here instead of looking strings up itself:

>>> md = {"taqs.flight": {"case": "Hover", "controller": "PD", "source": "px4_ulog"}}
>>> rec = flight_record(md)
>>> (rec.case, rec.controller, rec.imported_px4)
('hover', 'pd', True)
>>> vehicle_record(md).vehicle_id is None
True
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["CONTROLLER_RECORD", "FLIGHT_RECORD", "VEHICLE_RECORD", "FlightRecord",
           "VehicleRecord", "controller_record", "flight_record", "metadata_of",
           "vehicle_record"]

#: the record names of the profile
VEHICLE_RECORD = "taqs.vehicle"
FLIGHT_RECORD = "taqs.flight"
CONTROLLER_RECORD = "taqs.controller"


def metadata_of(obj: Any) -> Mapping[str, Mapping[str, str]]:
    """``obj.metadata`` of a Flight, or ``obj`` itself when it is the metadata mapping."""
    md = getattr(obj, "metadata", obj)
    return md if isinstance(md, Mapping) else {}


def _record(obj: Any, name: str) -> Mapping[str, str]:
    rec = metadata_of(obj).get(name)
    return rec if isinstance(rec, Mapping) else {}


def _text(rec: Mapping[str, Any], key: str) -> str | None:
    v = rec.get(key)
    if v is None:
        return None
    s = str(v).strip()
    return s or None


@dataclass(frozen=True)
class FlightRecord:
    """``taqs.flight``: what was flown.

    ``case`` and ``controller`` are lower case (None when absent); ``source`` is the
    recorder (``"px4_ulog"`` for a PX4 import).
    """

    case: str | None = None
    controller: str | None = None
    source: str | None = None
    raw: Mapping[str, str] = field(default_factory=dict, repr=False)

    @property
    def imported_px4(self) -> bool:
        return self.source == "px4_ulog"

    @property
    def flown_controller(self) -> str:
        """``"pd"`` or ``"robust"`` (the default when the record says nothing else)."""
        return "pd" if self.controller == "pd" else "robust"


@dataclass(frozen=True)
class VehicleRecord:
    """``taqs.vehicle``: the vehicle's identity and units; ``raw`` holds every key."""

    vehicle_id: str | None = None
    control_units: str = "newton"
    raw: Mapping[str, str] = field(default_factory=dict, repr=False)

    def __bool__(self) -> bool:
        return bool(self.raw)

    @property
    def normalised(self) -> bool:
        return self.control_units == "normalised"


def flight_record(obj: Any) -> FlightRecord:
    """The ``taqs.flight`` record of a Flight (or of its metadata)."""
    rec = _record(obj, FLIGHT_RECORD)
    case, ctl = _text(rec, "case"), _text(rec, "controller")
    return FlightRecord(case=case.lower() if case else None,
                        controller=ctl.lower() if ctl else None,
                        source=_text(rec, "source"), raw=dict(rec))


def vehicle_record(obj: Any) -> VehicleRecord:
    """The ``taqs.vehicle`` record of a Flight (or of its metadata)."""
    rec = _record(obj, VEHICLE_RECORD)
    units = (_text(rec, "control_units") or "newton").lower()
    return VehicleRecord(vehicle_id=_text(rec, "vehicle_id"),
                         control_units="normalised" if units.startswith("normali") else units,
                         raw=dict(rec))


def controller_record(obj: Any) -> Mapping[str, str]:
    """The ``taqs.controller`` record (gains, string values), empty when absent."""
    return dict(_record(obj, CONTROLLER_RECORD))

"""The identification stage and the one PARAMS.json writer.

``identify-params``, ``taqs report`` and ``taqs batch`` identify through
:func:`identify_flights` on the states of :mod:`pipeline.state`'s rule, and write PARAMS.json
through :func:`params_document`: one ``vehicle`` block (every field of
:class:`sysid.VehicleConstants` used), one ``source.logs`` entry per log with its sha256 and
the state source it was identified from.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from taqs.estimation import EstimationResult
from taqs.flightlog import STATE_KINEMATIC_COLUMNS, Flight
from taqs.pipeline._state import StateSource
from taqs.sysid import IdentificationConfig, VehicleConstants
from taqs.sysid import ChannelData
from taqs.sysid import IdentifiedParams, load_params
from taqs.sysid import IdentificationResult
from taqs.progress import ProgressCallback

__all__ = ["Identification", "LogRef", "channel_data", "identify_flights", "params_document",
           "vehicle_block"]

#: STATE_KINEMATIC_COLUMNS in its groups: position, velocity, Euler angles, body rates
_KINEMATIC_GROUPS = tuple(STATE_KINEMATIC_COLUMNS[k:k + 3] for k in range(0, 12, 3))


@dataclass(frozen=True)
class LogRef:
    """One source log of an identification: its path, content hash and the states used."""

    path: str
    sha256: str
    state_source: StateSource | None = None


@dataclass(frozen=True)
class Identification:
    """What the identification stage hands on.

    Attributes
    ----------
    params : sysid.IdentifiedParams
        The typed parameters (``params.document`` is the PARAMS.json document).
    result : sysid.IdentificationResult
        The in-process result (fit traces for the report's plots).
    vehicle : sysid.VehicleConstants
    """

    params: IdentifiedParams
    result: IdentificationResult
    vehicle: VehicleConstants

    @property
    def document(self) -> Mapping[str, Any]:
        return self.params.document

    @property
    def success(self) -> bool:
        return bool(self.result.success)


def _estimate_frame(estimation: EstimationResult) -> pd.DataFrame:
    """The EKF's kinematic states (``flightlog.STATE_KINEMATIC_COLUMNS``, the columns sysid
    reads), float64, one array per column, index ``t_s``.

    Only those 12 of ``to_frame``'s 40 columns: an hour at 1 kHz is 0.35 GB here instead of a
    1.2 GB frame and its 1.2 GB copy. One array per column (``copy=False`` keeps them apart):
    sysid writes into the arrays it selects, which pandas' copy-on-write hands out read-only
    from a single block.
    """
    st = estimation.states
    blocks = (st.position_m_W, st.velocity_m_s_W, st.euler_rad, st.body_rates_rad_s)
    cols = {c: np.array(b[:, k % 3], dtype=float)
            for b, names in zip(blocks, _KINEMATIC_GROUPS) for k, c in enumerate(names)}
    return pd.DataFrame(cols, index=pd.Index(np.array(st.t_s, dtype=float), name="t_s"),
                        copy=False)


def channel_data(flight: Flight, source: StateSource, estimation: EstimationResult | None = None,
                 *, rate_source: str = "gyro", name: str | None = None) -> ChannelData:
    """``sysid.channel_data_from_flight`` on the states of ``source``."""
    from taqs.sysid import channel_data_from_flight

    if source.kind == "ekf":
        if estimation is None:
            raise ValueError("the EKF state source needs the EKF's result")
        return channel_data_from_flight(flight, estimate=_estimate_frame(estimation),
                                        rate_source=rate_source, name=name)
    topic = "/state_estimate" if source.kind == "onboard" else "/ground_truth"
    return channel_data_from_flight(flight, rate_source=rate_source, state_source=topic,
                                    name=name)


def vehicle_block(vehicle: VehicleConstants) -> dict[str, Any]:
    """PARAMS.json ``vehicle``: every constant the identification used."""
    return dataclasses.asdict(vehicle)


def params_document(result: IdentificationResult, logs: Sequence[LogRef],
                    vehicle: VehicleConstants) -> dict[str, Any]:
    """The PARAMS.json document (docs/params-schema.md): the one writer of the toolkit."""
    from taqs.sysid import params_to_dict

    doc = params_to_dict(result, [{"path": r.path, "sha256": r.sha256} for r in logs],
                         vehicle=vehicle_block(vehicle))
    for entry, ref in zip(doc["source"]["logs"], logs):
        if ref.state_source is not None:
            entry["state_source"] = ref.state_source.as_dict()
    return doc


def identify_flights(datas: Sequence[ChannelData], logs: Sequence[LogRef],
                     vehicle: VehicleConstants, config: IdentificationConfig | None = None, *,
                     progress: ProgressCallback | None = None) -> Identification:
    """Identify one vehicle from its flights' channel data (:func:`channel_data`).

    The result is returned whether or not it succeeded (``.success``; PARAMS.json then says
    why in its warnings).
    """
    from taqs.sysid import identify

    result = identify(list(datas), vehicle, config, progress=progress)
    doc = params_document(result, logs, vehicle)
    return Identification(params=load_params(doc), result=result, vehicle=vehicle)


def as_params(params: IdentifiedParams | Mapping[str, Any] | None) -> IdentifiedParams | None:
    """Typed parameters from a PARAMS.json document (checked), or as given."""
    if params is None or isinstance(params, IdentifiedParams):
        return params
    return load_params(params)

"""A log's hand-off to the batch's predictions: what its worker already has, sent back with it.

The consecutive-flight predictions (:mod:`fleet.predict`) take from flight A its model, its
estimate error and its air, and from flight B its references, arming, metadata and state
trajectory. The worker that processed a log has all of it in memory: the model, estimate
error and air are the fields of the log's own replay suite (``replay.replay_flight`` derives
them before it replays anything, exactly as ``replay.prediction_source`` does), the rest is
its flight and its estimate. :func:`prediction_kit` packs them into a small
:class:`PredictionKit` that travels back with the log's outcome (in memory, never landed),
so a prediction neither reads the two logs and the estimate again nor derives A's disturbance
and estimate error a second time. Whatever a kit cannot stand for exactly is left out, and
the prediction then reads the result folder as before (the same numbers either way: tested).
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass
from typing import Any

__all__ = ["KIT_TOPICS", "PredictionKit", "estimate_kit_trajectory", "prediction_kit"]

#: the topics a prediction reads of flight B (``replay.References.from_flight``)
KIT_TOPICS = ("/setpoint", "/control")
#: a log whose estimate table is larger than this (bytes) hands over no trajectory: an hour
#: at 1 kHz would be held twice in the worker and once more in the batch for every log
MAX_TRAJECTORY_BYTES = 64 * 2**20


@dataclass(frozen=True)
class PredictionKit:
    """What the predictions need of one log, from the worker that processed it.

    ``sha256`` and ``settings_sha256`` name the run (a kit is used only for the landed result
    of the same log content and settings). ``flight`` holds the log's metadata and
    :data:`KIT_TOPICS` alone; ``recorded`` is its state trajectory as the predictions read it
    from the result folder (``estimate.parquet`` for the EKF: with its thrust columns);
    ``source`` is its model, estimate error and air as flight A (``replay.FlightSource``), or
    None when its replay did not run on its own identified parameters (then a prediction from
    it derives them from the result folder). ``nbytes``: about what it holds in memory.
    """

    sha256: str
    settings_sha256: str
    flight: Any
    recorded: Any
    source: Any | None
    nbytes: int


def _frame_bytes(df: Any) -> int:
    """``df.memory_usage(index=True, deep=False).sum()`` (bytes), from the dtypes when every
    column is a numpy one (pandas builds a Series per column for it: 3 ms for an estimate
    table, a third of the EKF stage's own work)."""
    import numpy as np

    dtypes = list(df.dtypes)
    if all(isinstance(d, np.dtype) for d in dtypes):
        return int(df.index.memory_usage(deep=False)) + len(df) * sum(d.itemsize for d in dtypes)
    return int(df.memory_usage(index=True, deep=False).sum())


def _array_bytes(obj: Any, depth: int = 4) -> int:
    """The bytes of the numpy arrays ``obj`` holds (dataclass fields, sequences, mappings,
    ``depth`` levels down): what dominates a kit's memory."""
    import dataclasses

    import numpy as np

    if isinstance(obj, np.ndarray):
        return int(obj.nbytes)
    if depth <= 0 or obj is None:
        return 0
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        items: Any = (getattr(obj, f.name) for f in dataclasses.fields(obj))
    elif isinstance(obj, (tuple, list)):
        items = obj
    elif isinstance(obj, dict):
        items = obj.values()
    else:
        return 0
    return sum(_array_bytes(x, depth - 1) for x in items)


def estimate_kit_trajectory(frame: Any, label: str) -> Any | None:
    """The EKF state source's trajectory as the predictions read it from ``estimate.parquet``
    (``Trajectory.from_frame`` of the table written there, thrust columns and all), or None
    for a table over :data:`MAX_TRAJECTORY_BYTES`."""
    from taqs.replay import Trajectory

    if _frame_bytes(frame) > MAX_TRAJECTORY_BYTES:
        return None
    return Trajectory.from_frame(frame, label=label)


def _own_source(artifacts: dict[str, Any], params_text: str | None) -> Any | None:
    """The replay suite's model, estimate error and air when the suite flew this log's own
    identified parameters, exactly as PARAMS.json records them (what a prediction reads)."""
    from taqs.replay import FlightSource

    suite = artifacts.get("replay")
    ident = artifacts.get("identified_params")
    if suite is None or ident is None or "borrowed" in artifacts or params_text is None:
        return None
    try:  # a value PARAMS.json writes differently (a NaN, a str) would give another model
        if json.loads(params_text) != dict(ident.document):
            return None
    except ValueError:
        return None
    # the derivation reads the recorded states, never their thrust columns: the suite's
    # trajectory (without them) gives what estimate.parquet's gives (tests/test_fleet_predict)
    return FlightSource(suite.model, suite.feedback, suite.process)


def prediction_kit(ctx: Any, sha256: str, settings_sha256: str) -> PredictionKit | None:
    """The :class:`PredictionKit` of a processed log (a :class:`fleet.StageContext` after the
    stages), or None when the log has nothing a prediction could use from memory: an imported
    ULog (the predictions read its ``flight.mcap``), no state trajectory, an estimate too large.
    """
    from taqs.replay import Trajectory

    flight = ctx.artifacts.get("flight")
    label = str(ctx.row.get("state_source") or "")
    if flight is None or ctx.log_format != "mcap" or not label:
        return None
    if label.startswith("EKF"):
        recorded = ctx.artifacts.get("kit_recorded")
    else:
        try:
            recorded = Trajectory.from_flight(flight, label or "/state_estimate")
        except Exception:  # noqa: BLE001 - the prediction reports it from the result folder
            return None
    if recorded is None:
        return None
    slim = copy.copy(flight)
    slim.topics = {k: v for k, v in flight.topics.items() if k in KIT_TOPICS}
    slim.findings = []
    params = ctx.output("PARAMS.json")
    source = _own_source(ctx.artifacts, params.read_text(encoding="utf-8")
                         if params.is_file() else None)
    nbytes = sum(_frame_bytes(df) for df in slim.topics.values()) + _array_bytes(
        (recorded, source))
    return PredictionKit(sha256, settings_sha256, slim, recorded, source, nbytes)

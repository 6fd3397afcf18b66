"""What the report is made from: the flight and whatever the pipeline computed on it.

The report never runs the numerics itself (:mod:`report.pipeline` does); it renders a
:class:`ReportInputs`. Each stage that could not run leaves its field ``None`` and a one-line
reason in ``stage_errors``, and the report says so in its section instead of failing whole.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from taqs.flightlog import Flight
from taqs.pipeline import Claims
from taqs.pipeline import EkfVerdict
from taqs.pipeline import StateSource
from taqs.replay import Trajectory

__all__ = ["EkfView", "LogInfo", "ReportInputs", "SensorConsistency"]


@dataclass(frozen=True)
class SensorConsistency:
    """Innovations and NIS of one sensor of the EKF.

    Attributes
    ----------
    name : str
        Sensor ("sonar", "flow", "mag", "position").
    t_s : ndarray, shape (n,)
        Update times (s).
    innovation : ndarray, shape (n, d)
        Measurement minus prediction, in ``units``.
    nis : ndarray, shape (n,)
        Normalised innovation squared.
    dof : int
        Degrees of freedom of the NIS (the measurement dimension).
    rejected : int
        Updates rejected by the innovation gate.
    units : tuple of str, length d
        Unit of each innovation component.
    labels : tuple of str, length d
        Name of each innovation component.
    """

    name: str
    t_s: np.ndarray
    innovation: np.ndarray
    nis: np.ndarray
    dof: int
    rejected: int = 0
    units: tuple[str, ...] = ()
    labels: tuple[str, ...] = ()


@dataclass(frozen=True)
class EkfView:
    """The EKF's output as the report needs it: the estimate and each sensor's consistency."""

    estimate: Trajectory
    sensors: tuple[SensorConsistency, ...] = ()
    smoothed: bool = False
    filtered: Trajectory | None = None
    elapsed_s: float | None = None
    raw: Any = field(default=None, repr=False)  # the estimator's own result object


@dataclass(frozen=True)
class LogInfo:
    """Facts about the log file itself, gathered at the CLI edge (the report opens no file)."""

    path: str | None = None
    sha256: str | None = None
    size_bytes: int | None = None


@dataclass
class ReportInputs:
    """Everything one report shows.

    ``params`` is the PARAMS.json content (``docs/params-schema.md``); ``params_source`` says
    whether it was given (``"file"``) or identified for this report (``"identified"``).
    ``replay`` is a :class:`replay.ReplaySuite` (or None). ``sysid_result`` is the in-process
    identification result when the pipeline ran identification (for its fit plots).
    ``state_source`` / ``trajectory`` are the states identification, replay and the claims
    used (:mod:`pipeline.state`); ``claims`` the judged claims and ``ekf_verdict`` the EKF's
    consistency verdict (:mod:`pipeline`); a report built without them computes them the
    same way. ``replay_params_from`` names the log whose parameters the replay flew when they
    are not this log's own (a fleet batch lends a vehicle's identification flight's).
    """

    flight: Flight
    log: LogInfo = field(default_factory=LogInfo)
    ekf: EkfView | None = None
    params: dict[str, Any] | None = None
    params_source: str | None = None
    sysid_result: Any = None
    replay: Any = None
    stage_errors: dict[str, str] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)
    state_source: StateSource | None = None
    trajectory: Trajectory | None = None
    claims: Claims | None = None
    ekf_verdict: EkfVerdict | None = None
    replay_params_from: str | None = None

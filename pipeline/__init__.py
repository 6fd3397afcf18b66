"""pipeline: run the toolkit on one flight, one rule per decision.

Stages, each with a typed input and output::

    Flight --(pipeline.ekf)--> EstimationResult --(pipeline.state)--> StateSource, Trajectory
        --(pipeline.identification)--> Identification (IdentifiedParams, PARAMS.json)
        --(replay.replay_flight)--> ReplaySuite --(pipeline.claims)--> Claims

The rules (one place each): the EKF configuration by metadata (:func:`ekf_config_for`), the
state source (:func:`choose_state_source`), which sensors count for the EKF verdict
(:func:`ekf_verdict`), how the claims are judged (:func:`judge_claims`) and how PARAMS.json is
written (:func:`params_document`). ``taqs identify-params``, ``taqs report`` (through
``report.pipeline``), ``taqs ekf-replay`` and every ``taqs batch`` stage (``fleet.pipeline``)
call these; :func:`run_flight` runs them all on one flight.
"""

from taqs.pipeline._claims import Claims, judge_claims
from taqs.pipeline._compile import compile_ahead_for
from taqs.pipeline._ekf import NIS_FRACTION, EkfVerdict, ekf_config_for, ekf_verdict, run_estimation
from taqs.pipeline._identification import (
    Identification, LogRef, as_params, channel_data, identify_flights, params_document,
    vehicle_block,
)
from taqs.pipeline._read import read_input
from taqs.pipeline._run import FlightRun, StageProgress, identify_flight, replay_on, run_flight
from taqs.pipeline._state import (
    STATE_SOURCES, StateSource, choose_state_source, ekf_observes_position, ekf_trajectory,
    state_trajectory,
)

__all__ = [
    "NIS_FRACTION", "STATE_SOURCES", "Claims", "EkfVerdict", "FlightRun", "Identification",
    "LogRef", "StageProgress", "StateSource", "as_params", "channel_data", "choose_state_source",
    "compile_ahead_for",
    "ekf_config_for", "ekf_observes_position", "ekf_trajectory", "ekf_verdict", "identify_flight",
    "identify_flights", "judge_claims", "params_document", "read_input", "replay_on",
    "run_estimation", "run_flight", "state_trajectory", "vehicle_block",
]

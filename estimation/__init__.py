"""estimation: the navigation EKF replay -- error-state EKF, RTS smoother, NIS/NEES.

Pure numerics: takes a Flight's DataFrames (or any mapping of topic -> DataFrame), never
opens a file. See ``docs/estimation.md``.

Entry point
-----------
run_ekf(flight, config=None, *, smooth=True, backend="numba", progress=None)
    -> EstimationResult (smoothed states on the IMU time base, innovations, NIS, NEES).
EkfConfig
    Noise, gating and start parameters (frozen dataclass; ``from_mapping`` for TOML values,
    ``for_imported_px4()`` for PX4 logs without sonar/flow).

Results
-------
EstimationResult, StateTrajectory, InnovationTrace, SensorConsistency, NeesSummary,
AccuracySummary

Output topics (for flightlog.write_flight)
------------------------------------------
result_topics(result) -> (topics, types)

Foxglove (``ekf-replay --layout``)
----------------------------------
layout_json(), pose_topic(states), recording_topics(flight), register_pose_type()

Statistics
----------
chi2_ppf(p, dof)   chi-square quantile without importing scipy.stats
ekf_kernels(...)   the compiled passes with their signatures (jit.compile_ahead)

Checks against ground truth
---------------------------
accuracy_against_truth, nees_against_truth, truth_on_time_base

Modules
-------
rotation   quaternions, SO(3) exp/log, ZYX Euler angles (numba)
models     propagation and measurement models with their Jacobians (numba)
kernels    the compiled forward filter and RTS backward pass
fastmath_kernels  their allocation-free, structure-exploiting linear algebra
reference  the same filter on filterpy's ExtendedKalmanFilter (the reference and baseline)
messages   the output topics and their message types
events     from DataFrames to IMU arrays, measurement events and the initial state
"""

from taqs.estimation._api import BACKENDS, run_ekf
from taqs.estimation._config import EkfConfig, chi2_ppf
from taqs.estimation._consistency import (
    accuracy_against_truth, nees_against_truth, truth_on_time_base,
)
from taqs.estimation._kernels import kernels as ekf_kernels
from taqs.estimation._foxglove import layout_json, pose_topic, recording_topics, register_pose_type
from taqs.estimation._messages import result_topics
from taqs.estimation._result import (
    AccuracySummary, EstimationResult, InnovationTrace, NeesSummary, SensorConsistency,
    StateTrajectory,
)

__all__ = [
                                    "BACKENDS",
                                    "AccuracySummary",
                                    "EkfConfig",
                                    "EstimationResult",
                                    "InnovationTrace",
                                    "NeesSummary",
                                    "SensorConsistency",
                                    "StateTrajectory",
                                    "accuracy_against_truth",
                                    "nees_against_truth",
                                    "result_topics",
                                    "run_ekf",
                                    "truth_on_time_base",
                                    "chi2_ppf",
                                    "ekf_kernels",
                                    "layout_json",
                                    "pose_topic",
                                    "recording_topics",
                                    "register_pose_type",
]

"""sysid: time-domain identification of the TAQS model (a_i1, b_i, motors, height, drag).

No file is opened here (``load_params`` reads the PARAMS.json the command wrote): the CLI
reads logs with ``flightlog`` and passes ``Flight`` objects in.

Data
    channel_data_from_flight(flight, estimate=None, rate_source="gyro") -> ChannelData
    channel_data_from_arrays(t_s, rates_rad_s, u_cmd, ...) -> ChannelData
    ChannelData                        signals of one flight on a uniform grid

Settings
    VehicleConstants(arm_length_m, k_f_m, mass_kg, control_units); .from_metadata(md)
    IdentificationConfig(...)          filter, grids, estimator choice, validation split

Pipeline
    identify(flights, vehicle, config, progress=None) -> IdentificationResult
    select_segments(data, config) -> (mask, [Segment])
    build_design / fit_equation_error / fit_output_error     (sysid.attitude; instruments:
                                       the logged excitation, else the setpoints, else
                                       white-tested lagged commands -- docs/identification.md)
    fit_height / fit_drag                                      (sysid.translational)

Results and files
    IdentificationResult, ParameterEstimate, ChannelFit, IdentificationWarning, Segment
    params_to_dict(result, logs) -> dict     the PARAMS.json document (docs/params-schema.md)
    load_params(path_or_dict) -> IdentifiedParams
    SCHEMA                                   "taqs.params/1"

Numerics
    actuator_response(u_cmd, dt_s, tau_m_s, delay_s)     first-order lag plus delay
    hac_covariance(J, r, bandwidth)                      Newey-West standard errors
    fit_metrics(y, yhat) -> FitMetrics                   VAF, NRMSE, Theil's U
    synthetic_flight(truth, rng)                         a known-parameter flight (tests)

Excitation design (``sysid.plan``)
    design_multisine(duration_s, amplitudes_n)           orthogonal Schroeder multisines
    plan_table(target_rel)                               sized for a precision, rotor limits
    design_plan(params, plan_noise(result), metadata)    PlanDesign from the identified model:
                                                         closed-loop response, predicted std,
                                                         retuned gains if the margin is short
    write_plan(path, design), plan_csv(t, u)             the plan file and its .json beside it

Step responses (``sysid.step_response``)
    flight_step_responses(flight), model_step_responses(params, ...), params_plant(params)
"""

from ._actuator import actuator_response
from ._attitude import CHANNELS, AttitudeDesign, AttitudeFit, build_design, fit_output_error
from ._config import IdentificationConfig, VehicleConstants
from ._data import ChannelData, channel_data_from_arrays, channel_data_from_flight
from ._identify import identify, split_train_validation
from ._iv import fit_equation_error
from ._params_file import SCHEMA, IdentifiedParams, ParamValue, load_params, params_to_dict
from ._plan import PlanDesign, design_plan, plan_csv, plan_noise, plan_table, write_plan
from ._result import ChannelFit, IdentificationResult, IdentificationWarning, ParameterEstimate
from ._segments import Segment, select_segments
from ._step_response import flight_step_responses, model_step_responses, params_plant
from ._synthetic import SyntheticTruth, synthetic_flight
from ._translational import fit_drag, fit_height
from ._uncertainty import correlation_from_cov, hac_covariance, naive_covariance
from ._validation import FitMetrics, fit_metrics, nrmse, theil_u, vaf_pct

__all__ = [
    "CHANNELS", "AttitudeDesign", "AttitudeFit", "ChannelData", "ChannelFit", "FitMetrics",
    "IdentificationConfig", "IdentificationResult", "IdentificationWarning", "IdentifiedParams",
    "ParamValue", "ParameterEstimate", "SCHEMA", "Segment", "SyntheticTruth", "VehicleConstants",
    "actuator_response", "build_design", "channel_data_from_arrays", "channel_data_from_flight",
    "correlation_from_cov", "fit_drag", "fit_equation_error", "fit_height", "fit_metrics",
    "fit_output_error", "hac_covariance", "identify", "load_params", "naive_covariance",
    "nrmse", "params_to_dict", "select_segments", "split_train_validation", "synthetic_flight",
    "theil_u", "vaf_pct",
    # excitation design, step responses
    "flight_step_responses", "model_step_responses", "params_plant", "plan_table", "PlanDesign",
    "design_plan", "plan_csv", "plan_noise", "write_plan",
]

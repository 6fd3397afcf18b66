"""replay: the paper's controller flown on the identified model, against the recorded flight.

Pure numerics: arrays, dataclasses and a :class:`flightlog.Flight` in, result dataclasses out;
no file is opened here.

Trajectories and references
    :class:`Trajectory`, :class:`References`, :data:`STATE_COLUMNS`
Comparison metrics (per channel RMS, max and 95th percentile error, time-aligned)
    :func:`compare_trajectories`, :class:`Comparison`, :class:`ChannelError`, :func:`error_stats`
The identified model as a plant (the simulator's, configured from PARAMS.json)
    :func:`identified_model`, :class:`IdentifiedModel`, :func:`param_value`
Closed loop (controller + model on the recorded /setpoint)
    :func:`replay_closed_loop`, :class:`ClosedLoopResult`, :class:`ReplayConfig`;
    :func:`replay_closed_loop_batch` (many members of one flight flown together);
    :func:`replay_kernels` (its compiled kernels besides the plant's, for ``jit.compile_ahead``)
Open loop (recorded /control through the model, windowed)
    :func:`replay_open_loop`, :class:`OpenLoopResult`, :func:`vaf_percent`
Flights in normalised units (PX4 imports): replayed in rotor-command units
    :func:`px4_allocation`, :func:`normalised_replay_inputs`, :func:`normalised_control`,
    :func:`rescaled_gains`, :class:`NormalisedUnits`
The recorded equivalent disturbance (what the model does not explain), injected into replays
    :func:`equivalent_disturbance`, :class:`Disturbance`
The flight computer's estimate error fed to the replayed controller (recorded or realised)
    :func:`feedback_error`, :class:`FeedbackError`
Coloured noise models (Gauss-Markov per axis, per-channel spectrum) and the air as a process
    :class:`GaussMarkov`, :func:`fit_gauss_markov`, :class:`SpectralNoise`,
    :class:`DisturbanceProcess`, :func:`fit_disturbance_process`
Monte Carlo replays: medians and 90 % intervals of the paper's figures
    :func:`run_monte_carlo`, :class:`MonteCarloConfig`, :class:`MonteCarloCase`,
    :class:`ClaimInterval`
Cross-flight prediction (``taqs predict``)
    :func:`predict_flight`, :class:`Prediction`, :class:`FlightSource` (what B takes from A)
What-if (PD against PD + compensator, b_i +/- rho, pole placement)
    :func:`run_what_if`, :class:`WhatIfCase`, :func:`pd_pole_placement`
The paper's figures
    :func:`evaluate_claims`, :data:`PAPER_CLAIMS`, :class:`ClaimResult`
Everything for one flight
    :func:`replay_flight`, :class:`ReplaySuite`
"""

from taqs.replay._claims import PAPER_CLAIMS, Claim, ClaimResult, claim_windows, evaluate_claims
from taqs.replay._batch_kernel import replay_kernels
from taqs.replay._batch_loop import replay_closed_loop_batch
from taqs.replay._closed_loop import ClosedLoopResult, ReplayConfig, replay_closed_loop
from taqs.replay._disturbance import (
    Disturbance, DisturbanceProcess, equivalent_disturbance, fit_disturbance_process,
)
from taqs.replay._feedback import FeedbackError, feedback_error
from taqs.replay._metrics import (
    ChannelError, Comparison, compare_trajectories, error_stats, wrap_angle,
)
from taqs.replay._model import IdentifiedModel, identified_model, param_value
from taqs.replay._montecarlo import ClaimInterval, MonteCarloCase, MonteCarloConfig, run_monte_carlo
from taqs.replay._noise import GaussMarkov, SpectralNoise, fit_gauss_markov
from taqs.replay._normalised import (
    NormalisedUnits, normalised_control, normalised_replay_inputs, px4_allocation, rescaled_gains,
)
from taqs.replay._open_loop import OpenLoopResult, replay_open_loop, vaf_percent
from taqs.replay._predict import FlightSource, Prediction, predict_flight
from taqs.replay._suite import ReplaySuite, flown_controller, replay_flight, resolve_gains
from taqs.replay._trajectory import STATE_COLUMNS, References, Trajectory
from taqs.replay._whatif import (
    WhatIfCase, design_poles, pd_pole_placement, run_what_if, what_if_cases,
)

__all__ = [
    "PAPER_CLAIMS",
    "STATE_COLUMNS",
    "ChannelError",
    "Claim",
    "ClaimInterval",
    "ClaimResult",
    "ClosedLoopResult",
    "Comparison",
    "Disturbance",
    "DisturbanceProcess",
    "FeedbackError",
    "FlightSource",
    "GaussMarkov",
    "IdentifiedModel",
    "MonteCarloCase",
    "MonteCarloConfig",
    "NormalisedUnits",
    "OpenLoopResult",
    "Prediction",
    "References",
    "ReplayConfig",
    "ReplaySuite",
    "SpectralNoise",
    "Trajectory",
    "WhatIfCase",
    "claim_windows",
    "compare_trajectories",
    "design_poles",
    "equivalent_disturbance",
    "error_stats",
    "evaluate_claims",
    "feedback_error",
    "fit_disturbance_process",
    "fit_gauss_markov",
    "flown_controller",
    "identified_model",
    "normalised_control",
    "normalised_replay_inputs",
    "param_value",
    "pd_pole_placement",
    "predict_flight",
    "px4_allocation",
    "replay_closed_loop",
    "replay_closed_loop_batch",
    "replay_flight",
    "replay_kernels",
    "replay_open_loop",
    "rescaled_gains",
    "resolve_gains",
    "run_monte_carlo",
    "run_what_if",
    "vaf_percent",
    "what_if_cases",
    "wrap_angle",
]

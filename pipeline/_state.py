"""The state source: which trajectory identification, replay and the claims are measured on.

One rule (``"auto"``) for every command: the EKF's (smoothed) states when the log has the
sensors that hold the EKF's position (``/sonar``, and ``/flow`` or ``/position``: the TAQS
profile) or when the log has no onboard estimate; otherwise the log's ``/state_estimate``
(an imported PX4 log: PX4's EKF2 fused the barometer and GNSS that ours does not, and ours
is dead reckoning in height). ``"ekf"`` and ``"onboard"`` force one. If the EKF was wanted
but did not run or diverged, the onboard estimate is used and the source says why.
The choice is recorded (PARAMS.json ``source.logs[].state_source``, summary.json
``generated_by.state_source``, fleet table ``state_source``) and printed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from taqs.estimation import EstimationResult
from taqs.flightlog import Flight
from taqs.errors import MissingTopicError

if TYPE_CHECKING:  # taqs.replay loads when a trajectory is made, not with the pipeline
    from taqs.replay import Trajectory

__all__ = ["STATE_SOURCES", "StateSource", "choose_state_source", "ekf_observes_position",
           "ekf_trajectory", "state_trajectory"]

#: what a caller may ask for
STATE_SOURCES = ("auto", "ekf", "onboard")

Kind = Literal["ekf", "onboard", "ground_truth"]
_TOPIC = {"onboard": "/state_estimate", "ground_truth": "/ground_truth"}


@dataclass(frozen=True)
class StateSource:
    """Where the states came from.

    Attributes
    ----------
    kind : {"ekf", "onboard", "ground_truth"}
    label : str
        ``"EKF (smoothed)"``, ``"EKF (filtered)"``, ``"/state_estimate"`` or ``"/ground_truth"``.
    reason : str
        Why (the rule's branch, in words).
    """

    kind: Kind
    label: str
    reason: str

    def as_dict(self) -> dict[str, str]:
        return {"kind": self.kind, "label": self.label, "reason": self.reason}

    def __str__(self) -> str:
        return f"{self.label} ({self.reason})"


def _has(flight: Flight, topic: str) -> bool:
    df = flight.topics.get(topic)
    return df is not None and len(df) > 0


def ekf_observes_position(flight: Flight) -> bool:
    """True when the log has the sensors the EKF needs for height and horizontal motion
    (sonar, and flow or camera): without them its position is dead reckoning."""
    return _has(flight, "/sonar") and (_has(flight, "/flow") or _has(flight, "/position"))


def choose_state_source(flight: Flight, requested: str = "auto", *,
                        estimation: EstimationResult | None = None,
                        ekf_ran: bool | None = None) -> StateSource:
    """The state source of ``flight`` by the one rule (module docstring).

    ``estimation`` is the EKF's result when it ran (None: not run, or ``ekf_ran=False``);
    with ``ekf_ran=None`` the rule is decided before running it (a caller that has not run
    the EKF yet asks whether it needs to).

    >>> import numpy as np
    >>> from taqs.flightlog._synthetic import synthetic_flight
    >>> choose_state_source(synthetic_flight(1.0, np.random.default_rng(0))).kind
    'ekf'
    >>> choose_state_source(synthetic_flight(1.0, np.random.default_rng(0),
    ...                     topics=["/imu", "/control", "/state_estimate"])).label
    '/state_estimate'
    """
    if requested not in STATE_SOURCES:
        raise ValueError(f"state source must be one of {STATE_SOURCES}, not {requested!r}")
    onboard = _has(flight, "/state_estimate")
    if requested == "onboard":
        want_ekf, why = False, "requested"
    elif requested == "ekf":
        want_ekf, why = True, "requested"
    elif ekf_observes_position(flight):
        want_ekf, why = True, "the log has the EKF's position sensors (sonar, flow or camera)"
    elif not onboard:
        want_ekf, why = True, "the log has no onboard estimate"
    else:
        want_ekf, why = False, ("the log lacks the EKF's position sensors (no sonar with flow "
                                "or camera): the onboard estimate")
    if want_ekf:
        if estimation is not None and estimation.success:
            label = "EKF (smoothed)" if estimation.states.smoothed else "EKF (filtered)"
            return StateSource("ekf", label, why)
        if ekf_ran is None and estimation is None:
            return StateSource("ekf", "EKF (smoothed)", why)
        why = ("the EKF diverged" if estimation is not None else "the EKF did not run")
        why += ": the onboard estimate instead"
    for kind in ("onboard", "ground_truth"):
        if _has(flight, _TOPIC[kind]):
            return StateSource(kind, _TOPIC[kind], why)  # type: ignore[arg-type]
    raise MissingTopicError("no state: the EKF did not run and the log has no "
                            "/state_estimate or /ground_truth", topic="/state_estimate")


def ekf_trajectory(result: EstimationResult, *, filtered: bool = False) -> Trajectory:
    """The EKF's (smoothed, or with ``filtered`` the forward pass's) states as a Trajectory."""
    from taqs.replay import Trajectory

    st = result.filtered if filtered else result.states
    label = "EKF (filtered)" if filtered or not st.smoothed else "EKF (smoothed)"
    return Trajectory(np.asarray(st.t_s, float), np.asarray(st.position_m_W, float),
                      np.asarray(st.velocity_m_s_W, float), np.asarray(st.euler_rad, float),
                      np.asarray(st.body_rates_rad_s, float), label=label)


def state_trajectory(flight: Flight, source: StateSource,
                     estimation: EstimationResult | None = None) -> Trajectory:
    """The trajectory of ``source`` (the EKF's needs ``estimation``)."""
    from taqs.replay import Trajectory

    if source.kind == "ekf":
        if estimation is None:
            raise ValueError("the EKF state source needs the EKF's result")
        return ekf_trajectory(estimation)
    topic = _TOPIC[source.kind]
    df = flight.topics[topic]
    return Trajectory.from_frame(df, topic=topic, label=topic)

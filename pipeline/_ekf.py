"""The EKF stage: one rule for its configuration, one rule for its consistency verdict.

Configuration: the defaults that fit the flight by its metadata
(:meth:`estimation.EkfConfig.default_for`: PX4's for a flight whose ``taqs.flight`` record says
``source = px4_ulog``, whatever the file's suffix), then the user's values on top. Verdict:
every real sensor the filter used (pseudo-measurements excluded: ``estimation.consistency``'s
``PSEUDO_SENSORS``) must have at least :data:`NIS_FRACTION` of its NIS inside the 95 % bounds.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from taqs.estimation import EkfConfig
from taqs.estimation import EstimationResult
from taqs.flightlog import Flight
from taqs.progress import ProgressCallback

__all__ = ["NIS_FRACTION", "EkfVerdict", "ekf_config_for", "ekf_verdict", "run_estimation"]

#: a sensor is consistent when this fraction of its NIS lies inside the 95 % bounds (issue 4)
NIS_FRACTION = 0.9


def ekf_config_for(flight: Flight, values: Mapping[str, object] | None = None, *,
                   source: str = "EKF config") -> EkfConfig:
    """The EKF configuration of ``flight``: defaults by metadata, then ``values``.

    >>> import numpy as np
    >>> from taqs.flightlog._synthetic import synthetic_flight
    >>> flight = synthetic_flight(1.0, np.random.default_rng(0))   # a TAQS-profile flight
    >>> ekf_config_for(flight) == EkfConfig()
    True
    >>> flight.metadata["taqs.flight"] = {"source": "px4_ulog"}     # imported from a ULog
    >>> ekf_config_for(flight) == EkfConfig.for_imported_px4()
    True

    Raises :class:`taqs.errors.ConfigError` naming ``source`` for an unknown key or a value
    of the wrong type.
    """
    base = EkfConfig.default_for(flight)
    if not values:
        return base
    return EkfConfig.from_mapping(dict(values), base, source=source)


def run_estimation(flight: Flight, config: EkfConfig | None = None, *, smooth: bool = True,
                   progress: ProgressCallback | None = None,
                   keep_filtered: bool = True, against_truth: bool = True,
                   retain_bytes: int = 0) -> EstimationResult:
    """EKF (and RTS smoother) on ``flight`` with ``config`` or :func:`ekf_config_for`'s
    (``keep_filtered``, ``retain_bytes``: :func:`estimation.run_ekf`'s).

    ``against_truth=False``: the filter does not see ``/ground_truth``, so it computes no NEES
    or accuracy (``result.nees`` and ``result.accuracy`` empty; about a third of the EKF's time
    on a simulated flight). The states, sigmas, innovations and health are the same: the truth
    is only ever compared with, never fused (``identify-params``, which reports none of it).
    """
    from taqs.estimation import run_ekf

    if not against_truth and "/ground_truth" in flight.topics:
        flight = dataclasses.replace(flight, topics={k: v for k, v in flight.topics.items()
                                                     if k != "/ground_truth"})
    return run_ekf(flight, config or ekf_config_for(flight), smooth=smooth, progress=progress,
                   keep_filtered=keep_filtered, retain_bytes=retain_bytes)


@dataclass(frozen=True)
class EkfVerdict:
    """The EKF's NIS consistency over the sensors it fused.

    Attributes
    ----------
    consistent : bool
        Every judged sensor has at least ``fraction_required`` of its NIS inside the 95 %
        bounds (True when no sensor could be judged: nothing contradicts the filter).
    inside_95 : mapping of str to float
        Judged sensor -> fraction of its used updates with NIS inside the 95 % bounds.
    rejected : mapping of str to int
        Judged sensor -> updates rejected by the gate.
    fraction_required : float
    """

    consistent: bool
    inside_95: Mapping[str, float] = field(default_factory=dict)
    rejected: Mapping[str, int] = field(default_factory=dict)
    fraction_required: float = NIS_FRACTION

    @property
    def sensors(self) -> tuple[str, ...]:
        """The judged sensors, in the filter's order."""
        return tuple(self.inside_95)

    def as_dict(self) -> dict[str, object]:
        return {"consistent": self.consistent, "fraction_required": self.fraction_required,
                "sensors": {k: {"inside_95": (v if math.isfinite(v) else None),
                                "rejected": self.rejected.get(k, 0)}
                            for k, v in self.inside_95.items()}}


def ekf_verdict(result: EstimationResult) -> EkfVerdict:
    """The one consistency verdict (report, fleet table): every real sensor with updates."""
    inside: dict[str, float] = {}
    rejected: dict[str, int] = {}
    for name, c in result.consistency.items():
        if c.pseudo or c.n_used == 0:
            continue
        v = float(c.within_bounds)
        inside[name] = v if math.isfinite(v) else float("nan")
        rejected[name] = int(c.n_rejected)
    ok = all(math.isfinite(v) and v >= NIS_FRACTION for v in inside.values())
    return EkfVerdict(consistent=ok, inside_95=inside, rejected=rejected)

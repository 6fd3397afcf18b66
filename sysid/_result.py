"""Result dataclasses of an identification run."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._segments import Segment
from ._validation import FitMetrics

__all__ = ["ChannelFit", "IdentificationResult", "IdentificationWarning", "ParameterEstimate"]


@dataclass(frozen=True)
class ParameterEstimate:
    """One identified parameter. ``value``/``std`` are None when it is not identified.

    ``status``: ``identified`` (an interval to trust: relative standard error at most 5 %,
    external instruments strong enough); ``weak`` (usable with care: a wider interval, weak
    instruments, lagged-command instruments, or a held-out VAF below 0); ``not_identified``
    (no data, relative standard error above 25 % or instruments too weak: no number is
    given); ``at_bound`` (at or within 2 std of a bound: ``std`` is None and
    ``upper_limit`` the one-sided limit). ``std`` is the Newey-West
    (autocorrelation-corrected) standard error.
    """

    name: str
    value: float | None
    std: float | None
    unit: str
    method: str
    status: str = "identified"
    std_naive: float | None = None
    note: str = ""
    upper_limit: float | None = None


@dataclass(frozen=True)
class ChannelFit:
    """Fit metrics of one channel: on the training part and on the held-out part.

    For attitude channels ``output`` is the body rate simulated over windows of
    ``validation_window_s`` (rad/s) and ``accel`` the angular acceleration low-passed at
    ``selection_cutoff_hz`` (rad/s^2); for height and drag, ``output`` is the specific force (m/s^2).
    """

    channel: str
    method: str
    train: FitMetrics
    validation: FitMetrics | None
    train_accel: FitMetrics | None = None
    validation_accel: FitMetrics | None = None
    residual_rms: float | None = None
    hac_bandwidth: int | None = None
    n_train: int = 0
    n_validation: int = 0


@dataclass(frozen=True)
class IdentificationWarning:
    """Something the user must know about the estimate (code, message, channel or flight)."""

    code: str
    message: str
    channel: str | None = None
    flight: str | None = None


@dataclass
class IdentificationResult:
    """Everything an identification run produced.

    ``success`` is False when nothing at all could be identified (``message`` says why);
    the CLI then exits with NotIdentifiableError's code.
    """

    parameters: dict[str, ParameterEstimate]
    fits: dict[str, ChannelFit]
    segments: list[Segment]
    warnings: list[IdentificationWarning]
    correlation: dict[str, tuple[list[str], np.ndarray]] = field(default_factory=dict)
    trims: dict[str, list[float]] = field(default_factory=dict)
    success: bool = True
    message: str = ""
    method_settings: dict[str, object] = field(default_factory=dict)

    def value(self, name: str) -> float | None:
        """The value of parameter ``name`` (None if not identified or absent)."""
        p = self.parameters.get(name)
        return None if p is None else p.value

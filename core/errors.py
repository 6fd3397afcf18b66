"""The project's exceptions: one base, each subclass also derives from the matching built-in.

Each class carries the exit code the command line uses for it, so the CLI maps an error to a
distinct exit status without knowing where it came from.

=====  ============================  ==================================================
code   class                          meaning
=====  ============================  ==================================================
1      (any other exception)          a bug in the toolkit: traceback with ``--debug``
2      ``LogUnusableError``           not an MCAP/ULog file, empty, nothing decodable
3      ``ProfileError``               a required topic or field is missing or malformed
4      ``ConfigError``                a bad argument, config file or parameter file
5      ``DataQualityError``           strict mode: a finding of severity error
6      ``NotIdentifiableError``       the data cannot support the requested estimate
7      ``UnsupportedVehicleError``    not a multicopter (VTOL, fixed wing): ``--force``
8      ``EstimationUnhealthyError``   ``ekf-replay --strict``: the EKF run is not ``ok``
64     (argparse usage)               the command line itself is malformed
=====  ============================  ==================================================
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "DataQualityError",
    "EstimationUnhealthyError",
    "LogError",
    "LogUnusableError",
    "MissingFieldError",
    "MissingTopicError",
    "NotIdentifiableError",
    "ProfileError",
    "TaqsError",
    "UnsupportedVehicleError",
]


class TaqsError(Exception):
    """Base of every error the toolkit raises on purpose."""

    exit_code: int = 1


class LogError(TaqsError, ValueError):
    """A flight log cannot be read as asked. ``path`` names the file."""

    exit_code = 2

    def __init__(self, message: str, *, path: str | None = None, topic: str | None = None,
                 field: str | None = None) -> None:
        self.path = path
        self.topic = topic
        self.field = field
        parts = [p for p in (path, topic) if p]
        prefix = ": ".join(parts)
        super().__init__(f"{prefix}: {message}" if prefix else message)
        self.reason = message


class LogUnusableError(LogError):
    """The file is not a usable log: empty, not MCAP/ULog, or nothing in it decodes."""

    exit_code = 2


class ProfileError(LogError):
    """The log breaks the TAQS profile where a command needs it (topic, field, type)."""

    exit_code = 3


class MissingTopicError(ProfileError, KeyError):
    """A topic a command needs is not in the log."""

    exit_code = 3

    def __str__(self) -> str:  # KeyError would quote the message
        return Exception.__str__(self)


class MissingFieldError(ProfileError):
    """A schema lacks a field that is needed."""

    exit_code = 3


class UnsupportedVehicleError(LogError):
    """The log is of a vehicle the toolkit does not model (fixed wing, VTOL, rover)."""

    exit_code = 7


class ConfigError(TaqsError, ValueError):
    """A bad argument value, configuration file or parameter file."""

    exit_code = 4


class DataQualityError(LogError):
    """Strict reading: a data-quality finding of severity ``error``."""

    exit_code = 5


class NotIdentifiableError(TaqsError, ValueError):
    """The data cannot support the estimate asked for (no excitation, collinear inputs)."""

    exit_code = 6


class EstimationUnhealthyError(TaqsError, RuntimeError):
    """Strict EKF replay: the run's health verdict is ``degraded`` or ``diverged``."""

    exit_code = 8

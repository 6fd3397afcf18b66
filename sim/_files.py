"""A simulated flight on disk: the log and its truth beside it (``taqs simulate``, the samples)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from taqs.progress import ProgressCallback

__all__ = ["truth_path", "write_simulation"]


def truth_path(log_path: str | os.PathLike[str]) -> Path:
    """Where the truth of ``log_path`` goes: its stem + ``.truth.json`` in the same folder."""
    p = Path(log_path)
    return p.with_name(p.stem + ".truth.json")


def write_simulation(result: Any, path: str | os.PathLike[str], encoding: str = "ros2",
                     progress: ProgressCallback | None = None, *,
                     imu_rate_hz: float | None = None) -> Path:
    """Write a :class:`sim.SimResult`'s flight to ``path`` and its truth beside it (atomic).

    ``imu_rate_hz`` above the simulated IMU rate writes the IMU resampled to that rate, in
    parts of bounded memory (:func:`sim._long.write_long_simulation`: for scale tests).

    Returns the path of the truth file. If the truth cannot be written, the log just written
    is removed again: a log is never left without its truth.
    """
    from taqs.flightlog import write_flight, write_text_atomic

    tp = truth_path(path)
    text = json.dumps(result.truth_dict(), indent=2, sort_keys=True) + "\n"
    if imu_rate_hz is not None and imu_rate_hz != result.sensors.imu_rate_hz:
        from taqs.sim._long import write_long_simulation

        write_long_simulation(result, path, imu_rate_hz, encoding, progress)
    else:
        write_flight(result.flight, path, encoding=encoding, progress=progress)
    try:
        write_text_atomic(tp, text)
    except BaseException:
        Path(path).unlink(missing_ok=True)
        raise
    return tp

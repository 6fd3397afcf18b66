"""A demo fleet made from sample logs: cropped, relabelled copies on several vehicles and days.

For trying ``taqs batch`` without a fleet of one's own, and for the fleet tests and benchmark:
each copy keeps the source's data (cropped to ``duration_s``), gets its own ``vehicle_id`` in
``taqs.vehicle`` and its own t0 (one day after the previous flight of the vehicle), so the logs
differ in content, and lands in a folder per vehicle. Nothing here changes the data itself:
identification of two copies of one flight gives the same parameters.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Sequence
from pathlib import Path

from taqs.flightlog import Flight
from taqs.errors import ConfigError

__all__ = ["crop_flight", "make_demo_fleet"]

_DAY_NS = 86_400 * 10**9


def crop_flight(flight: Flight, duration_s: float) -> Flight:
    """A copy of ``flight`` cut to its first ``duration_s`` seconds (``flightlog.crop_flight``)."""
    from taqs.flightlog import crop_flight as crop

    if not duration_s > 0:
        raise ConfigError(f"duration_s must be > 0, not {duration_s!r}")
    return crop(flight, None, float(duration_s))


def make_demo_fleet(sources: Sequence[str | os.PathLike[str]], out_dir: str | os.PathLike[str],
                    *, vehicles: int = 2, flights_per_vehicle: int = 2,
                    duration_s: float | None = 20.0) -> list[Path]:
    """Write ``vehicles * flights_per_vehicle`` logs into ``out_dir/<vehicle>/``.

    Parameters
    ----------
    sources : sequence of path-like
        MCAP logs of the profile, used in turn.
    out_dir : path-like
        Created; the logs are ``<out_dir>/veh<i>/flight<j>.mcap``.
    vehicles, flights_per_vehicle : int
        How many of each (>= 1).
    duration_s : float or None
        Crop each copy to this length (s); None keeps the whole flight.

    Returns
    -------
    list of Path
        The written logs.
    """
    from taqs.flightlog import read_flight, write_flight

    if vehicles < 1 or flights_per_vehicle < 1:
        raise ConfigError("vehicles and flights_per_vehicle must be at least 1")
    if not sources:
        raise ConfigError("make_demo_fleet needs at least one source log")
    flights = [read_flight(s) for s in sources]
    out = Path(out_dir)
    written: list[Path] = []
    k = 0
    for v in range(vehicles):
        folder = out / f"veh{v + 1}"
        folder.mkdir(parents=True, exist_ok=True)
        for j in range(flights_per_vehicle):
            src = flights[k % len(flights)]
            k += 1
            f = crop_flight(src, duration_s) if duration_s is not None else copy.copy(src)
            f.metadata = {key: dict(val) for key, val in f.metadata.items()}
            f.metadata.setdefault("taqs.vehicle", {})["vehicle_id"] = f"demo-{v + 1:02d}"
            f.t0_ns = int(f.t0_ns) + j * _DAY_NS
            path = folder / f"flight{j + 1}.mcap"
            write_flight(f, path, encoding=src.encoding or "ros2")
            written.append(path)
    return written

"""A synthetic flight of a given case and seed (the simulator, ``sim.simulate``)."""

from __future__ import annotations

from typing import Any

__all__ = ["synthetic_flight"]


def synthetic_flight(case: str, seed: int, *, duration_s: float | None = None,
                     controller: str = "robust", **kwargs: Any) -> Any:
    """Fly ``case`` in the simulator with ``seed``: same arguments, same flight.

    Parameters
    ----------
    case : {"hover", "square", "takeoff_landing", "excitation"}
    seed : int
        Seeds the flight's one random generator.
    duration_s : float, optional
        Shorten the flight (tests: 10 to 35 s keep a test quick; the excitation starts at 14 s).
    controller : {"robust", "pd"}
    **kwargs
        Passed to ``sim.simulate`` (``vehicle=``, ``sensors=``, ``wind=``, ``gains=``).

    Returns
    -------
    sim.SimResult
        ``.flight`` (a ``flightlog.Flight``), ``.truth`` (``sim.VehicleParams``; the true
        parameters by PARAMS.json name: ``.truth.identifiable()``).
    """
    from taqs.sim import simulate

    return simulate(case, seed, controller=controller, duration_s=duration_s, **kwargs)

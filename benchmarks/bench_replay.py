"""Replay speed: the controller flown on the identified model, in multiples of real time.

Measured in the same run, on the bundled take-off and landing flight (92 s):

- the closed-loop replay (the controller's Python step at 100 Hz, the simulator's compiled
  plant at 1 kHz RK4), as replayed seconds per wall second, against the same replay with the
  plain-numpy reference plant (``sim.dynamics``) as the baseline (on a shorter window: it is
  two orders of magnitude slower);
- the open-loop model check (1 s windows over the whole flight);
- the closed-loop replay with the recorded equivalent disturbance (its estimation included);
- the full what-if sweep (PD, PD + compensator, each b_i +/- rho, pole placement: 9 replays,
  with the disturbance).

Target (issue 6): replay at least 100x real time. ``--quick`` shortens the baseline window.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from benchmarks.table import Row, print_table

SAMPLE = Path(__file__).resolve().parent.parent / "data" / "samples" / "takeoff_landing.mcap"


def _setup():
    from taqs.flightlog import read_flight
    from taqs.replay import References, Trajectory, identified_model
    from taqs.replay._suite import nominal_vehicle, resolve_gains

    flight = read_flight(SAMPLE)
    rec = Trajectory.from_flight(flight, "/state_estimate")
    refs = References.from_flight(flight)
    md = flight.metadata
    model = identified_model(None, md)
    gains, _ = resolve_gains(md)
    return flight, rec, refs, model, gains, nominal_vehicle(md)


def _closed_loop(rec, refs, model, gains, vehicle, t_end_s=None, numpy_plant=False) -> float:
    from taqs.controller import RobustController
    from taqs.replay import ReplayConfig, replay_closed_loop
    import taqs.sim as plant     # the replay looks the plant up here on each replay

    original = plant.compiled_advance
    if numpy_plant:
        from taqs.sim._dynamics import numpy_advance

        plant.compiled_advance = numpy_advance(model.vehicle)
    try:
        ctrl = RobustController(gains, vehicle)
        res = replay_closed_loop(rec, refs, model, ctrl, config=ReplayConfig(t_end_s=t_end_s))
    finally:
        plant.compiled_advance = original
    return res.realtime_factor


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    flight, rec, refs, model, gains, vehicle = _setup()
    duration = float(min(rec.t_s[-1], refs.t_s[-1]) - max(rec.t_s[0], refs.t_s[0]))
    _closed_loop(rec, refs, model, gains, vehicle, t_end_s=2.0)        # compile / load caches
    runs = [_closed_loop(rec, refs, model, gains, vehicle) for _ in range(1 if quick else 3)]
    fast = float(np.median(runs))
    base_window = 2.0 if quick else 6.0
    slow = _closed_loop(rec, refs, model, gains, vehicle, t_end_s=base_window, numpy_plant=True)

    from taqs.controller import RobustController
    from taqs.replay import replay_open_loop, run_what_if

    ctl = flight.topics["/control"]
    t0 = time.perf_counter()
    ol = replay_open_loop(rec, ctl.index.to_numpy(float),
                          ctl[[f"thrust{i}_n" for i in range(1, 5)]].to_numpy(float),
                          ctl["armed"].to_numpy(bool), model)
    t_ol = time.perf_counter() - t0

    def make(g, use_sc):
        return RobustController(g, vehicle, use_compensator=use_sc)

    from taqs.replay import ReplayConfig, equivalent_disturbance, replay_closed_loop

    t0 = time.perf_counter()
    dist = equivalent_disturbance(rec, ctl.index.to_numpy(float),
                                  ctl[[f"thrust{i}_n" for i in range(1, 5)]].to_numpy(float),
                                  ctl["armed"].to_numpy(bool), model)
    t_dist = time.perf_counter() - t0
    res = replay_closed_loop(rec, refs, model, make(gains, True), config=ReplayConfig(),
                             disturbance=dist)
    t_windy = t_dist + res.elapsed_s

    t0 = time.perf_counter()
    cases = run_what_if(rec, refs, None, flight.metadata, make, gains, kind="full",
                        disturbance=dist)
    t_wi = time.perf_counter() - t0
    rows = [
        Row(f"closed-loop replay, {duration:.0f} s flight", fast, "x real time",
            "numpy reference plant", slow, True, ">= 100x real time"),
        Row("closed-loop replay, wall time", duration / fast, "s", "flight duration", duration,
            False, ""),
        Row("closed-loop replay with the recorded disturbance (estimated and injected)",
            duration / t_windy, "x real time", "still-air replay", fast, True,
            ">= 100x real time"),
        Row(f"open-loop model check ({ol.n_windows} windows of 1 s)", duration / t_ol,
            "x real time", "closed-loop replay", fast, True, ""),
        Row(f"what-if sweep ({len(cases)} replays)", t_wi, "s", "one closed-loop replay",
            duration / fast, False, ""),
    ]
    print_table("replay (issue 6)", rows)

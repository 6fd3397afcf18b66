"""The report's Monte Carlo replays: flown as one batch against each realisation flown alone.

On the bundled take-off and landing flight (92 s), the Monte Carlo that ``taqs report`` runs
(the cases and realisations of ``replay_on(..., monte_carlo=True)``, captured once) is timed:

- batched (this checkout's default: every realisation in one ``replay_closed_loop_batch``,
  the controller stepped for all at once, in process);
- baseline, measured in the same run: each realisation flown alone by the reference path
  (``_one``: ``replay_closed_loop`` with a ``RobustController``) in 2 forked workers, which is
  what the Monte Carlo did before issue 15 (main 474ebb9);
- the same alone, in process (1 worker).

CPU seconds include the forked workers (the machine is shared: CPU is the measure; wall is
printed too). The last row is the largest relative difference of any realisation's figure
between the batched and the reference runs (same seeds): it must be 0 or rounding.
``--quick``: one repeat (default 3, the median).
"""

from __future__ import annotations

import dataclasses
import resource
import time
from pathlib import Path

import numpy as np

from benchmarks.table import Row, print_table

SAMPLE = Path(__file__).resolve().parent.parent / "data" / "samples" / "takeoff_landing.mcap"


def _cpu_s() -> float:
    a = resource.getrusage(resource.RUSAGE_SELF)
    b = resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def _capture() -> tuple[tuple, dict]:
    """The arguments the report passes to ``run_monte_carlo`` for the bundled flight."""
    import taqs.replay._suite as suite
    from taqs.flightlog import read_flight
    from taqs.report import LogInfo, prepare_inputs

    got: dict = {}
    original = suite.run_monte_carlo

    def spy(*a, **k):
        got["a"], got["k"] = a, k
        return original(*a, **k)
    suite.run_monte_carlo = spy
    try:
        prepare_inputs(read_flight(SAMPLE), log=LogInfo(path=str(SAMPLE)), what_if="basic")
    finally:
        suite.run_monte_carlo = original
    return got["a"], got["k"]


def _serial(tasks):
    import taqs.replay._montecarlo as mcm

    return [mcm._one(a) for a in tasks]


def _run(args: tuple, kw: dict, workers: int, alone: bool) -> tuple[float, float, list]:
    import taqs.replay._montecarlo as mcm
    from taqs.replay import MonteCarloConfig

    kw = dict(kw, mc=dataclasses.replace(kw.get("mc") or MonteCarloConfig(), workers=workers))
    batch = mcm._batch
    if alone:
        mcm._batch = _serial
    try:
        c0, w0 = _cpu_s(), time.perf_counter()
        out = mcm.run_monte_carlo(*args, **kw)
        return _cpu_s() - c0, time.perf_counter() - w0, out
    finally:
        mcm._batch = batch


def _values(out: list) -> np.ndarray:
    return np.array([v for case in out for iv in case.intervals.values() for v in iv.values],
                    float)


def main(argv: list[str]) -> None:
    repeats = 1 if "--quick" in argv else 3
    args, kw = _capture()
    n = sum(c.n for c in _run(args, kw, 1, False)[2])            # warm-up
    runs = {name: sorted((_run(args, kw, w, alone) for _ in range(repeats)),
                         key=lambda r: r[0])[repeats // 2]
            for name, w, alone in (("batched", 1, False), ("alone2", 2, True),
                                   ("alone1", 1, True))}
    b, a2, a1 = runs["batched"], runs["alone2"], runs["alone1"]
    vb, va = _values(b[2]), _values(a2[2])
    diff = float(np.max(np.abs(vb - va) / np.maximum(np.abs(va), 1e-300))) if va.size else 0.0
    base = "each realisation alone, 2 workers (main)"
    rows = [Row(f"Monte Carlo, {n} realisations, batched, CPU", b[0], "s CPU", base, a2[0],
                False, ""),
            Row("Monte Carlo, batched, wall", b[1], "s", base, a2[1], False, ""),
            Row("Monte Carlo, each realisation alone in process, CPU", a1[0], "s CPU", base,
                a2[0], False, ""),
            Row("largest relative difference of a realisation's figure, batched vs alone",
                diff, "", "", None, False, "0 (rounding at most)")]
    print_table("Monte Carlo replays of the report (issue 15; CPU is the measure)", rows)


if __name__ == "__main__":
    import sys
    main(sys.argv[1:])

"""Report speed: ``taqs report`` on a flight of about 100 s, stage by stage.

Runs what the command runs (read, EKF with smoother, identification, replay with the basic
what-if, rendering, atomic writes) on the bundled take-off and landing flight (92 s), after one
warm-up run (numba kernels compile or load from their cache once per process: that is not the
report's time). The baseline measured in the same run is the flight's own duration: the ratio
is how many times faster than real time the whole report is. A second row times the report
with the full what-if sweep (9 replays).

Target (issue 6): a 100 s flight's whole report in at most 10 s.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from benchmarks.table import Row, print_table

SAMPLE = Path(__file__).resolve().parent.parent / "data" / "samples" / "takeoff_landing.mcap"


def _report(out_dir: Path, what_if: str) -> tuple[float, dict[str, float], float]:
    from taqs.flightlog import read_flight
    from taqs.report import LogInfo, build_report, prepare_inputs, write_report

    t0 = time.perf_counter()
    flight = read_flight(SAMPLE)
    t_read = time.perf_counter() - t0
    inp = prepare_inputs(flight, log=LogInfo(path=str(SAMPLE)), what_if=what_if)
    t1 = time.perf_counter()
    rep = build_report(inp)
    t_build = time.perf_counter() - t1
    t2 = time.perf_counter()
    write_report(rep, out_dir / "report.html", out_dir / "summary.json")
    t_write = time.perf_counter() - t2
    stages = {"read": t_read, **inp.timings_s, "render": t_build, "write": t_write}
    return time.perf_counter() - t0, stages, float(rep.summary["flight"]["duration_s"])


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        _report(out, "basic")                                   # warm-up (numba caches)
        runs = [_report(out, "basic") for _ in range(1 if quick else 3)]
        total, stages, duration = sorted(runs, key=lambda r: r[0])[len(runs) // 2]
        full, _, _ = _report(out, "full")
    per100 = total * 100.0 / duration
    rows = [Row(f"whole report, {duration:.0f} s flight", total, "s", "flight duration",
                duration, False, "<= 10 s for 100 s"),
            Row("whole report scaled to 100 s of flight", per100, "s", "", None, False,
                "<= 10 s"),
            Row("whole report with the full what-if sweep", full, "s", "flight duration",
                duration, False, "")]
    rows += [Row(f"  stage: {name}", t, "s", "whole report", total, False, "")
             for name, t in stages.items()]
    print_table("report (issue 6)", rows)

"""Report speed: ``taqs report`` on a flight of about 100 s, stage by stage.

Runs what the command runs (read, EKF with smoother, identification, replay with the basic
what-if, rendering, atomic writes) on the bundled take-off and landing flight (92 s), after one
warm-up run (numba kernels compile or load from their cache once per process: that is not the
report's time). The baseline measured in the same run is the flight's own duration: the ratio
is how many times faster than real time the whole report is. A second row times the report
with the full what-if sweep (9 replays).

Target (issue 6): a 100 s flight's whole report in at most 10 s; issue 15: at most 4 s warm.

Issue 15 rows: CPU times (this process and the Monte Carlo workers it forks; the machine is
shared), the cost of the replay's Monte Carlo (the replay stage against ``replay_on(...,
monte_carlo=False)``), and the rendering (``build_report``) against the baseline renderer of
another installed version of the toolkit (``--base-venv=DIR``, e.g. the ``venv-base`` that
``bench_cold --keep=DIR`` leaves), measured on the same inputs in the same run.
"""

from __future__ import annotations

import pickle
import resource
import subprocess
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


def _cpu_s() -> float:
    """CPU seconds of this process and its reaped children (the Monte Carlo workers)."""
    a = resource.getrusage(resource.RUSAGE_SELF)
    b = resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


_RENDER = """
import pickle, sys, time
inp = pickle.load(open(sys.argv[1], "rb"))
from taqs.report import build_report
build_report(inp)
ts = []
for _ in range(3):
    c = time.process_time(); build_report(inp); ts.append(time.process_time() - c)
print(sorted(ts)[1])
"""


def _render_cpu(python: str, inputs: Path) -> float:
    """Median CPU seconds of ``build_report`` on the pickled inputs, in the given interpreter."""
    out = subprocess.run([python, "-c", _RENDER, str(inputs)], check=True,
                         capture_output=True, text=True).stdout
    return float(out.strip().splitlines()[-1])


def _issue15_rows(out: Path, base_venv: str | None) -> list[Row]:
    """CPU of the warm report, the Monte Carlo share and the render against a baseline."""
    import sys

    from taqs.flightlog import read_flight
    from taqs.pipeline import replay_on
    from taqs.report import LogInfo, prepare_inputs

    c0 = _cpu_s()
    _report(out, "basic")
    cpu_total = _cpu_s() - c0
    flight = read_flight(SAMPLE)
    inp = prepare_inputs(flight, log=LogInfo(path=str(SAMPLE)), what_if="basic",
                         replay=False)
    c0 = _cpu_s()
    inp_full = prepare_inputs(flight, log=LogInfo(path=str(SAMPLE)), what_if="basic")
    cpu_with_replay = _cpu_s() - c0
    assert inp.trajectory is not None
    c0 = _cpu_s()
    replay_on(flight, inp_full.params, inp.trajectory, what_if="basic", monte_carlo=False)
    cpu_replay_plain = _cpu_s() - c0
    c0 = _cpu_s()
    prepare_inputs(flight, log=LogInfo(path=str(SAMPLE)), what_if="basic", replay=False)
    cpu_no_replay = _cpu_s() - c0
    cpu_mc = max(0.0, cpu_with_replay - cpu_no_replay - cpu_replay_plain)
    pkl = out / "inputs.pkl"
    pkl.write_bytes(pickle.dumps(inp_full))
    head = _render_cpu(sys.executable, pkl)
    base = _render_cpu(str(Path(base_venv) / "bin" / "python"), pkl) if base_venv else None
    return [Row("whole warm report, CPU (with Monte Carlo workers)", cpu_total, "s CPU", "",
                None, False, "<= 4 s per 100 s"),
            Row("  replay's Monte Carlo (h13: N unchanged)", cpu_mc, "s CPU", "whole report",
                cpu_total, False),
            Row("  replay without Monte Carlo", cpu_replay_plain, "s CPU", "whole report",
                cpu_total, False),
            Row("  whole report less the Monte Carlo", cpu_total - cpu_mc, "s CPU", "", None,
                False, "<= 4 s per 100 s"),
            Row("  render (build_report), this checkout", head, "s CPU",
                "baseline renderer (--base-venv)" if base is not None else "", base, False)]


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    base_venv = next((a.split("=", 1)[1] for a in argv if a.startswith("--base-venv=")), None)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        _report(out, "basic")                                   # warm-up (numba caches)
        runs = [_report(out, "basic") for _ in range(1 if quick else 3)]
        total, stages, duration = sorted(runs, key=lambda r: r[0])[len(runs) // 2]
        full, _, _ = _report(out, "full")
        cpu_rows = _issue15_rows(out, base_venv)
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
    print_table(f"warm report CPU, {duration:.0f} s flight (issue 15; nice it, the machine is "
                "shared)", cpu_rows)

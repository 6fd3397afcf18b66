"""Long 1 kHz logs end to end: peak RSS and CPU time of ``taqs ekf-replay`` and ``taqs report``.

Makes its inputs with ``taqs simulate hover --duration D --imu-rate 1000`` (an hour's hover
with the IMU written at 1 kHz, in bounded memory: docs/estimation.md) for two durations,
then runs each command as a child process and reads its peak RSS and CPU time from
``getrusage(RUSAGE_CHILDREN)`` of a fresh intermediate process (``ru_maxrss`` is a maximum
over the children waited for: one command per intermediate). CPU time, not wall: the machine
is shared.

Memory is flat in duration when the peak grows by no more than the outputs: the table shows
the peak per IMU sample of each run, the slope between the two (bytes per extra IMU sample),
and against them, measured in the same run, the size of the trajectories the replay
produces if stored as float64 (592 B per IMU sample: two trajectories of 16 states, 15
sigmas, Euler angles and body rates) -- what the hour would cost in outputs alone before.

``python -m benchmarks long [--quick] [--hour]``: 10 and 20 minutes (``--quick``: 2 and 4;
``--hour``: also the hour, once, against the 2 GB and 3 minute targets).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks.table import Row, print_table

_CHILD = r"""
import json, resource, subprocess, sys
r = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
u = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"rc": r.returncode, "maxrss_kb": u.ru_maxrss,
                  "cpu_s": u.ru_utime + u.ru_stime, "err": r.stderr[-2000:]}))
"""

#: bytes per IMU sample of the replay's two trajectories stored as float64 (before)
FLOAT64_OUTPUTS_B = 2 * (16 + 15 + 3 + 3) * 8


def _measure(cmd: list[str]) -> dict:
    """Peak RSS (bytes) and CPU seconds of ``cmd`` run as a child (niced by the caller)."""
    res = subprocess.run([sys.executable, "-c", _CHILD, *cmd], capture_output=True, text=True,
                         check=True)
    m = json.loads(res.stdout.strip().splitlines()[-1])
    if m["rc"] != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({m['rc']}): {m['err']}")
    return {"peak_b": m["maxrss_kb"] * 1024.0, "cpu_s": m["cpu_s"]}


def _taqs() -> str:
    return str(Path(sys.executable).with_name("taqs"))


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    durations = [120.0, 240.0] if quick else [600.0, 1200.0]
    if "--hour" in argv:
        durations.append(3600.0)
    rows: list[Row] = []
    runs: dict[float, dict[str, dict]] = {}
    samples = {d: int(round(d * 1000)) + 1 for d in durations}  # IMU samples
    with tempfile.TemporaryDirectory() as tmp:
        for d in durations:
            log = Path(tmp) / f"hover_{d:.0f}s_1khz.mcap"
            sim = _measure([_taqs(), "simulate", "hover", "--duration", f"{d:g}",
                            "--imu-rate", "1000", "--out", str(log)])
            est = _measure([_taqs(), "ekf-replay", str(log), "--out",
                            str(Path(tmp) / f"est_{d:.0f}.mcap")])
            rep = _measure([_taqs(), "report", str(log), "--out",
                            str(Path(tmp) / f"report_{d:.0f}.html")])
            runs[d] = {"simulate": sim, "ekf-replay": est, "report": rep}
            log.unlink()
    d0, d1 = durations[0], durations[1]
    for what in ("simulate", "ekf-replay", "report"):
        for d in durations:
            n = samples[d]
            m = runs[d][what]
            target = ""
            if d == 3600.0 and what == "ekf-replay":
                target = "< 2 GB"
            rows.append(Row(f"{what}, {d / 60:.0f} min at 1 kHz: peak RSS", m["peak_b"] / 1e9,
                            "GB", "float64 trajectories alone", n * FLOAT64_OUTPUTS_B / 1e9,
                            False, target))
            rows.append(Row(f"{what}, {d / 60:.0f} min at 1 kHz: CPU time", m["cpu_s"], "s",
                            higher_is_better=False,
                            target="< 180 s" if d == 3600.0 and what == "report" else ""))
        n0, n1 = samples[d0], samples[d1]
        slope = (runs[d1][what]["peak_b"] - runs[d0][what]["peak_b"]) / (n1 - n0)
        rows.append(Row(f"{what}: peak RSS slope, {d0 / 60:.0f} -> {d1 / 60:.0f} min",
                        slope, "B/sample", "float64 trajectories alone", FLOAT64_OUTPUTS_B,
                        False))
    print_table("long 1 kHz logs (taqs simulate hover --imu-rate 1000; peak RSS of the child, "
                "CPU time; nice -n 10 advised)", rows)


if __name__ == "__main__":
    main(sys.argv[1:])

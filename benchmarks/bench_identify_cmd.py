"""The whole ``identify-params`` command on a 10-minute flight: wall and CPU, stage by stage.

The flight: ``--log=PATH``, else ``taqs simulate excitation --duration 600`` into a temporary
folder (about a minute of simulation, not timed). The command runs once to fill the numba cache,
then is timed (wall and CPU of the subprocess, ``nice 10``). The stages are then timed in this
process (CPU): imports, read, EKF with the RTS smoother, channel data, identification. The
baseline measured in the same run is the identification alone (``sysid.identify`` through
``pipeline.identify_flights``): the ratio says how much of the command is not identification.

Target (issue 15): the whole command at most 2 s wall, warm.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.table import Row, print_table


def _children_cpu_s() -> float:
    u = resource.getrusage(resource.RUSAGE_CHILDREN)
    return u.ru_utime + u.ru_stime


def _command(log: Path, out: Path) -> tuple[float, float]:
    exe = Path(sys.executable).parent / "identify-params"
    c0, t0 = _children_cpu_s(), time.perf_counter()
    subprocess.run(["nice", "-n", "10", str(exe), str(log), "--out", str(out), "--quiet"],
                   check=True)
    return time.perf_counter() - t0, _children_cpu_s() - c0


_STAGES = """
import sys, time
T = time.process_time
t0 = T()
from taqs.cli import main as m
m.build_parser("identify-params")
from taqs.pipeline import (LogRef, channel_data, choose_state_source, identify_flights,
                           read_input, run_estimation)
from taqs.sysid import IdentificationConfig, VehicleConstants
t1 = T()
f = read_input(sys.argv[1]); t2 = T()
est = run_estimation(f, smooth=True, keep_filtered=False, against_truth=False); t3 = T()
src = choose_state_source(f, "auto", estimation=est, ekf_ran=True)
d = channel_data(f, src, est, rate_source="gyro", name=sys.argv[1]); t4 = T()
v = VehicleConstants.from_metadata(f.metadata, arm_length_m=None, k_f_m=None)
identify_flights([d], [LogRef(sys.argv[1], "", src)], v, IdentificationConfig()); t5 = T()
print(t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)
"""


def main(argv: list[str]) -> None:
    log_arg = next((a.split("=", 1)[1] for a in argv if a.startswith("--log=")), None)
    with tempfile.TemporaryDirectory(prefix="bench-identify-") as tmp:
        log = Path(log_arg) if log_arg else Path(tmp) / "excitation600.mcap"
        if not log_arg:
            subprocess.run([str(Path(sys.executable).parent / "taqs"), "simulate", "excitation",
                            "--seed", "4", "--duration", "600", "--out", str(log)], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        out = Path(tmp) / "params.json"
        _command(log, out)                                   # numba cache filled
        wall, cpu = _command(log, out)
        stages = subprocess.run(["nice", "-n", "10", sys.executable, "-c", _STAGES, str(log)],
                                check=True, capture_output=True, text=True,
                                env=dict(os.environ)).stdout.split()
    imp, read, ekf, chan, ident = (float(x) for x in stages)
    rows = [Row("identify-params, whole command, wall", wall, "s", "identification alone (CPU)",
                ident, False, "<= 2 s wall"),
            Row("identify-params, whole command, CPU", cpu, "s", "identification alone (CPU)",
                ident, False),
            Row("  imports (CPU)", imp, "s", "whole command CPU", cpu, False),
            Row("  read (CPU)", read, "s", "whole command CPU", cpu, False),
            Row("  EKF and RTS smoother (CPU)", ekf, "s", "whole command CPU", cpu, False),
            Row("  channel data (CPU)", chan, "s", "whole command CPU", cpu, False),
            Row("  identification (CPU)", ident, "s", "whole command CPU", cpu, False)]
    print_table(f"identify-params on {log.name if log_arg else 'a 600 s excitation flight'} "
                "(nice 10; the machine is shared: CPU is the measure)", rows)

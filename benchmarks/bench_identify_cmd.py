"""The whole ``identify-params`` command on a 10-minute flight: wall and CPU, stage by stage.

The flight: ``--log=PATH``, else ``taqs simulate excitation --duration 600`` into a temporary
folder (about a minute of simulation, not timed). The command runs once to fill the numba cache,
then ``--repeat=N`` times (default 3, ``nice 10``): the median wall and CPU (user + system of the
subprocess) are shown.

Baseline, measured in the same run: ``--baseline-exe=PATH``, the ``identify-params`` of another
install (e.g. a venv of the commit before this work), run alternately with this one (so both see
the same load) on the same log; its params.json is compared byte for byte with this one's. Without
it, the baseline is the identification alone (CPU), as before.

The stages are then timed in one run of the command in this process (``identify_params_main``
with the pipeline's stage functions wrapped): per stage the main thread's CPU (``thread_time``)
and the process's. The command loads scipy in a background thread while the EKF's compiled
passes run without the GIL, so on an idle 2-core machine its wall is about the main thread's CPU
(the "critical path" row); on a loaded machine the wall is whatever the other jobs leave.

Both installs run with bytecode allowed (``_env``): an editable install measured under
``PYTHONDONTWRITEBYTECODE`` paid a source compile of every module on every run.

Target (issue 15): the whole command at most 2 s wall, warm.
"""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.table import Row, print_table


def _children_cpu_s() -> float:
    u = resource.getrusage(resource.RUSAGE_CHILDREN)
    return u.ru_utime + u.ru_stime


def _env() -> dict[str, str]:
    """This environment, bytecode allowed: with ``PYTHONDONTWRITEBYTECODE`` set (as in this
    sandbox) an editable install never gets its ``.pyc`` files and compiles every module's
    source on every run (0.27 s of the command here), which a user's install (pip compiles
    at install) never does; the warm-up run now writes them, as a user's first run would."""
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def _command(exe: Path, log: Path, out: Path) -> tuple[float, float]:
    c0, t0 = _children_cpu_s(), time.perf_counter()
    subprocess.run(["nice", "-n", "10", str(exe), str(log), "--out", str(out), "--quiet"],
                   check=True, env=_env())
    return time.perf_counter() - t0, _children_cpu_s() - c0


_STAGES = """
import sys, time
TT, PT = time.thread_time, time.process_time
marks = [("start", 0.0, 0.0)]
def mark(name):
    marks.append((name, TT(), PT()))
import taqs.pipeline as pl
from taqs.cli.main import identify_params_main
mark("imports")
def wrap(name, label):
    fn = getattr(pl, name)
    def inner(*a, **k):
        out = fn(*a, **k)
        mark(label)
        return out
    setattr(pl, name, inner)
for name, label in (("read_input", "read"), ("run_estimation", "EKF and RTS smoother"),
                    ("channel_data", "channel data"), ("identify_flights", "identification")):
    wrap(name, label)
identify_params_main([sys.argv[1], "--out", sys.argv[2], "--quiet"])
mark("output")
for (_, t0, p0), (name, t1, p1) in zip(marks, marks[1:]):
    print(f"{name}|{t1 - t0}|{p1 - p0}")
"""


def _stages(log: Path, out: Path) -> list[tuple[str, float, float]]:
    """(stage, main-thread CPU s, process CPU s) of one in-process run of the command."""
    text = subprocess.run(["nice", "-n", "10", sys.executable, "-c", _STAGES, str(log),
                           str(out)], check=True, capture_output=True, text=True,
                          env=_env()).stdout
    rows = [line.split("|") for line in text.splitlines() if line.count("|") == 2]
    return [(n, float(a), float(b)) for n, a, b in rows]


def _timed(exes: list[Path], log: Path, outs: list[Path], repeat: int
           ) -> list[tuple[float, float]]:
    """Median (wall, CPU) of each executable, runs interleaved."""
    for exe, out in zip(exes, outs):
        _command(exe, log, out)                              # numba cache filled
    runs: list[list[tuple[float, float]]] = [[] for _ in exes]
    for _ in range(repeat):
        for i, (exe, out) in enumerate(zip(exes, outs)):
            runs[i].append(_command(exe, log, out))
    return [(statistics.median(w for w, _ in r), statistics.median(c for _, c in r))
            for r in runs]


def _opt(argv: list[str], name: str) -> str | None:
    return next((a.split("=", 1)[1] for a in argv if a.startswith(f"--{name}=")), None)


def main(argv: list[str]) -> None:
    log_arg, base_arg = _opt(argv, "log"), _opt(argv, "baseline-exe")
    repeat = int(_opt(argv, "repeat") or 3)
    exe = Path(sys.executable).parent / "identify-params"
    with tempfile.TemporaryDirectory(prefix="bench-identify-") as tmp:
        log = Path(log_arg) if log_arg else Path(tmp) / "excitation600.mcap"
        if not log_arg:
            subprocess.run([str(Path(sys.executable).parent / "taqs"), "simulate", "excitation",
                            "--seed", "4", "--duration", "600", "--out", str(log)], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        exes = [exe] + ([Path(base_arg)] if base_arg else [])
        outs = [Path(tmp) / f"params{i}.json" for i in range(len(exes))]
        timed = _timed(exes, log, outs, repeat)
        same = outs[0].read_bytes() == outs[1].read_bytes() if base_arg else None
        stages = _stages(log, Path(tmp) / "params_stages.json")
    (wall, cpu) = timed[0]
    main_cpu = sum(a for _, a, _ in stages)
    ident = next(b for n, _, b in stages if n == "identification")
    if base_arg:
        bw, bc = timed[1]
        rows = [Row("identify-params, whole command, wall", wall, "s", "baseline install, wall",
                    bw, False, "<= 2 s wall"),
                Row("identify-params, whole command, CPU", cpu, "s", "baseline install, CPU",
                    bc, False)]
    else:
        rows = [Row("identify-params, whole command, wall", wall, "s",
                    "identification alone (CPU)", ident, False, "<= 2 s wall"),
                Row("identify-params, whole command, CPU", cpu, "s",
                    "identification alone (CPU)", ident, False)]
    rows.append(Row("critical path: main thread's CPU (in process)", main_cpu, "s",
                    "whole command CPU", cpu, False, "~ wall on an idle 2-core machine"))
    rows += [Row(f"  {n} (main thread CPU; process {b:.2f} s)", a, "s", "whole command CPU",
                 cpu, False) for n, a, b in stages]
    note = "" if same is None else (f"; params.json {'identical to' if same else 'DIFFERS from'}"
                                    " the baseline's")
    print_table(f"identify-params on {log.name if log_arg else 'a 600 s excitation flight'} "
                f"(nice 10, median of {repeat}; the machine is shared: CPU is the measure{note})",
                rows)

"""EKF replay speed: IMU samples per second of the whole replay (filter and smoother).

Measured on a sample flight without its ``/ground_truth`` (so no NEES work is timed), against
the baseline of a straightforward filterpy loop (``backend="filterpy"``: filterpy's
``ExtendedKalmanFilter`` per step and a NumPy RTS pass) in the same run. Rates are per CPU
second of this single-threaded process (``time.process_time``: one core, insensitive to the
other jobs on a shared machine), best of a few repetitions. ``--quick`` shortens the baseline segment.

``--compile [--base=REF] [--repeat=N]``: the cold side instead. Each of the EKF's compiled kernels
(``estimation.ekf_kernels``: the measurement model, the forward pass with what it calls, the
backward pass with what it does not share with the forward pass), compiled in that order in a
fresh process with an empty numba cache and compiling ahead off: the compile CPU time (best of N
rounds, default 2; CPU, since the machine is shared) and the lines of LLVM IR numba generated for
it before optimisation (deterministic: the measure of the work that does not depend on the load).
The baseline is the same measure of git ref REF (default ``main``), from ``git archive`` into a
temporary folder laid out as the installed package, run alternately with this checkout.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

from benchmarks.table import Row, print_table

ROOT = Path(__file__).resolve().parent.parent
FLIGHT = ROOT / "data" / "samples" / "square.mcap"
FALLBACK = ROOT / "data" / "peer" / "takeoff_landing_json.mcap"


def _rate(fn, n: int, reps: int) -> float:
    """Samples per CPU second of this process (one core; the machine is shared, so wall
    time would measure the other jobs), best of ``reps``."""
    best = float("inf")
    for _ in range(reps):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return n / best


#: run in a fresh process: argv[1] a folder to put first on sys.path ("-": the installed taqs)
_COMPILE_CHILD = """
import json, sys, time
if sys.argv[1] != "-":
    sys.path.insert(0, sys.argv[1])
import numba
from numba.core import codegen
from taqs.estimation import ekf_kernels
lines = [0]
add = codegen.CPUCodeLibrary.add_ir_module
def counting(self, mod):
    lines[0] += str(mod).count("\\n")
    return add(self, mod)
codegen.CPUCodeLibrary.add_ir_module = counting
numba.njit(lambda a: a + 1.0)(1.0)  # numba's own first-compile set-up, not the kernels'
out = {}
for k in ekf_kernels():
    lines[0] = 0
    t0 = time.process_time()
    k.dispatcher.compile(k.signature)
    out[k.name] = (time.process_time() - t0, lines[0])
print(json.dumps(out))
"""


def _package_tree(ref: str, tmp: Path) -> Path:
    """``git archive REF`` unpacked in ``tmp`` and laid out as the installed package (the
    pyproject's ``package-dir`` as symbolic links): a folder to put on ``sys.path``."""
    src, pkg = tmp / "src", tmp / "pkg"
    src.mkdir()
    archive = subprocess.run(["git", "archive", ref], cwd=ROOT, check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
    dirs = tomllib.loads((src / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-dir"]
    top = pkg / "taqs"
    top.mkdir(parents=True)
    for f in (src / dirs["taqs"]).iterdir():
        (top / f.name).symlink_to(f)
    for name, folder in dirs.items():
        if name != "taqs":
            (top / name.split(".", 1)[1]).symlink_to(src / folder)
    return pkg


def _compile_once(root: str) -> dict[str, tuple[float, int]]:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, TAQS_COMPILE_AHEAD="0")
        out = subprocess.run(["nice", "-n", "10", sys.executable, "-c", _COMPILE_CHILD, root],
                             env=env, check=True, capture_output=True, text=True).stdout
    return {k: (v[0], v[1]) for k, v in json.loads(out.splitlines()[-1]).items()}


def compile_main(argv: list[str]) -> None:
    opts = dict(a[2:].split("=", 1) for a in argv if a.startswith("--") and "=" in a)
    ref, repeat = opts.get("base", "main"), int(opts.get("repeat", "2"))
    with tempfile.TemporaryDirectory() as tmp:
        base_root = str(_package_tree(ref, Path(tmp))) if ref != "none" else ""
        head: list[dict] = []
        base: list[dict] = []
        for _ in range(repeat):  # alternately: both see the same load
            head.append(_compile_once("-"))
            if base_root:
                base.append(_compile_once(base_root))

    def best(runs: list[dict], name: str) -> tuple[float, int] | tuple[None, None]:
        got = [r[name] for r in runs if name in r]
        return (min(g[0] for g in got), got[0][1]) if got else (None, None)

    rows = []
    names = list(head[0])
    for name in names + ["all"]:
        if name == "all":
            h = (sum(best(head, n)[0] or 0.0 for n in names),
                 sum(best(head, n)[1] or 0 for n in names))
            b = ((sum(best(base, n)[0] or 0.0 for n in names),
                  sum(best(base, n)[1] or 0 for n in names)) if base else (None, None))
        else:
            h, b = best(head, name), best(base, name)
        label = "the three kernels" if name == "all" else name
        rows.append(Row(f"compile {label}", h[0], "s CPU", f"{ref}" if base else "", b[0],
                        False, "<= half of main's, ideally <= 5 s" if name == "all" else ""))
        rows.append(Row(f"  LLVM IR before optimisation, {label}", h[1], "lines",
                        f"{ref}" if base else "", b[1], False, ""))
    print_table(f"EKF kernels' first compile (fresh process, empty numba cache, best of "
                f"{repeat}; baseline {ref} run alternately)", rows)


def main(argv: list[str]) -> None:
    if "--compile" in argv:
        compile_main(argv)
        return
    from taqs import estimation
    from taqs.estimation import EkfConfig, run_ekf
    from taqs.flightlog import read_flight

    try:  # one core, as the target says: no BLAS worker threads for either side
        from threadpoolctl import threadpool_limits
        limits = threadpool_limits(1)
    except ImportError:  # pragma: no cover - threadpoolctl comes with the scientific stack
        limits = None
    quick = "--quick" in argv
    path = FLIGHT if FLIGHT.exists() else FALLBACK
    flight = read_flight(path)
    topics = {k: v for k, v in flight.topics.items() if k != "/ground_truth"}
    n = len(topics["/imu"])
    seg_s = 10.0 if quick else 30.0
    seg = {k: v.loc[v.index < seg_s] for k, v in topics.items()}
    n_seg = len(seg["/imu"])
    default = EkfConfig()
    single = EkfConfig(noise_adaptation_iterations=0)
    run_ekf(seg, default)  # compile / load the numba cache outside the timing
    reps = 3 if quick else 5
    whole = _rate(lambda: run_ekf(topics, default, smooth=True), n, reps)
    fast1 = _rate(lambda: run_ekf(topics, single, smooth=True), n, reps)
    filt = _rate(lambda: run_ekf(topics, single, smooth=False), n, reps)
    base1 = _rate(lambda: run_ekf(seg, single, smooth=True, backend="filterpy"), n_seg, 1)
    base_f = _rate(lambda: run_ekf(seg, single, smooth=False, backend="filterpy"), n_seg, 1)
    passes = default.noise_adaptation_iterations + 1
    rows = [
        Row(f"whole replay, default ({passes} filter passes + RTS smoother)", whole,
            "IMU samples/s", "filterpy loop, 1 pass + RTS", base1, True,
            ">= 50,000/s and > 10x"),
        Row("1 filter pass + RTS smoother (same work as the baseline)", fast1,
            "IMU samples/s", "filterpy loop, 1 pass + RTS", base1, True, "> 10x"),
        Row("1 filter pass, no smoother", filt, "IMU samples/s", "filterpy loop, 1 pass",
            base_f, True, ""),
        Row("whole replay of a 10-minute 100 Hz flight", 60000 / whole, "s",
            "filterpy loop", 60000 / base1, False, "about 1 s"),
    ]
    if limits is not None:
        limits.restore_original_limits()
    print_table(f"EKF replay ({path.name}: {n} IMU samples; baseline on its first "
                f"{seg_s:g} s, {n_seg} samples; estimation {estimation.__name__})", rows)


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])

"""Cold start: the first ``taqs report`` of the bundled sample in a fresh venv, then the second.

For the code under test (this checkout's tracked files, as they are on disk) and for a baseline
git ref (``--base=REF``, default ``main``) measured in the same run, the benchmark copies the tree to
a temporary folder, creates a fresh venv there, installs it **non-editable** with ``pip install
.`` (the dependencies come from pip's cache; the install is not timed), and runs ``taqs report
data/samples/hover_robust.mcap --summary ...`` twice with ``NUMBA_CACHE_DIR`` unset, so numba
compiles on the first run and writes its cache beside the installed package (site-packages), and
the second run loads it. Each run's CPU time (the command and every process it forked: Monte
Carlo workers) and wall time are printed; on a shared machine the CPU time is the measure, the
wall time shows the load. It also checks that the two versions' ``summary.json`` claim numbers
agree where both have them.

Target (issue 15): cold first report at most 15 s (wall, on an otherwise idle 2-core machine:
the compile-ahead child of ``taqs.jit`` needs the second core).

The code under test runs with ``TAQS_COMPILE_AHEAD=1`` (compiling ahead whatever the load;
its default, ``auto``, skips it on a busy machine). ``--serial``: also a cold report of this
checkout with compiling ahead off (the cache deleted
again first): what :func:`taqs.jit.compile_ahead` saves; every summary.json value but the
run's times is checked equal between its cold, serial and warm runs, and the claims against
the baseline's.

``--base=REF``: the baseline (``--base=none``: only the code under test). ``--keep=DIR``: build
the venvs in DIR and keep them (a second benchmark can reuse them). ``--repeat=N``: N cold and N
warm reports of each version (numba's cache deleted before each cold one), the two versions
interleaved run by run so a change of the machine's load hits both alike; the table shows the
medians. ``--ahead=1|auto|0``: ``TAQS_COMPILE_AHEAD`` of the code under test's runs (default
1). Each run prints its wall and CPU time, the compile-ahead child's compile CPU
(``TAQS_COMPILE_AHEAD_LOG``), and the machine's 1-minute load average and idle cores (over
0.5 s, ``/proc/stat``) just before it: the CPU time is the measure on a loaded machine.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from benchmarks.table import Row, print_table

_ROOT = Path(__file__).resolve().parent.parent
_SAMPLE = "data/samples/hover_robust.mcap"


def _children_cpu_s() -> float:
    u = resource.getrusage(resource.RUSAGE_CHILDREN)
    return u.ru_utime + u.ru_stime


def _export(ref: str | None, dest: Path) -> Path:
    """The tree of ``ref`` (None: the working tree's tracked and new files) in ``dest``."""
    dest.mkdir(parents=True)
    if ref is None:
        files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=_ROOT,
                               check=True, capture_output=True, text=True).stdout.split("\n")
        for f in filter(None, files):
            src = _ROOT / f
            if src.is_file():
                (dest / f).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, dest / f)
    else:
        tar = dest.parent / f"{dest.name}.tar"
        subprocess.run(["git", "archive", "-o", str(tar), ref], cwd=_ROOT, check=True)
        with tarfile.open(tar) as t:
            t.extractall(dest, filter="data")
        tar.unlink()
    return dest


def _install(src: Path, venv: Path) -> Path:
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", str(src)], check=True,
                   stdout=subprocess.DEVNULL)
    shutil.rmtree(src / "build", ignore_errors=True)
    return venv / "bin" / "taqs"


def _clear_numba_cache(venv: Path) -> int:
    """Delete numba's cache of the installed package (a cold start again); returns the files."""
    files = [p for ext in ("nbi", "nbc") for p in venv.rglob(f"*.{ext}")]
    for p in files:
        p.unlink()
    return len(files)


def _idle_cores(probe_s: float = 0.5) -> float | None:
    """Idle cores of the machine over ``probe_s`` seconds (``/proc/stat``), None elsewhere."""
    def ticks() -> tuple[int, int] | None:
        try:
            with open("/proc/stat", "rb") as f:
                v = [int(x) for x in f.readline().split()[1:9]]
            return v[3] + v[4], sum(v)
        except (OSError, ValueError, IndexError):
            return None
    a = ticks()
    time.sleep(probe_s)
    b = ticks()
    if a is None or b is None or b[1] <= a[1]:
        return None
    return (b[0] - a[0]) / (b[1] - a[1]) * (os.cpu_count() or 1)


@dataclass
class Run:
    """One ``taqs report``: CPU (the command and every process it forked) and wall seconds,
    the compile-ahead child's compile CPU, the load before it, its summary.json."""

    cpu: float
    wall: float
    child_compile: float
    load1: float
    idle: float | None
    summary: dict

    def line(self, what: str) -> str:
        idle = "-" if self.idle is None else f"{self.idle:.2f}"
        return (f"{what}: {self.wall:.2f} s wall, {self.cpu:.2f} s CPU (child compiled "
                f"{self.child_compile:.2f} s CPU); before it: load {self.load1:.2f}, idle cores "
                f"{idle}")


def _time_report(taqs: Path, src: Path, out: Path, ahead: str = "1") -> Run:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("NUMBA_") and not k.startswith("TAQS_COMPILE_AHEAD")}
    env["TAQS_COMPILE_AHEAD"] = ahead          # default "1", not "auto": the load decides that
    log = out / "ahead.log"
    log.unlink(missing_ok=True)
    env["TAQS_COMPILE_AHEAD_LOG"] = str(log)
    load1, idle = os.getloadavg()[0], _idle_cores()
    c0, t0 = _children_cpu_s(), time.perf_counter()
    subprocess.run(["nice", "-n", "10", str(taqs), "report", str(src / _SAMPLE), "--out",
                    str(out / "r.html"), "--summary", str(out / "s.json"), "--quiet"],
                   check=True, env=env, cwd=out)
    wall, cpu = time.perf_counter() - t0, _children_cpu_s() - c0
    child = sum(float(line.split()[1]) for line in log.read_text().splitlines()) \
        if log.exists() else 0.0
    return Run(cpu, wall, child, load1, idle, json.loads((out / "s.json").read_text()))


def _claims(summary: dict) -> dict[str, float]:
    items = summary.get("claims", {}).get("items", [])
    return {c["id"]: c["measured"] for c in items if c.get("measured") is not None}


def _median(runs: list[Run]) -> tuple[float, float]:
    """Median CPU and wall seconds of ``runs``."""
    return statistics.median(r.cpu for r in runs), statistics.median(r.wall for r in runs)


def measure(versions: dict[str, str | None], root: Path, repeat: int = 1, serial: bool = False,
            ahead: str = "1") -> dict[str, dict[str, list[Run]]]:
    """Cold and warm reports of each version (label -> git ref, None: this checkout), ``repeat``
    times, interleaved; ``serial``: also cold ones of this checkout with compiling ahead off
    (``TAQS_COMPILE_AHEAD=0``): what compiling ahead saves."""
    envs = {}
    for label, ref in versions.items():
        src = _export(ref, root / f"src-{label}")
        envs[label] = (src, _install(src, root / f"venv-{label}"), root / f"venv-{label}")
    runs: dict[str, dict[str, list[Run]]] = {label: {} for label in versions}
    kinds = [("cold", True, None), ("warm", False, None)]
    if serial:
        kinds.append(("serial", True, "0"))
    for i in range(repeat):
        for kind, clear, mode in kinds:
            for label, (src, taqs, venv) in envs.items():
                if kind == "serial" and label != "head":
                    continue
                if clear:
                    _clear_numba_cache(venv)
                m = mode or (ahead if label == "head" else "1")
                r = _time_report(taqs, src, root, ahead=m)
                print(r.line(f"{label} {kind} #{i + 1} (TAQS_COMPILE_AHEAD={m})"), flush=True)
                runs[label].setdefault(kind, []).append(r)
    return runs


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="bench_cold")
    ap.add_argument("--base", default="main")
    ap.add_argument("--keep", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--ahead", default="1", choices=["1", "auto", "0"])
    ap.add_argument("--serial", action="store_true",
                    help="also time a cold report of this checkout with TAQS_COMPILE_AHEAD=0")
    args, _ = ap.parse_known_args(argv)
    root = args.keep or Path(tempfile.mkdtemp(prefix="bench-cold-"))
    root.mkdir(parents=True, exist_ok=True)
    versions: dict[str, str | None] = {"head": None}
    if args.base != "none":
        versions["base"] = args.base
    try:
        runs = measure(versions, root, args.repeat, args.serial,
                       "auto" if args.ahead == "auto" else args.ahead)
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)
    h, b = runs["head"], runs.get("base")
    rows = []
    for key, what in (("cold", "first report in a fresh venv (numba compiles)"),
                      ("warm", "second report (numba cache on disk)")):
        hm, bm = _median(h[key]), (_median(b[key]) if b else None)
        for i, unit in ((0, "CPU"), (1, "wall")):
            rows.append(Row(f"{what}, {unit}", hm[i], "s", f"base {args.base}" if b else "",
                            bm[i] if bm else None, False,
                            "<= 15 s" if key == "cold" and i == 1 else ""))
    if "serial" in h:
        hm, sm = _median(h["cold"]), _median(h["serial"])
        for i, unit in ((0, "CPU"), (1, "wall")):
            rows.append(Row(f"first report, compiling ahead (vs. off: TAQS_COMPILE_AHEAD=0), "
                            f"{unit}", hm[i], "s", "this checkout, ahead off", sm[i], False, ""))
    print_table(f"Cold start: taqs report {_SAMPLE} (CPU of the command and its children; "
                f"nice 10; medians of {args.repeat})", rows)
    for key in ("cold", "serial"):
        for r in h.get(key, []):
            _check_same(r.summary, h["warm"][0].summary, f"this checkout's {key} and warm runs")
    if b:
        _check_same(h["warm"][0].summary, b["warm"][0].summary, "both versions")


#: summary.json leaves that are times of the run (or the input's path: each version reads its
#: own copy of the sample), not results
_TIMING = ("elapsed_s", "realtime_factor", "stages_s", "/log/path")


def _leaves(d: object, path: str = "") -> dict[str, object]:
    if isinstance(d, dict):
        return {k: v for key, val in d.items() for k, v in _leaves(val, f"{path}/{key}").items()}
    if isinstance(d, list):
        return {k: v for i, val in enumerate(d) for k, v in _leaves(val, f"{path}/{i}").items()}
    return {path: d}


def _check_same(hs: dict, bs: dict, what: str, claims_only: bool = False) -> None:
    """Print how many claim numbers (``claims_only``; else every summary.json value but the
    run's times) agree to 1e-9 between two runs' summaries."""
    if claims_only:
        hc, bc = _claims(hs), _claims(bs)
    else:
        hc, bc = ({k: v for k, v in _leaves(s).items()
                   if not any(t in k for t in _TIMING)} for s in (hs, bs))
    common = sorted(set(hc) & set(bc))
    same = [k for k in common if hc[k] == bc[k] or (
        isinstance(hc[k], float) and isinstance(bc[k], float)
        and abs(hc[k] - bc[k]) <= 1e-9 * max(1.0, abs(bc[k])))]
    print(f"\n{'claims' if claims_only else 'summary.json values'} of {what}: {len(common)}, "
          f"equal (1e-9): {len(same)}" + ("" if len(same) == len(common) else
                                          f"; differ: {', '.join(k for k in common if k not in same)}"))

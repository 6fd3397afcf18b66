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
the venvs in DIR and keep them (a second benchmark can reuse them).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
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


def _time_report(taqs: Path, src: Path, out: Path, ahead: bool = True
                 ) -> tuple[float, float, dict]:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("NUMBA_") and not k.startswith("TAQS_COMPILE_AHEAD")}
    env["TAQS_COMPILE_AHEAD"] = "1" if ahead else "0"   # not "auto": the load decides that
    c0, t0 = _children_cpu_s(), time.perf_counter()
    subprocess.run(["nice", "-n", "10", str(taqs), "report", str(src / _SAMPLE), "--out",
                    str(out / "r.html"), "--summary", str(out / "s.json"), "--quiet"],
                   check=True, env=env, cwd=out)
    wall, cpu = time.perf_counter() - t0, _children_cpu_s() - c0
    return cpu, wall, json.loads((out / "s.json").read_text())


def _claims(summary: dict) -> dict[str, float]:
    items = summary.get("claims", {}).get("items", [])
    return {c["id"]: c["measured"] for c in items if c.get("measured") is not None}


def measure(label: str, ref: str | None, root: Path, serial: bool = False) -> dict:
    """Cold and warm report of ``ref``; ``serial``: also a cold one with compiling ahead off
    (``TAQS_COMPILE_AHEAD=0``, the cache deleted again first): what compiling ahead saves."""
    src = _export(ref, root / f"src-{label}")
    taqs = _install(src, root / f"venv-{label}")
    cold = _time_report(taqs, src, root)
    warm = _time_report(taqs, src, root)
    out = {"cold": cold, "warm": warm}
    if serial and _clear_numba_cache(root / f"venv-{label}"):
        out["serial"] = _time_report(taqs, src, root, ahead=False)
    return out


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="bench_cold")
    ap.add_argument("--base", default="main")
    ap.add_argument("--keep", type=Path, default=None)
    ap.add_argument("--serial", action="store_true",
                    help="also time a cold report of this checkout with TAQS_COMPILE_AHEAD=0")
    args, _ = ap.parse_known_args(argv)
    root = args.keep or Path(tempfile.mkdtemp(prefix="bench-cold-"))
    root.mkdir(parents=True, exist_ok=True)
    try:
        runs = {"head": measure("head", None, root, args.serial)}
        if args.base != "none":
            runs["base"] = measure("base", args.base, root)
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)
    h, b = runs["head"], runs.get("base")
    rows = []
    for key, what in (("cold", "first report in a fresh venv (numba compiles)"),
                      ("warm", "second report (numba cache on disk)")):
        for i, unit in ((0, "s CPU"), (1, "s wall")):
            rows.append(Row(f"{what}, {unit.split()[1]}", h[key][i], "s",
                            f"base {args.base}" if b else "", b[key][i] if b else None, False,
                            "<= 15 s" if key == "cold" and i == 1 else ""))
    if "serial" in h:
        for i, unit in ((0, "CPU"), (1, "wall")):
            rows.append(Row(f"first report, compiling ahead (vs. off: TAQS_COMPILE_AHEAD=0), "
                            f"{unit}", h["cold"][i], "s", "this checkout, ahead off",
                            h["serial"][i], False, ""))
    print_table(f"Cold start: taqs report {_SAMPLE} (CPU of the command and its children; "
                "nice 10)", rows)
    for key in ("cold", "serial"):
        if key in h:
            _check_same(h[key][2], h["warm"][2], f"this checkout's {key} and warm runs")
    if b:
        _check_same(h["warm"][2], b["warm"][2], "both versions", claims_only=True)


#: summary.json leaves that are times of the run, not results
_TIMING = ("elapsed_s", "realtime_factor", "stages_s")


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

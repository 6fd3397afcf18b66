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

Target (issue 15): cold first report at most 15 s.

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


def _time_report(taqs: Path, src: Path, out: Path) -> tuple[float, float, dict]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    c0, t0 = _children_cpu_s(), time.perf_counter()
    subprocess.run(["nice", "-n", "10", str(taqs), "report", str(src / _SAMPLE), "--out",
                    str(out / "r.html"), "--summary", str(out / "s.json"), "--quiet"],
                   check=True, env=env, cwd=out)
    wall, cpu = time.perf_counter() - t0, _children_cpu_s() - c0
    return cpu, wall, json.loads((out / "s.json").read_text())


def _claims(summary: dict) -> dict[str, float]:
    items = summary.get("claims", {}).get("items", [])
    return {c["id"]: c["measured"] for c in items if c.get("measured") is not None}


def measure(label: str, ref: str | None, root: Path) -> dict:
    src = _export(ref, root / f"src-{label}")
    taqs = _install(src, root / f"venv-{label}")
    cold = _time_report(taqs, src, root)
    warm = _time_report(taqs, src, root)
    return {"cold": cold, "warm": warm}


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="bench_cold")
    ap.add_argument("--base", default="main")
    ap.add_argument("--keep", type=Path, default=None)
    args, _ = ap.parse_known_args(argv)
    root = args.keep or Path(tempfile.mkdtemp(prefix="bench-cold-"))
    root.mkdir(parents=True, exist_ok=True)
    try:
        runs = {"head": measure("head", None, root)}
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
                            "<= 15 s" if key == "cold" and i == 0 else ""))
    print_table(f"Cold start: taqs report {_SAMPLE} (CPU of the command and its children; "
                "nice 10)", rows)
    if b:
        hc, bc = _claims(h["warm"][2]), _claims(b["warm"][2])
        common = sorted(set(hc) & set(bc))
        same = [k for k in common if abs(hc[k] - bc[k]) <= 1e-9 * max(1.0, abs(bc[k]))]
        print(f"\nclaims measured by both versions: {len(common)}, equal to 1e-9: {len(same)}"
              + ("" if len(same) == len(common) else
                 f"; differ: {', '.join(k for k in common if k not in same)}"))

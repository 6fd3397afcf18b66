"""Fleet with per-log reports: this checkout against a baseline git ref, in the same run.

Both versions are installed non-editable into fresh venvs (``bench_cold``'s helpers; reused from
``--keep=DIR`` when a previous ``bench_cold --keep=DIR`` built them) and run ``taqs batch`` with
the per-log HTML reports (the default) on the same demo fleet (``fleet._demo.make_demo_fleet``,
the configuration of ``bench_fleet``: 8 logs of 20 s, ``--quick`` 4 of 10 s), first once to fill
each venv's numba cache, then measured with ``--jobs 1`` and ``--jobs N`` (all cores). Measured:
logs per minute (wall) and CPU seconds per log (the batch and its worker processes; on a shared
machine the CPU time is the measure). Every per-log ``summary.json`` and ``result.json`` number of
the two versions is compared (times, dates and paths excluded): a changed number fails the
comparison, a leaf only the head writes is an output added since the base. ``--repeat N``
interleaves N rounds of both versions and keeps the best wall and CPU time of each.

Target (issue 15): at least 2.5x the baseline's logs per minute with reports, numbers unchanged.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchmarks.bench_cold import _export, _install
from benchmarks.table import Row, print_table

_ROOT = Path(__file__).resolve().parent.parent
_SOURCES = [_ROOT / "data" / "peer" / "hover_robust_ros2.mcap",
            _ROOT / "data" / "peer" / "takeoff_landing_json.mcap"]
#: keys whose values are run-dependent (times, dates, paths, hosts), not results
_VOLATILE = ("elapsed", "seconds", "timings", "started", "worker", "path", "generated",
             "wall", "_s_wall", "created", "version", "sha256", "files",
             "realtime_factor")  # the replay's speed: replayed seconds per wall second


def _cpu_children() -> float:
    u = resource.getrusage(resource.RUSAGE_CHILDREN)
    return u.ru_utime + u.ru_stime


def _venv(label: str, ref: str | None, root: Path, reuse: bool = False) -> Path:
    venv, src = root / f"venv-{label}", root / f"src-{label}"
    if reuse and (venv / "bin" / "taqs").exists():
        return venv / "bin" / "taqs"   # as installed (and its numba cache as filled)
    if ref is None:  # the code under test: always as it is now
        shutil.rmtree(src, ignore_errors=True)
    if not src.exists():
        _export(ref, src)
    if not (venv / "bin" / "taqs").exists():
        return _install(src, venv)
    if ref is None:  # the venv's dependencies reused, the toolkit reinstalled
        subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--no-deps",
                        "--force-reinstall", str(src)], check=True, stdout=subprocess.DEVNULL)
        shutil.rmtree(src / "build", ignore_errors=True)
    return venv / "bin" / "taqs"


def _batch(taqs: Path, flights: Path, out: Path, jobs: int, cwd: Path,
           extra: tuple[str, ...] = ()) -> tuple[float, float, int]:
    # from the version's source folder, on PYTHONPATH: main's warm-up before forking imports a
    # top-level ``pipeline`` that only a checkout provides (fixed on this branch)
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env["PYTHONPATH"] = str(cwd)  # main's warm-up imports the checkout's top-level ``pipeline``
    c0, t0 = _cpu_children(), time.perf_counter()
    subprocess.run(["nice", "-n", "10", str(taqs), "batch", str(flights), "--out", str(out),
                    "--jobs", str(jobs), "--force", *extra],
                   check=True, env=env, cwd=cwd, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    wall, cpu = time.perf_counter() - t0, _cpu_children() - c0
    n = len(list(out.rglob("summary.json")))
    return wall, cpu, n


def _numbers(doc: Any, prefix: str = "") -> dict[str, Any]:
    """Every leaf of a JSON document by its path, run-dependent keys left out."""
    out: dict[str, Any] = {}
    if isinstance(doc, dict):
        for k, v in doc.items():
            if any(s in str(k).lower() for s in _VOLATILE):
                continue
            out.update(_numbers(v, f"{prefix}/{k}"))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out.update(_numbers(v, f"{prefix}[{i}]"))
    else:
        out[prefix] = doc
    return out


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    return bool(a == b)


@dataclass
class Comparison:
    """Every number of two result folders' per-log JSON, leaf by leaf.

    ``changed`` are leaves both have with different values (must be none); ``added`` leaves
    only ``head`` writes (outputs added since the baseline), ``removed`` only ``base``'s.
    """

    compared: int = 0
    changed: list[str] = field(default_factory=list)
    added: list[str] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)


def compare(head: Path, base: Path, names: tuple[str, ...] = ("summary.json", "result.json")
            ) -> Comparison:
    """Leaf-by-leaf comparison of every ``names`` file of ``base`` with ``head``'s."""
    out = Comparison()
    for f in sorted(base.rglob("*.json")):
        rel = f.relative_to(base)
        if f.name not in names:
            continue
        g = head / rel
        if not g.is_file():
            out.removed.append(f"{rel}: missing")
            continue
        a, b = _numbers(json.loads(g.read_text())), _numbers(json.loads(f.read_text()))
        for k in sorted(set(a) | set(b)):
            if k not in b:
                out.added.append(f"{rel}{k}")
            elif k not in a:
                out.removed.append(f"{rel}{k}")
            else:
                out.compared += 1
                if not _same(a[k], b[k]):
                    out.changed.append(f"{rel}{k}: {a[k]!r} vs {b[k]!r}")
    return out


def _print_comparison(title: str, c: Comparison) -> None:
    print(f"\n{title}: {c.compared} leaves in both, changed {len(c.changed)}"
          + "".join(f"\n  {d}" for d in c.changed[:10])
          + f"\n  leaves only in head (outputs added since the base): {len(c.added)}"
          + "".join(f"\n    {d}" for d in c.added[:5])
          + f"\n  leaves only in the base (outputs removed): {len(c.removed)}"
          + "".join(f"\n    {d}" for d in c.removed[:5]))


def _measure(args: argparse.Namespace, root: Path, flights: Path, jobs_list: list[int]
             ) -> dict[tuple[str, int], tuple[float, float, int]]:
    """(wall s, CPU s, logs) per (version, jobs): the best wall and the best CPU of
    ``args.repeat`` rounds, the two versions interleaved in each round (the machine's load
    changes from minute to minute; the best of interleaved runs compares like with like)."""
    venvs = {}
    for label, ref in (("head", None), ("base", args.base)):
        taqs = _venv(label, ref, root, args.reuse)
        src = root / f"src-{label}"
        warm = root / f"out-{label}-warm"
        # fill the venv's numba cache once (again for a reinstalled head: its cache is stale)
        if not warm.is_dir() or (ref is None and not args.reuse):
            _batch(taqs, flights, warm, 1, src)
        venvs[label] = (taqs, src)
    # the head also without the consecutive-flight predictions (fleet.predict, added after
    # the base): the work the base did
    runs = [("head", ()), ("head-no-predict", ("--no-predict",)), ("base", ())]
    res: dict[tuple[str, int], tuple[float, float, int]] = {}
    for _ in range(max(1, args.repeat)):
        for label, extra in runs:
            taqs, src = venvs[label.split("-")[0]]
            for jobs in jobs_list:
                # from an empty folder: no result folder of an earlier run's logs (a --keep
                # folder reused with another fleet) and no predictions.json to reuse (its
                # pairs would not be predicted again: --force re-runs the logs only)
                shutil.rmtree(root / f"out-{label}-{jobs}", ignore_errors=True)
                wall, cpu, n = _batch(taqs, flights, root / f"out-{label}-{jobs}", jobs, src,
                                      extra)
                old = res.get((label, jobs))
                res[label, jobs] = ((wall, cpu, n) if old is None
                                    else (min(old[0], wall), min(old[1], cpu), n))
    return res


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="bench_fleet_reports")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--base", default="main")
    ap.add_argument("--keep", type=Path, default=None)
    ap.add_argument("--jobs", type=int, default=None, help="only this worker count")
    ap.add_argument("--repeat", type=int, default=1,
                    help="rounds (head and base interleaved); the best wall and CPU of each")
    ap.add_argument("--reuse", action="store_true",
                    help="use the venvs in --keep as they are (a reinstall changes the sources' "
                         "mtimes, which invalidates numba's cache: the batch would compile)")
    args, _ = ap.parse_known_args(argv)
    n_logs, duration = (4, 10.0) if args.quick else (8, 20.0)
    cores = max(1, len(os.sched_getaffinity(0)))
    root = args.keep or Path(tempfile.mkdtemp(prefix="bench-fleet-reports-"))
    root.mkdir(parents=True, exist_ok=True)
    from taqs.fleet._demo import make_demo_fleet

    try:
        flights = root / "flights"
        shutil.rmtree(flights, ignore_errors=True)
        make_demo_fleet(_SOURCES, flights, vehicles=2, flights_per_vehicle=(n_logs + 1) // 2,
                        duration_s=duration)
        res = _measure(args, root, flights, [args.jobs] if args.jobs else sorted({1, cores}))
        last = args.jobs or cores
        vs_base = compare(root / f"out-head-{last}", root / f"out-base-{last}")
        # this checkout's serial and parallel batches give the same numbers, predictions too
        serial = (compare(root / "out-head-1", root / f"out-head-{last}",
                          ("summary.json", "result.json", "predictions.json"))
                  if last != 1 and (root / "out-head-1").is_dir() else None)
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)
    rows = []
    for jobs in sorted({j for _, j in res}):
        (hw, hc, hn), (bw, bc, bn) = res["head", jobs], res["base", jobs]
        rows.append(Row(f"throughput with per-log reports, --jobs {jobs}", 60 * hn / hw,
                        "logs/min", f"base {args.base}", 60 * bn / bw, True,
                        ">= 2.5x" if jobs == cores else ""))
        rows.append(Row(f"  CPU per log, --jobs {jobs}", hc / hn, "s", f"base {args.base}",
                        bc / bn, False))
        rows.append(Row(f"  logs per CPU-minute, --jobs {jobs} (throughput at equal cores)",
                        60 * hn / hc, "logs/min/core", f"base {args.base}", 60 * bn / bc, True,
                        ">= 2.5x" if jobs == cores else ""))
        pw, pc, pn = res["head-no-predict", jobs]
        rows.append(Row(f"  the same --no-predict (the base's work: no predictions), --jobs "
                        f"{jobs}", 60 * pn / pc, "logs/min/core", f"base {args.base}",
                        60 * bn / bc, True))
    print_table(f"Fleet batch with per-log reports: {next(iter(res.values()))[2]} logs of "
                f"{duration:g} s, "
                f"{cores} cores (taqs batch, nice 10)", rows)
    _print_comparison(f"summary.json/result.json numbers, head against base {args.base} "
                      f"(--jobs {last})", vs_base)
    if serial is not None:
        _print_comparison(f"head --jobs 1 against --jobs {last} (with predictions.json)",
                          serial)
    if vs_base.changed or (serial is not None and serial.changed):
        raise SystemExit("bench_fleet_reports: numbers changed (listed above)")

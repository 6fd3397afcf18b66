"""Fleet throughput: logs per minute for 1, 2 and all cores and on a LocalCluster.

The fleet is made from the bundled peer logs (``fleet.demo.make_demo_fleet``: cropped copies on
several vehicles and days, each with its own content). Every configuration processes the same
logs from scratch (``force=True``) into its own results folder, with the toolkit's real stages.
The baseline is one process (``--jobs 1``) measured in the same run; the ratio is the scaling.
Where the time goes: the per-stage wall time recorded in each log's ``result.json`` (serial
run), and the part of the batch's wall time that no stage accounts for (start-up, hashing,
landing, the fleet table and report).

``--quick``: 4 logs of 10 s instead of 8 of 20 s. ``--logs N``, ``--duration S`` override.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from benchmarks.table import Row, print_table

_ROOT = Path(__file__).resolve().parent.parent
_SOURCES = [_ROOT / "data" / "peer" / "hover_robust_ros2.mcap",
            _ROOT / "data" / "peer" / "takeoff_landing_json.mcap"]


def _run(inputs: Path, out: Path, **kw) -> tuple[float, int, object]:
    from fleet import run_batch

    t = time.perf_counter()
    res = run_batch([inputs], out, force=True, **kw)
    return time.perf_counter() - t, len(res.logs), res


def main(argv: list[str]) -> None:
    from fleet.demo import make_demo_fleet
    from fleet.executors import available_cores
    from fleet.table import stage_timings

    ap = argparse.ArgumentParser(prog="bench_fleet")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--logs", type=int, default=None)
    ap.add_argument("--duration", type=float, default=None)
    args, _ = ap.parse_known_args(argv)
    n_logs = args.logs or (4 if args.quick else 8)
    duration = args.duration or (10.0 if args.quick else 20.0)
    cores = available_cores()
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        root = Path(tmp)
        flights = root / "flights"
        make_demo_fleet(_SOURCES, flights, vehicles=2, flights_per_vehicle=(n_logs + 1) // 2,
                        duration_s=duration)
        n = len(list(flights.rglob("*.mcap")))
        # warm the numba cache and imports once, so no configuration pays the first compile
        _run(flights, root / "warm", jobs=1)
        configs: list[tuple[str, dict]] = [("1 process (baseline)", {"jobs": 1})]
        if cores >= 2:
            configs.append(("2 processes", {"jobs": 2}))
        if cores > 2:
            configs.append((f"{cores} processes (all cores)", {"jobs": cores}))
        configs.append((f"dask LocalCluster, {cores} workers", {"dask": "local", "jobs": cores}))
        results: dict[str, tuple[float, int, object]] = {}
        for name, kw in configs:
            results[name] = _run(flights, root / name.split()[0].replace(",", ""), **kw)
        base_s, base_n, base_res = results["1 process (baseline)"]
        base_rate = 60.0 * base_n / base_s
        rows = [Row(f"throughput, {name}", 60.0 * cnt / sec, "logs/min",
                    "1 process", base_rate, True,
                    "scaling close to the worker count" if name != "1 process (baseline)" else "")
                for name, (sec, cnt, _) in results.items()]
        print_table(f"Fleet batch: {n} logs of {duration:g} s, {cores} cores available", rows)

        timings = stage_timings(root / "1")
        per_stage = timings[timings["status"] == "ok"].groupby("stage")["seconds"]
        total_stage = float(timings["seconds"].sum())
        stage_rows = [Row(f"stage {stage}: mean per log", float(s.mean()), "s",
                          "share of stage time", float(s.sum()) / total_stage if total_stage else 0,
                          False)
                      for stage, s in per_stage]
        stage_rows.append(Row("outside the stages (start, hashing, landing, table, report)",
                              max(0.0, base_s - total_stage), "s", "batch wall time", base_s,
                              False))
        print_table("Where the time goes (serial run, per-stage time from result.json)",
                    stage_rows)
        failed = [s for s in base_res.failed]  # type: ignore[attr-defined]
        if failed:
            print(f"\nnote: {len(failed)} of {base_n} logs failed in the benchmark fleet: "
                  + "; ".join(f"{Path(s.log).name}: {s.error['stage']}: {s.error['message']}"
                              for s in failed[:3]))

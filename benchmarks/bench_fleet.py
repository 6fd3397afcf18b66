"""Fleet throughput: logs per minute for 1, 2 and all cores and on a LocalCluster.

The fleet is made from the bundled peer logs (``fleet._demo.make_demo_fleet``: cropped copies on
several vehicles and days, each with its own content). Every configuration processes the same
logs from scratch (``force=True``) into its own results folder, with the toolkit's real stages.
The baseline is one process (``--jobs 1``) measured in the same run; the ratio is the scaling.
Where the time goes: the per-stage wall time recorded in each log's ``result.json`` (serial
run), and the part of the batch's wall time that no stage accounts for (start-up, hashing,
landing, the fleet table and report).

The scaling rows run without the per-log HTML report (``--no-log-reports``; the report is a
stage of its own package and dominates the time); a second table runs the default. Each
configuration is the best of ``--repeat`` runs (2; 1 with ``--quick``), with the CPU time it
got (this process, its reaped children, and the Dask workers), since on a shared machine the
scaling is bounded by the cores that are free.

``--quick``: 4 logs of 10 s instead of 8 of 20 s. ``--logs N``, ``--duration S`` override.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from benchmarks.table import Row, print_table

_ROOT = Path(__file__).resolve().parent.parent
_SOURCES = [_ROOT / "data" / "peer" / "hover_robust_ros2.mcap",
            _ROOT / "data" / "peer" / "takeoff_landing_json.mcap"]


def _cpu_s() -> float:
    """CPU seconds of this process and its reaped children (worker processes)."""
    a = resource.getrusage(resource.RUSAGE_SELF)
    b = resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def _worker_cpu_s(client) -> float:
    """CPU seconds of every worker process of a running cluster, summed."""
    def cpu() -> float:
        import resource as r

        u = r.getrusage(r.RUSAGE_SELF)
        return u.ru_utime + u.ru_stime

    return float(sum(client.run(cpu).values()))


@dataclass
class Measured:
    """Best-of-``repeat`` wall time of one configuration, with the CPU it got."""

    wall_s: float
    cpu_s: float
    n: int
    result: object

    @property
    def rate(self) -> float:
        return 60.0 * self.n / self.wall_s

    @property
    def parallelism(self) -> float:
        return self.cpu_s / self.wall_s


def _run(inputs: Path, out: Path, repeat: int = 1, client=None, **kw) -> Measured:
    from taqs.fleet import run_batch

    best: Measured | None = None
    for _ in range(repeat):
        c0 = _cpu_s() + (_worker_cpu_s(client) if client is not None else 0.0)
        t = time.perf_counter()
        res = run_batch([inputs], out, force=True, **({"dask": client} if client else {}), **kw)
        wall = time.perf_counter() - t
        cpu = _cpu_s() + (_worker_cpu_s(client) if client is not None else 0.0) - c0
        m = Measured(wall, cpu, len(res.logs), res)
        if best is None or m.wall_s < best.wall_s:
            best = m
    assert best is not None
    return best


def main(argv: list[str]) -> None:
    from distributed import Client, LocalCluster

    from taqs.fleet import BatchSettings
    from taqs.fleet._demo import make_demo_fleet
    from taqs.fleet._executors import available_cores
    from taqs.fleet._pipeline import warm_up
    from taqs.fleet import stage_timings

    ap = argparse.ArgumentParser(prog="bench_fleet")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--logs", type=int, default=None)
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--repeat", type=int, default=None)
    args, _ = ap.parse_known_args(argv)
    n_logs = args.logs or (4 if args.quick else 8)
    duration = args.duration or (10.0 if args.quick else 20.0)
    repeat = args.repeat or (1 if args.quick else 2)
    cores = available_cores()
    fast = BatchSettings(report=False)
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        root = Path(tmp)
        flights = root / "flights"
        make_demo_fleet(_SOURCES, flights, vehicles=2, flights_per_vehicle=(n_logs + 1) // 2,
                        duration_s=duration)
        n = len(list(flights.rglob("*.mcap")))
        _run(flights, root / "warm", jobs=1)  # fill the numba cache: nobody pays a compile
        runs: dict[str, Measured] = {}
        runs["1 process (baseline)"] = _run(flights, root / "s1", repeat, jobs=1, settings=fast)
        if cores >= 2:
            runs["2 processes"] = _run(flights, root / "p2", repeat, jobs=2, settings=fast)
        if cores > 2:
            runs[f"{cores} processes (all cores)"] = _run(flights, root / "pn", repeat,
                                                          jobs=cores, settings=fast)
        runs[f"dask LocalCluster of {cores}, start included"] = _run(
            flights, root / "dl", repeat, dask="local", jobs=cores, settings=fast)
        t = time.perf_counter()
        with LocalCluster(n_workers=cores, threads_per_worker=1, processes=True,
                          dashboard_address=":0", silence_logs=50) as cluster, \
                Client(cluster) as client:
            start_s = time.perf_counter() - t
            client.run(warm_up)
            _run(flights, root / "dw", client=client, settings=fast)  # warm the workers
            runs[f"dask, running cluster of {cores} warm workers"] = _run(
                flights, root / "dr", repeat, client=client, settings=fast)
        base = runs["1 process (baseline)"]
        rows = []
        for name, m in runs.items():
            ideal = 1 if name.startswith("1 process") else (2 if name.startswith("2 ") else cores)
            rows.append(Row(f"throughput, {name}", m.rate, "logs/min", "1 process", base.rate,
                            True, f"{ideal}x if {ideal} cores are free" if ideal > 1 else ""))
            rows.append(Row(f"  CPU per log, {name}", m.cpu_s / m.n, "s", "1 process",
                            base.cpu_s / base.n, False))
            rows.append(Row(f"  cores obtained (CPU / wall), {name}", m.parallelism, "cores",
                            "1 process", base.parallelism, True))
            rows.append(Row(f"  throughput per core obtained, {name}", m.rate / m.parallelism,
                            "logs/min/core", "1 process", base.rate / base.parallelism, True,
                            "1x: no engine overhead"))
        rows.append(Row("dask LocalCluster start", start_s, "s"))
        print_table(f"Fleet batch without per-log HTML reports: {n} logs of {duration:g} s, "
                    f"{cores} cores, best of {repeat}", rows)

        full1 = _run(flights, root / "r1", 1, jobs=1)
        fulln = _run(flights, root / "rn", 1, jobs=cores)
        print_table(f"Fleet batch with per-log HTML reports (the default): {n} logs", [
            Row("throughput, 1 process", full1.rate, "logs/min", "without reports, 1 process",
                base.rate, True),
            Row(f"throughput, {cores} processes", fulln.rate, "logs/min", "1 process",
                full1.rate, True, f"{cores}x if {cores} cores are free"),
            Row(f"  cores obtained (CPU / wall), {cores} processes", fulln.parallelism, "cores",
                "1 process", full1.parallelism, True)])

        timings = stage_timings(root / "r1")
        per_stage = timings[timings["status"] == "ok"].groupby("stage")["seconds"]
        total_stage = float(timings["seconds"].sum())
        stage_rows = [Row(f"stage {stage}: mean per log ({float(ss.sum()) / total_stage:.0%} of "
                          "stage time)", float(ss.mean()), "s", higher_is_better=False)
                      for stage, ss in per_stage if total_stage > 0]
        stage_rows.append(Row("outside the stages (hashing, landing, fleet table and report)",
                              max(0.0, full1.wall_s - total_stage), "s",
                              "batch wall time", full1.wall_s, False))
        print_table("Where the time goes (1 process with reports; stage wall times from "
                    "result.json)", stage_rows)
        failed = list(full1.result.failed)  # type: ignore[attr-defined]
        if failed:
            print(f"\nnote: {len(failed)} of {full1.n} logs have an error in the benchmark fleet "
                  "(their other stages ran): "
                  + "; ".join(f"{Path(x.log).parent.name}/{Path(x.log).name}: "
                              f"{x.error['stage']}: {x.error['message']}" for x in failed[:3]))
        print("\nThe machine is shared: 'cores obtained' is the CPU the batch got per second of "
              "wall time; the scaling ratio cannot exceed it. CPU per log shows the engine's own "
              "overhead (it should not grow with the worker count).")

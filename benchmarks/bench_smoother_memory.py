"""EKF replay memory: bytes per IMU sample beyond the outputs, against full-history storage.

A sample flight is tiled in time (the same take-off and landing flown 4 and 8 times back to
back: 100 Hz IMU, every sensor) and replayed. Memory is the peak of the Python allocators
(``tracemalloc``: NumPy's buffers included, deterministic, insensitive to the other jobs on the
machine) during ``run_ekf``, minus what the result keeps (its trajectories and innovation
traces: the outputs). The per-sample figure is the slope between the two lengths, so fixed
buffers (the smoother's 16 MB of segment workspace) do not count; the absolute peak is shown
too. The baseline, measured in the same run, is the storage the replay had before: the
compiled forward pass writing a full state and covariance history (16 + 225 float64 per IMU
sample) and the RTS pass over it, with the same outputs built from it.
"""

from __future__ import annotations

import gc
import tracemalloc
from pathlib import Path

import numpy as np
import pandas as pd

from benchmarks.table import Row, print_table

ROOT = Path(__file__).resolve().parent.parent
FLIGHT = ROOT / "data" / "samples" / "takeoff_landing.mcap"


def _tile(topics: dict[str, pd.DataFrame], times: int) -> dict[str, pd.DataFrame]:
    """The flight flown ``times`` times back to back (stamps shifted by its span)."""
    span = max(float(df.index.max()) for df in topics.values() if len(df)) + 0.01
    out = {}
    for name, df in topics.items():
        parts = []
        for i in range(times):
            d = df.copy()
            d.index = pd.Index(df.index.to_numpy(dtype=float) + i * span, name=df.index.name)
            parts.append(d)
        out[name] = pd.concat(parts)
    return out


def _nbytes(obj, seen: set[int] | None = None) -> int:
    """Bytes of the NumPy arrays an object holds (dataclasses, dicts, lists), each base once."""
    seen = set() if seen is None else seen
    if isinstance(obj, np.ndarray):
        base = obj
        while isinstance(base.base, np.ndarray):
            base = base.base
        if id(base) in seen:
            return 0
        seen.add(id(base))
        return base.nbytes
    if isinstance(obj, dict):
        return sum(_nbytes(v, seen) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return sum(_nbytes(v, seen) for v in obj)
    if hasattr(obj, "__dataclass_fields__"):
        return sum(_nbytes(getattr(obj, f), seen) for f in obj.__dataclass_fields__)
    return 0


def _full_history_replay(topics, cfg):
    """The replay's storage before the bounded-memory smoother (one pass, the same kernels)."""
    from taqs.estimation import _kernels as kn
    from taqs.estimation._events import build_events, imu_from_table, initial_state
    from taqs.estimation._smoother import TrajectoryBuffer

    imu = imu_from_table(topics["/imu"], cfg)
    init = initial_state(imu, topics.get("/mag"), topics.get("/sonar"), cfg)
    ev = build_events(dict(topics), imu, cfg)
    params = kn.pack_params(cfg, init.declination_rad, init.mag_field_W_t)
    t, g, a, qs = imu.t_s, imu.gyro_rad_s, imu.accel_m_s2, imu.q_shock
    n, m = t.size, ev.k.size
    x_hist, P_hist = np.empty((n, 16)), np.empty((n, 15, 15))
    innov, nis, status = np.full((m, 3), np.nan), np.full(m, np.nan), np.zeros(m, np.int64)
    infl = np.ones(n)
    kn.forward_pass(init.x0.copy(), init.P0.copy(), t, g, a, qs, ev.k, ev.kind, ev.z, ev.aux,
                    params, 0, n, 0, np.zeros(len(kn.SENSOR_NAMES)), x_hist, P_hist, infl,
                    innov, nis, status)
    filt = TrajectoryBuffer(n)
    filt.write(0, x_hist, P_hist)
    kn.backward_pass(t, g, a, qs, params, x_hist, P_hist, infl, n - 1, 0)
    smooth = TrajectoryBuffer(n)
    smooth.write(0, x_hist, P_hist)
    return (filt.trajectory(t, g, False), smooth.trajectory(t, g, True), innov, nis, status)


def _measure(fn) -> tuple[float, float]:
    """``(peak bytes during fn beyond what its result keeps, bytes the result keeps)``."""
    gc.collect()
    tracemalloc.start()
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    res = fn()
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    kept = _nbytes(res)
    del res
    gc.collect()
    return float(peak - kept), float(kept)


def main(argv: list[str]) -> None:
    from taqs.estimation import EkfConfig, run_ekf
    from taqs.flightlog import read_flight

    quick = "--quick" in argv
    flight = read_flight(FLIGHT)
    topics = dict(flight.topics)
    no_truth = {k: v for k, v in topics.items() if k != "/ground_truth"}
    single = EkfConfig(noise_adaptation_iterations=0)
    default = EkfConfig()
    run_ekf({k: v.loc[v.index < 5.0] for k, v in no_truth.items()})  # compile outside
    lengths = (2, 4) if quick else (4, 8)
    cases = {
        "new, 1 pass + RTS, no truth": (no_truth, lambda tp: run_ekf(tp, single)),
        "new, default passes + RTS, no truth": (no_truth, lambda tp: run_ekf(tp, default)),
        "new, default passes + RTS, with /ground_truth (NEES)":
            (topics, lambda tp: run_ekf(tp, default)),
        "new, default passes + RTS, with /ground_truth, float32 storage":
            (topics, lambda tp: run_ekf(tp, default, storage="float32")),
        "before: full history, 1 pass + RTS": (no_truth, lambda tp: _full_history_replay(tp, single)),
    }
    res: dict[str, tuple[float, float, float]] = {}
    for name, (tp, fn) in cases.items():
        beyond, ns = [], []
        kept = 0.0
        for times in lengths:
            tiled = _tile(tp, times)
            ns.append(len(tiled["/imu"]))
            b, kept = _measure(lambda tiled=tiled: fn(tiled))
            beyond.append(b)
            del tiled
        slope = (beyond[1] - beyond[0]) / (ns[1] - ns[0])
        res[name] = (slope, beyond[1], kept / ns[1])
    base_name = "before: full history, 1 pass + RTS"
    base = res[base_name]
    rows = []
    for name, (slope, peak, kept) in res.items():
        if name == base_name:
            continue
        rows.append(Row(f"{name}: bytes per IMU sample beyond the outputs (slope)", slope, "B",
                        "full history", base[0], False, "<= 200 B"))
        rows.append(Row(f"{name}: peak beyond the outputs, {ns[1]} samples", peak / 1e6, "MB",
                        "full history", base[1] / 1e6, False, ""))
        rows.append(Row(f"{name}: outputs kept per IMU sample", kept, "B", "full history",
                        base[2], False, ""))
    print_table(f"EKF replay memory ({FLIGHT.name} tiled {lengths[0]}x and {lengths[1]}x: "
                f"{ns[0]} and {ns[1]} IMU samples at 100 Hz; tracemalloc)", rows)


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])

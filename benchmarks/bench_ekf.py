"""EKF replay speed: IMU samples per second of the whole replay (filter and smoother).

Measured on a sample flight without its ``/ground_truth`` (so no NEES work is timed), against
the baseline of a straightforward filterpy loop (``backend="filterpy"``: filterpy's
``ExtendedKalmanFilter`` per step and a NumPy RTS pass) in the same run. Rates are per CPU
second of this single-threaded process (``time.process_time``: one core, insensitive to the
other jobs on a shared machine), best of a few repetitions. ``--quick`` shortens the baseline segment.
"""

from __future__ import annotations

import time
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


def main(argv: list[str]) -> None:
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

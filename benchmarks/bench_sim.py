"""Simulator speed: the closed loop with sensors and estimator, in multiples of real time.

Measured in the same run:

- the whole closed loop (compiled plant at 1 kHz RK4, sensors, onboard estimator, the
  controller's Python step at 100 Hz) on a hover flight, as simulated seconds per wall second;
- the same loop with the plain-numpy reference plant (``sim.dynamics``) as the baseline, on a
  shorter flight (it is about two orders of magnitude slower);
- the plant alone: RK4 steps per second, compiled against numpy;
- the plant kernel on a Monte Carlo's batch (15 members, one control period of 10 RK4 steps
  each): one call for the batch against one call per member (a batch of one each), CPU.

Target (issue 3): the closed loop at least 50x real time. ``--quick`` shortens the flights.
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks.table import Row, print_table


def _closed_loop_rate(duration_s: float, numpy_plant: bool) -> float:
    import taqs.sim._closed_loop as cl
    from taqs.sim import simulate

    if not numpy_plant:
        simulate("hover", 0, duration_s=1.0)                 # compile / load the numba cache
        t0 = time.perf_counter()
        simulate("hover", 1, duration_s=duration_s)
        return duration_s / (time.perf_counter() - t0)
    from taqs.sim._dynamics import numpy_advance
    from taqs.sim import VehicleParams

    original = cl.advance
    cl.advance = numpy_advance(VehicleParams())  # type: ignore[assignment]
    try:
        t0 = time.perf_counter()
        simulate("hover", 1, duration_s=duration_s)
        return duration_s / (time.perf_counter() - t0)
    finally:
        cl.advance = original


def _plant_rate(n: int, compiled: bool) -> float:
    from taqs.sim import _dynamics as D
    from taqs.sim import _plant as P
    from taqs.sim._params import VehicleParams, pack_params

    v = VehicleParams()
    p = pack_params(v)
    x = D.rest_state(v)
    x[2] = 1.0
    cmd = np.full(4, v.hover_thrust_n / 4)
    wind = np.zeros(3)
    if compiled:
        ring = np.zeros((13, 4))
        P.advance_one(x, p, cmd, wind, ring, 0, 1, 1e-3)      # load the kernel
        t0 = time.perf_counter()
        P.advance_one(x, p, cmd, wind, ring, 0, n, 1e-3)
        return n / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    for _ in range(n):
        x = D.rk4_step(x, cmd, wind, 1e-3, v)
    return n / (time.perf_counter() - t0)


def _batch_cpu_us(members: int, periods: int, batched: bool) -> float:
    """CPU microseconds per member and control period of the plant kernel on ``members``
    members: one call for the batch, or one call per member (the Monte Carlo before)."""
    from taqs.sim import compiled_advance as advance
    from taqs.sim import _dynamics as D
    from taqs.sim._params import VehicleParams, pack_params

    v = VehicleParams()
    x0 = D.rest_state(v)
    x0[2], x0[13:17] = 1.0, v.hover_thrust_n / 4
    x = np.tile(x0, (members, 1))
    p = np.tile(pack_params(v), (members, 1))
    rings, n_ring = np.tile(x0[13:17], (members, 14, 1)), np.full(members, 14, np.int64)
    cmd, wind = x[:, 13:17].copy(), np.zeros((members, 3))
    every = np.arange(members, dtype=np.int64)
    one = [np.array([i], dtype=np.int64) for i in range(members)]
    advance(x, p, cmd, wind, rings, n_ring, every, 0, 10, 1e-3)       # load the kernel
    c0 = time.process_time()
    for k in range(periods):
        if batched:
            advance(x, p, cmd, wind, rings, n_ring, every, 10 * k, 10, 1e-3)
        else:
            for i in range(members):
                advance(x, p, cmd[i:i + 1], wind, rings, n_ring, one[i], 10 * k, 10, 1e-3)
    return (time.process_time() - c0) * 1e6 / (periods * members)


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    dur = 20.0 if quick else 65.0
    fast = _closed_loop_rate(dur, numpy_plant=False)
    slow = _closed_loop_rate(1.0 if quick else 3.0, numpy_plant=True)
    p_fast = _plant_rate(200_000, True)
    p_slow = _plant_rate(1_000 if quick else 3_000, False)
    periods = 500 if quick else 3000
    b_each = _batch_cpu_us(15, periods, batched=False)
    b_one = _batch_cpu_us(15, periods, batched=True)
    print_table("sim: closed loop and plant", [
        Row(f"closed loop, hover {dur:.0f} s (numba plant)", fast, "x real time",
            "same loop, numpy plant", slow, True, ">= 50x real time"),
        Row("plant RK4 steps (1 ms)", p_fast, "steps/s", "numpy reference", p_slow, True,
            ">= 50,000 steps/s (50x real time at 1 kHz)"),
        Row("plant, 15-member batch, per member and 10 ms period", b_one, "us CPU",
            "one call per member", b_each, False, ""),
    ])


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])

"""Identification speed: a 10-minute flight in at most 2 s, EKF excluded (issue 5).

Measures ``sysid.identify`` (segments, equation error with the (tau_m, delay) search,
output error check, held-out validation refit, height, drag) on a 10-minute synthetic flight
at 100 Hz (60 000 samples), on the simulator's 90 s square flight and (issue 12) on a
hard-world ten-minute flight with one identification block (the instrumental-variable path). Baseline, in the same
run: one ordinary least-squares solve of the three attitude channels at a fixed
(tau_m, delay) -- the least any time-domain identification must do.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from benchmarks.table import Row, print_table

ROOT = Path(__file__).resolve().parent.parent


def _best_of(fn, n: int = 3, clock=time.perf_counter) -> float:  # type: ignore[no-untyped-def]
    best = np.inf
    for _ in range(n):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return float(best)


def main(argv: list[str]) -> None:
    from taqs.sysid import (
        IdentificationConfig, SyntheticTruth, VehicleConstants, channel_data_from_flight, identify,
        synthetic_flight,
    )
    from taqs.sysid import build_design
    from taqs.sysid import select_segments

    quick = "--quick" in argv
    dur = 120.0 if quick else 600.0
    data = synthetic_flight(replace(SyntheticTruth(), process_noise_rad_s2=0.2),
                            np.random.default_rng(0), duration_s=dur)
    veh = VehicleConstants(arm_length_m=0.325, k_f_m=0.0165)
    cfg = IdentificationConfig()
    t_full = _best_of(lambda: identify([data], veh, cfg), 1 if quick else 3)
    t_ee = _best_of(lambda: identify([data], veh, replace(cfg, output_error=False)),
                    1 if quick else 3)

    def baseline() -> None:
        mask, _ = select_segments(data, cfg)
        des = build_design([(data, mask)], replace(cfg, instrument_lags=()))
        Y, Z = des.system_all(0.03, 0.01, "ee")
        for k in range(3):
            np.linalg.lstsq(Z[:, des.cols(k)], Y[:, k], rcond=None)

    t_base = _best_of(baseline, 3)
    # CPU time as well: identify runs on one thread, so on a shared machine its CPU time is
    # what an idle machine's wall clock would show
    cpu_full = _best_of(lambda: identify([data], veh, cfg), 1 if quick else 3,
                        clock=time.process_time)
    cpu_base = _best_of(baseline, 3, clock=time.process_time)
    rows = [Row(f"identify, {dur / 60:.0f}-min flight (60k samples)" if not quick else
                f"identify, {dur:.0f} s flight", t_full, "s", "one OLS solve", t_base,
                higher_is_better=False, target="<= 2 s for 10 min"),
            Row("  the same, CPU time", cpu_full, "s", "one OLS solve (CPU)", cpu_base,
                higher_is_better=False, target="<= 2 s"),
            Row("identify without output-error check", t_ee, "s", "one OLS solve", t_base,
                higher_is_better=False)]
    sample = ROOT / "data" / "samples" / "square.mcap"
    if sample.exists():
        from taqs.flightlog import read_flight
        fl = read_flight(sample)
        d = channel_data_from_flight(fl)
        v = VehicleConstants.from_metadata(fl.metadata)
        t_sq = _best_of(lambda: identify([d], v), 1 if quick else 3)
        rows.append(Row("identify, simulated square flight (90 s)", t_sq, "s", "one OLS solve",
                        t_base * d.n / data.n, higher_is_better=False))
    if not quick:
        # issue 12: a hard-world ten-minute flight with one identification block (the
        # instrumental-variable path: excitation instruments, per-channel actuator search)
        from taqs.sim import simulate
        hw = simulate("excitation", 7, duration_s=600.0, world="hard").flight
        dh = channel_data_from_flight(hw)
        vh = VehicleConstants.from_metadata(hw.metadata)
        t_hw = _best_of(lambda: identify([dh], vh), 3)
        c_hw = _best_of(lambda: identify([dh], vh), 3, clock=time.process_time)
        rows.append(Row("identify, hard-world 10-min flight, one excitation block (IV)", t_hw,
                        "s", "one OLS solve", t_base * dh.n / data.n, higher_is_better=False,
                        target="<= 2 s"))
        rows.append(Row("  the same, CPU time", c_hw, "s", "one OLS solve (CPU)",
                        cpu_base * dh.n / data.n, higher_is_better=False, target="<= 2 s"))
    print_table("sysid: identification speed (EKF excluded)", rows)


if __name__ == "__main__":
    import sys
    main(sys.argv[1:])

"""Check the paper's gains on a sampled plant with motor lag and delay; find the nearest gains
that work. ``python -m taqs.controller.paper_check`` prints the tables kept in docs/controller.md.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from taqs.controller._analysis import (
    attitude_matrices, filter_bandwidth, gamma_theorem1, is_hurwitz,
)
from taqs.controller._loops import (
    LoopAnalysis, PlantModel, attitude_loop, height_loop, horizontal_loop,
)
from taqs.controller._params import ControllerGains, NominalVehicle, PositionGains

#: (kzp, kzd) pairs tabulated by :func:`main`: the paper's, the mass-carrying reading of eq. 5,
#: the nearest kzd at kzp = 2.5, the simulator's sample gains and the suggested ones.
HEIGHT_CANDIDATES = ((2.5, 45.0), (2.5 / 1.5, 45.0 / 1.5), (2.5, 10.5), (6.0, 20.0),
                     (6.0, 10.0), (6.0, 5.0), (10.0, 8.0))

__all__ = ["HEIGHT_CANDIDATES", "LoopRow", "loop_table", "main", "nearest_kzd"]


@dataclass(frozen=True)
class LoopRow:
    """One loop on one plant: the numbers of docs/controller.md's tables."""

    loop: str
    motor_time_constant_s: float
    delay_s: float
    stable: bool
    spectral_radius: float
    min_damping: float
    wn_least_damped_rad_s: float

    @classmethod
    def of(cls, la: LoopAnalysis, plant: PlantModel) -> LoopRow:
        finite = np.isfinite(la.wn_rad_s)
        i = int(np.argmin(np.where(finite, la.zeta, np.inf)))
        return cls(la.name, plant.motor_time_constant_s, plant.delay_s, la.stable,
                   la.spectral_radius, la.min_damping, float(la.wn_rad_s[i]))


def loop_table(gains: ControllerGains, vehicle: NominalVehicle,
               lags_s: Sequence[float] = (0.030, 0.035, 0.040),
               delays_s: Sequence[float] = (0.0, 0.010)) -> list[LoopRow]:
    """Every loop (height, roll/pitch/yaw with and without compensator, horizontal x) for each
    motor lag and delay, on the nominal plant (b = b^N)."""
    rows = []
    for d in delays_s:
        for tau in lags_s:
            plant = PlantModel.from_vehicle(vehicle, motor_time_constant_s=tau, delay_s=d)
            loops = [height_loop(gains.position, plant)]
            for ch in (0, 2):
                for sc in (False, True):
                    loops.append(attitude_loop(gains, vehicle, plant, channel=ch,
                                               use_compensator=sc))
            for sc in (False, True):
                loops.append(horizontal_loop(gains, vehicle, plant, use_compensator=sc))
            rows += [LoopRow.of(la, plant) for la in loops]
    return rows


def nearest_kzd(position: PositionGains, vehicle: NominalVehicle, *, min_damping: float = 0.5,
                lags_s: Sequence[float] = (0.030, 0.040),
                delays_s: Sequence[float] = (0.0, 0.010), step: float = 0.5) -> float:
    """Largest kzd not above ``position.kzd`` (kzp kept) whose height loop has damping at
    least ``min_damping`` for every lag and delay given (0.0 if none)."""
    kzd = position.kzd
    while kzd > 0:
        pg = replace(position, kzd=kzd)
        if all(height_loop(pg, PlantModel.from_vehicle(vehicle, motor_time_constant_s=t,
                                                       delay_s=d)).min_damping >= min_damping
               for t in lags_s for d in delays_s):
            return kzd
        kzd = round(kzd - step, 10)
    return 0.0


def _md_table(rows: list[LoopRow]) -> str:
    out = ["| loop | motor lag (ms) | delay (ms) | stable | max abs z | min damping | "
           "wn of least damped (rad/s) |", "| --- | ---: | ---: | --- | ---: | ---: | ---: |"]
    for r in rows:
        out.append(f"| {r.loop} | {r.motor_time_constant_s * 1e3:.0f} | {r.delay_s * 1e3:.0f} "
                   f"| {'yes' if r.stable else 'NO'} | {r.spectral_radius:.3f} | "
                   f"{r.min_damping:.3f} | {r.wn_least_damped_rad_s:.1f} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Print the Markdown tables of docs/controller.md (paper gains, suggested gains)."""
    vehicle = NominalVehicle()
    paper = ControllerGains()
    print("### Continuous design (paper gains, nominal b)\n")
    _, _, _, A_H = attitude_matrices(paper.attitude, vehicle.b_n.tolist())
    print(f"- A_H Hurwitz: {is_hurwitz(A_H)}; eigenvalues "
          f"{np.array2string(np.sort_complex(np.linalg.eigvals(A_H)), precision=2)} rad/s")
    for i, (g1, g2) in enumerate(zip(paper.compensator.g1, paper.compensator.g2)):
        print(f"- F_{i + 1}: g = ({g1:g}, {g2:g}) rad/s, -3 dB bandwidth "
              f"{filter_bandwidth(g1, g2):.2f} rad/s")
    gam = gamma_theorem1(paper.attitude, paper.compensator, vehicle.b_n.tolist())
    print(f"- gamma (Theorem 1) = {gam.gamma:.3f}; row sums x1..x6 = "
          f"{np.array2string(gam.row_sums, precision=3)}")
    print("\n### Sampled loops, paper gains\n")
    print(_md_table(loop_table(paper, vehicle)))
    kzd = nearest_kzd(paper.position, vehicle)
    print(f"\nNearest kzd (kzp = {paper.position.kzp:g}) with damping >= 0.5 for lags 30-40 ms "
          f"and delays 0-10 ms: {kzd:g}")
    print("\n### Height-loop candidates: min damping at 25 Hz (lag 30 / 35 / 40 ms)\n")
    delays = (0.0, 0.010, 0.020)
    print("| kzp (1/s^2) | kzd (1/s) | continuous poles (rad/s) | "
          + " | ".join(f"delay {d * 1e3:.0f} ms" for d in delays) + " |")
    print("| ---: | ---: | --- | " + " | ".join("---" for _ in delays) + " |")
    for kzp, kzd in HEIGHT_CANDIDATES:
        pg = replace(paper.position, kzp=kzp, kzd=kzd)
        cells = []
        for d in delays:
            z = [height_loop(pg, PlantModel.from_vehicle(vehicle, motor_time_constant_s=t,
                                                         delay_s=d)).min_damping
                 for t in (0.030, 0.035, 0.040)]
            cells.append(" / ".join(f"{v:.2f}" for v in z))
        poles = ", ".join(f"{p.real:.2f}" if abs(p.imag) < 1e-12 else f"{p:.2f}"
                          for p in np.roots([1.0, kzd, kzp]))
        print(f"| {kzp:.3g} | {kzd:.3g} | {poles} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

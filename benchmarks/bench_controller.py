"""Cost of RobustController.step (called at 100 Hz by the simulator and the replay).

Baseline measured in the same run: advancing only the three compensator channels of eq. 12
through python-control discrete StateSpace objects (``output`` + ``dynamics``), the way the step
must not do it. A last row: ``BatchController.step`` (10 members stepped together, the Monte
Carlo's way) per member, against the reference step.
"""

from __future__ import annotations

import time

import control
import numpy as np

from benchmarks.table import Row, print_table
from taqs.controller import (
    BatchController, ControllerGains, NominalVehicle, RobustController, Setpoint, StateEstimate,
    compensator_state_space,
)

BASELINE = "python-control ss, 3 compensator channels"


def _per_call(fn, n: int, repeats: int = 5) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(n)
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def _controller_loop(ctrl: RobustController, states: list[StateEstimate], sp: Setpoint):
    def run(n: int) -> None:
        ctrl.reset(0.0, states[0])
        m = len(states)
        for k in range(n):
            ctrl.step(0.01 * k, states[k % m], sp)
    return run


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    n = 2000 if quick else 20000
    rng = np.random.default_rng(1)
    states = [StateEstimate(rng.normal(0, 0.05, 3) + [0, 0, 0.5], rng.normal(0, 0.05, 3),
                            rng.normal(0, 0.03, 3), rng.normal(0, 0.1, 3)) for _ in range(64)]
    sp = Setpoint.hold((0.0, 0.0, 0.5))
    veh = NominalVehicle()

    systems = [control.c2d(control.ss(*compensator_state_space(g1, g2, b)), 0.01)
               for g1, g2, b in ((4.0, 20.0, veh.b_phi_n), (5.0, 20.0, veh.b_theta_n),
                                 (8.0, 30.0, veh.b_psi_n))]
    xs = [np.zeros(2) for _ in systems]

    def pc(n: int) -> None:
        u = np.array([0.01, 0.1])
        for _ in range(n):
            for i, sysd in enumerate(systems):
                sysd.output(0.0, xs[i], u)
                xs[i] = sysd.dynamics(0.0, xs[i], u)
    base = _per_call(pc, max(n // 4, 500))

    rows = []
    for label, kwargs in (("step, PD + compensator, simplified law", {}),
                          ("step, PD alone", {"use_compensator": False}),
                          ("step, PD + compensator, full law (eq. 4)",
                           {"position_law": "full"})):
        ctrl = RobustController(ControllerGains(), veh, **kwargs)
        cost = _per_call(_controller_loop(ctrl, states, sp), n)
        rows.append(Row(label, cost * 1e6, "us/call", BASELINE, base * 1e6,
                        higher_is_better=False, target="< 50 us"))
    # a saturating regime: large errors, the mixer's slow path
    big = [StateEstimate(np.array([2.0, -2.0, 0.1]), np.zeros(3), np.array([0.4, -0.4, 1.0]),
                         np.array([3.0, -3.0, 2.0]))]
    ctrl = RobustController(ControllerGains(), veh)
    cost = _per_call(_controller_loop(ctrl, big, sp), n)
    rows.append(Row("step, mixer saturating", cost * 1e6, "us/call",
                    BASELINE, base * 1e6,
                    higher_is_better=False, target="< 50 us"))
    # the batch (the Monte Carlo's): 10 members (half of them PD alone), per member and step,
    # against the reference step of one controller
    members = [RobustController(ControllerGains(), veh, use_compensator=bool(i % 2))
               for i in range(10)]
    batch = BatchController(members)
    block = np.array([np.concatenate([s.position_m_W, s.velocity_m_s_W, s.euler_rad,
                                      s.body_rates_rad_s]) for s in states[:10]])

    def run_batch(n: int) -> None:
        batch.reset(0.0)
        for k in range(n):
            batch.step(0.01 * k, block, sp)
    per_step = _per_call(run_batch, max(n // 4, 500))
    rows.append(Row("BatchController.step, 10 members, per member", per_step / 10 * 1e6,
                    "us/call", "RobustController.step (PD + compensator)", rows[0].value,
                    higher_is_better=False, target=""))
    rows.append(Row("real-time factor at 100 Hz (PD + compensator)",
                    0.01 / (rows[0].value * 1e-6), "x", "", None, True, "> 200 x"))
    print_table("controller: RobustController.step", rows)


if __name__ == "__main__":
    import sys
    main(sys.argv[1:])

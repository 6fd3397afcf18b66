"""Replay prediction accuracy (issue 13): does the replay predict the flight, and the other one?

Over ``--vehicles`` simulated vehicles (default 10; each a seed: its own mass, inertia and
centre-of-mass offset within a few per cent, its own sensor biases and gusts), each flying the
hover (and, with ``--cases hover,square,takeoff_landing``, the square and the take-off and
landing) once with PD alone and once with PD + compensator, the report's pipeline runs on each
flight (EKF with smoother, identification, replay with its Monte Carlo) and measures:

* **as flown**: the Monte Carlo median of the flight's own figure against the recording (target
  within 25 %) and whether the recording is inside the 90 % interval (target >= 80 % of the
  flights);
* **what-if**: the PD what-if from the compensated flight against the PD flight's recording,
  and the compensated what-if from the PD flight against the compensated flight's recording
  (target within 30 %).

The figure per case: hover roll/pitch p95 (deg), square horizontal error p95 (m), take-off and
landing height error p95 (m). The baseline column is the recording. ``--samples`` adds the
agreement of "claims pass in the replay" with "claims pass on the recording" on the bundled
samples and peer logs, where the recording is not within 10 % of a band edge.

Options: ``--vehicles=N``, ``--cases=a,b``, ``--n=N`` (realisations), ``--world=NAME`` (passed to
``sim.simulate`` when it has a ``world`` keyword: the hard world of issue 12; refused
otherwise), ``--rotors=vehicle|flight`` (hard world: the rotor scatter drawn once per vehicle,
so both flights of a pair fly the same airframe -- the default -- or per flight seed, the
pairing before; :func:`flight_vehicle`), ``--samples``, ``--duration=S`` (hover length, s; default the case's 65 s),
``--quick`` (3 vehicles, 30 s hovers).
"""

from __future__ import annotations

import inspect
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.table import Row, print_table

ROOT = Path(__file__).resolve().parent.parent

#: the figure that answers each case
FIGURE = {"hover": "hover_roll_pitch", "square": "square_position",
          "takeoff_landing": "takeoff_landing_height"}


def _opt(argv: list[str], name: str, default: str | None = None) -> str | None:
    for a in argv:
        if a.startswith(f"--{name}="):
            return a.split("=", 1)[1]
    return default


def _vehicle(seed: int) -> Any:
    import dataclasses

    from taqs.sim import VehicleParams

    rng = np.random.default_rng(10_000 + seed)
    v = VehicleParams()
    return dataclasses.replace(
        v, mass_kg=v.mass_kg * (1 + 0.05 * rng.uniform(-1, 1)),
        ixx_kg_m2=v.ixx_kg_m2 * (1 + 0.08 * rng.uniform(-1, 1)),
        iyy_kg_m2=v.iyy_kg_m2 * (1 + 0.08 * rng.uniform(-1, 1)),
        com_offset_x_m=v.com_offset_x_m * rng.uniform(0.5, 1.5) * rng.choice([-1, 1]),
        com_offset_y_m=v.com_offset_y_m * rng.uniform(0.5, 1.5) * rng.choice([-1, 1]))


def flight_vehicle(seed: int, world: str | None, rotors: str = "vehicle") -> Any:
    """The vehicle flight ``seed`` flies: vehicle ``seed // 2`` (both flights of a pair fly
    the same one). In the hard world its rotors' thrust and lag scatter is drawn once per
    vehicle (``rotors="vehicle"``), so both flights share them as one airframe would;
    ``rotors="flight"`` leaves the draw to ``sim.simulate`` (per flight seed: the two flights
    then differ by about 1.5 % of hover thrust, a steady height offset of ~0.01 m under the
    PD height law that no controller what-if can predict)."""
    v = _vehicle(seed // 2)
    if world == "hard" and rotors == "vehicle":
        from taqs.sim import WorldParams

        vseed = 10_000 + seed // 2
        v = WorldParams.hard(vseed).scatter_rotors(v, vseed)
    return v


def _fly(case: str, seed: int, controller: str, world: str | None,
         duration_s: float | None, rotors: str = "vehicle") -> Any:
    from taqs.sim import simulate

    kw: dict[str, Any] = {}
    if world is not None:
        kw["world"] = world
    return simulate(case, seed, controller=controller,
                    vehicle=flight_vehicle(seed, world, rotors),
                    duration_s=duration_s, **kw).flight


def _analyse(flight: Any, n: int | None) -> dict[str, Any]:
    from taqs.replay import replay_flight
    from taqs.replay import evaluate_claims
    from taqs.replay import MonteCarloConfig
    from taqs.replay import References
    from taqs.report import prepare_inputs
    from taqs.report._sec_flight import best_trajectory

    inp = prepare_inputs(flight, replay=False)
    rec = best_trajectory(inp)
    ctrl = flight.metadata["taqs.flight"]["controller"]
    suite = replay_flight(flight, inp.params, recorded=rec, what_if="basic",
                          monte_carlo=MonteCarloConfig(n_realisations=n))
    recorded = {c.claim.id: c for c in evaluate_claims(rec, References.from_flight(flight),
                                                       controller=ctrl)}
    return {"controller": ctrl, "recorded": recorded, "suite": suite}


def _claim_id(case: str, controller: str) -> str:
    f = FIGURE[case]
    return f"{f}_{controller}" if f == "hover_roll_pitch" else f


def _samples_agreement() -> tuple[int, int, int, list[str]]:
    """(agree, compared, near_edge, per-log lines) over the bundled samples and peer logs, with
    the report's own pipeline and Monte Carlo defaults."""
    from taqs.flightlog import read_flight
    from taqs.report import prepare_inputs
    from taqs.report._sec_replay import claims_section

    logs = sorted((ROOT / "data" / "samples").glob("*.mcap")) + \
        sorted((ROOT / "data" / "peer").glob("*.mcap"))
    agree = compared = near = 0
    lines = []
    for p in logs:
        if p.name.startswith("excitation"):
            continue          # an identification flight: its figures are measured, not judged
        flight = read_flight(p)
        inp = prepare_inputs(flight)
        summary: dict[str, Any] = {"flight": {"controller": flight.metadata.get(
            "taqs.flight", {}).get("controller"), "case": flight.metadata.get(
            "taqs.flight", {}).get("case")}}
        claims_section(inp, summary)
        c = summary["claims"]
        a = c.get("agreement") or {}
        agree += a.get("agree", 0)
        compared += a.get("compared", 0)
        near += a.get("near_edge", 0)
        lines.append(f"{p.name}: recording {c['passed']}/{c['judged']}, replay "
                     f"{c['replay_passed']}/{c['replay_judged']} ({c.get('replay_statistic')}); "
                     f"agree {a.get('agree', 0)}/{a.get('compared', 0)} away from band edges, "
                     f"{a.get('near_edge', 0)} near an edge")
    return agree, compared, near, lines


def main(argv: list[str]) -> None:
    from taqs.sim import simulate

    quick = "--quick" in argv
    world = _opt(argv, "world")
    if world is not None and "world" not in inspect.signature(simulate).parameters:
        print(f"replay_prediction: this simulator has no 'world' option (asked for "
              f"--world={world}); run it after the hard world is merged", file=sys.stderr)
        raise SystemExit(2)
    n_veh = int(_opt(argv, "vehicles", "3" if quick else "10") or 10)
    cases = (_opt(argv, "cases", "hover") or "hover").split(",")
    n_mc = _opt(argv, "n")
    n = int(n_mc) if n_mc else None
    rotors = _opt(argv, "rotors", "vehicle") or "vehicle"
    if rotors not in ("vehicle", "flight"):
        raise SystemExit(f"replay_prediction: --rotors must be vehicle or flight, not {rotors!r}")
    dur = _opt(argv, "duration")
    duration = float(dur) if dur else (30.0 if quick else None)
    for c in cases:
        if c not in FIGURE:
            raise SystemExit(f"replay_prediction: unknown case {c!r} ({', '.join(FIGURE)})")
    t_all = time.perf_counter()
    rows: list[Row] = []
    details: list[str] = []
    for case in cases:
        if case != "hover":
            duration = None       # the square and the take-off/landing need their whole profile
        as_flown_err, inside, wi_err = [], [], []
        for v in range(n_veh):
            got = {}
            for k, ctrl in enumerate(("pd", "robust")):
                seed = 2 * (300 + v) + k
                got[ctrl] = _analyse(_fly(case, seed, ctrl, world, duration, rotors), n)
            for ctrl, other in (("pd", "robust"), ("robust", "pd")):
                g, h = got[ctrl], got[other]
                cid = _claim_id(case, ctrl)
                rec = g["recorded"][cid].measured
                mc = g["suite"].mc_case("as_flown")
                iv = mc.intervals[cid] if mc is not None else None
                if iv is None or not iv.n or not math.isfinite(rec):
                    details.append(f"{case} v{v} {ctrl}: no Monte Carlo ({g['suite'].errors})")
                    continue
                e = iv.median / rec - 1.0
                as_flown_err.append(e)
                inside.append(iv.contains(rec))
                # what-if: this flight's prediction of the other controller's flight
                wcase = g["suite"].mc_case(other)
                oid = _claim_id(case, other)
                orec = h["recorded"][oid].measured
                wv = wcase.intervals.get(oid) if wcase is not None else None
                we = float("nan")
                if wv is not None and wv.n and math.isfinite(orec):
                    we = wv.median / orec - 1.0
                    wi_err.append((ctrl, we, wv.contains(orec)))
                details.append(f"{case} v{v} {ctrl:6}: recording {rec:.3f}, replay "
                               f"{iv.median:.3f} [{iv.lo:.3f}, {iv.hi:.3f}] ({100 * e:+.0f} %); "
                               f"{other} what-if {wv.median if wv else float('nan'):.3f} vs its "
                               f"recording {orec:.3f} ({100 * we:+.0f} %)")
        unit = "deg" if case == "hover" else "m"
        if as_flown_err:
            ae = np.abs(as_flown_err)
            rows.append(Row(f"{case}: as flown |median/recording - 1|, median over flights",
                            100 * float(np.median(ae)), "%", higher_is_better=False,
                            target="<= 25 %"))
            rows.append(Row(f"{case}: as flown within 25 % of the recording",
                            100 * float(np.mean(ae <= 0.25)), "% flights", target="high"))
            rows.append(Row(f"{case}: recording inside the 90 % interval",
                            100 * float(np.mean(inside)), "% flights", target=">= 80 %"))
        for src, label in (("robust", "PD what-if from the compensated flight"),
                           ("pd", "compensated what-if from the PD flight")):
            es = [abs(e) for c, e, _ in wi_err if c == src]
            ins = [i for c, _, i in wi_err if c == src]
            if es:
                rows.append(Row(f"{case}: {label}, |median/recording - 1| (median)",
                                100 * float(np.median(es)), "%", higher_is_better=False,
                                target="<= 30 %"))
                rows.append(Row(f"{case}: {label} within 30 %",
                                100 * float(np.mean(np.array(es) <= 0.30)), "% flights",
                                target="high"))
                rows.append(Row(f"{case}: {label}, recording inside interval",
                                100 * float(np.mean(ins)), "% flights"))
        del unit
    if "--samples" in argv:
        a, c, near, lines = _samples_agreement()
        details.extend(lines)
        rows.append(Row("samples + peer: replay pass agrees with recording (away from edges)",
                        100.0 * a / c if c else float("nan"), "% claims", target="100 %"))
        rows.append(Row("samples + peer: claims compared / near a band edge", float(c),
                        f"claims ({near} near an edge)"))
    rows.append(Row("wall time", time.perf_counter() - t_all, "s", higher_is_better=False))
    world_txt = f", world={world}, rotors per {rotors}" if world else ""
    print_table(f"replay prediction ({n_veh} vehicles, cases {','.join(cases)}, "
                f"n={n or 'auto'}{world_txt})", rows)
    for line in details:
        print("  " + line)

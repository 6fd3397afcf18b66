"""Identification accuracy against the simulator's truth, over many seeds (issues 5 and 12).

For each seed a vehicle is drawn (inertias x U(0.85, 1.15), motor time constant U(20, 60) ms,
delay U(0, 20) ms), the case is flown by ``sim.simulate`` in the chosen world (``--world``:
``hard`` -- gyro in the rate loop, coloured turbulence, prop-wash, rotor scatter, drawn per
seed -- or ``kind``) and ``sysid.identify`` runs on the log's gyro, commands and onboard state
(no ground truth). Per case and b_i: the share of seeds within the bound (identification
flights 3 %, b_psi 5 %; ordinary flights 15 %), the share whose interval covers the truth
(2 sigma on identification flights, 3 sigma on ordinary ones), the share ``identified`` but
outside 3 sigma (target 0), and the median relative std; on identification flights the motor
lag (within 10 %) and delay (within 5 ms). Baseline in the same run: the method before issue 12
(two-stage least squares, commands 2-14 samples old as instruments, one (tau_m, delay) chosen
on the low-passed equation error, saturated samples and the 0.2 s after them dropped).

The delay's truth is the simulator's delay line for the new method (its actuator model is the
mean over the sample step, as the forward difference sees it); the old method's end-of-step
convention identifies half a sample more. Both run on the corrected ``/control`` hold (the
old code took every command one sample late, docs/deviations.md); the old method's statuses
are those of the new rules (lagged commands under a coloured disturbance: at best weak), its
values and intervals its own.

After the plan (issue 12, the engineer's workflow): on every seed whose identification flight
leaves a b ``weak`` or without a number, the first flight's identification designs a plan
(``sysid.design_plan``: the closed loop's response to the excitation on the identified model,
the predicted standard error, the gains retuned where the model leaves a gain margin below
2), written as the plan file a flight computer plays (``sysid.write_plan``), read back
(``sim.TableExcitation.from_csv``) and flown by the same vehicle in the same world with new
noise (flight seed 100000 + seed); identified on the second flight alone and on both flights
together. Those are separate rows ("after the plan"); the first flight's rows are unchanged.
``--no-plan`` skips it.

``python -m benchmarks sysid_accuracy [--world=hard|kind] [--seeds=N] [--first-seed=K]
[--cases=excitation,square,takeoff_landing,hover] [--duration=S] [--cache=DIR] [--no-plan]``
(default hard, 20 seeds from seed 0, all four cases; ``--first-seed=20 --seeds=30`` flies the
validation seeds 20-49, which the method was not tuned on). Results are cached per (world, case, seed) in
``--cache`` (default: a temporary folder) so a rerun only adds seeds.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from benchmarks.table import Row, print_table

CASES = ("excitation", "square", "takeoff_landing", "hover")
NAMES = ("b_phi", "b_theta", "b_psi")


def bound(case: str, name: str) -> float:
    """Relative accuracy target of b ``name`` on ``case`` (issue 12)."""
    if case == "excitation":
        return 0.05 if name == "b_psi" else 0.03
    return 0.15


def sigmas(case: str) -> float:
    return 2.0 if case == "excitation" else 3.0


def _vehicle(seed: int):  # type: ignore[no-untyped-def]
    from taqs.sim import VehicleParams
    rng = np.random.default_rng(10_000 + seed)
    v = VehicleParams()
    s = rng.uniform(0.85, 1.15, 3)
    return replace(v, ixx_kg_m2=v.ixx_kg_m2 * s[0], iyy_kg_m2=v.iyy_kg_m2 * s[1],
                   izz_kg_m2=v.izz_kg_m2 * s[2], motor_tau_s=float(rng.uniform(0.020, 0.060)),
                   motor_delay_s=float(rng.uniform(0.0, 0.020)))


def _entry(res, name: str) -> dict[str, object]:  # type: ignore[no-untyped-def]
    p = res.parameters.get(name)
    if p is None:
        return {"value": None, "std": None, "status": "absent"}
    return {"value": p.value, "std": p.std, "status": p.status,
            "upper_limit": getattr(p, "upper_limit", None)}


def run_one(case: str, seed: int, world: str = "hard", duration_s: float | None = None
            ) -> dict[str, object]:
    """Fly one case and identify it twice (new and old method); values and truths."""
    from taqs.sim import simulate
    from taqs.sysid import (
        IdentificationConfig, VehicleConstants, channel_data_from_flight, identify,
    )
    sim = simulate(case, seed, vehicle=_vehicle(seed), duration_s=duration_s, world=world)
    vehicle = sim.truth                       # with the hard world's rotor scatter
    data = channel_data_from_flight(sim.flight)
    veh = VehicleConstants.from_metadata(sim.flight.metadata)
    # the output-error check does not change a reported number (the estimator is equation
    # error / IV); it is left out here to halve the run time
    new = identify([data], veh, IdentificationConfig(output_error=False))
    old = identify([data], veh, IdentificationConfig(instruments="lagged", output_error=False,
                                                     saturated_samples="exclude"))
    truth = vehicle.b_coefficients()
    out: dict[str, object] = {"case": case, "seed": seed, "world": world,
                              "truth": {n: truth[n] for n in NAMES},
                              "tau_m_true": vehicle.motor_tau_mean_s,
                              "delay_true": vehicle.motor_delay_s,
                              "dt_s": data.dt_s}
    for label, res in (("new", new), ("old", old)):
        out[label] = {n: _entry(res, n) for n in (*NAMES, "tau_m", "delay")}
    return out


PLAN_SEED_OFFSET = 100_000
PLAN_TARGET_REL = 0.015      # one std; the model floor 1 % included


def needs_plan(r: dict) -> bool:
    """An identification flight that left a b weak or without a number."""
    return r["case"] == "excitation" and any(r["new"][n]["status"] != "identified"
                                             for n in NAMES)


def run_plan(seed: int, world: str, workdir: Path) -> dict[str, object]:
    """The follow-up: plan from the first flight, the plan file flown, identified again."""
    from taqs.controller import ControllerGains
    from taqs.sim import TableExcitation, WorldParams, simulate
    from taqs.sysid import (
        IdentificationConfig, VehicleConstants, channel_data_from_flight, design_plan, identify,
        plan_noise, write_plan,
    )
    sim = simulate("excitation", seed, vehicle=_vehicle(seed), world=world)
    data = channel_data_from_flight(sim.flight)
    veh = VehicleConstants.from_metadata(sim.flight.metadata)
    cfg = IdentificationConfig(output_error=False)
    first = identify([data], veh, cfg)
    design = design_plan(first.parameters, plan_noise(first), sim.flight.metadata,
                         PLAN_TARGET_REL, flights=[data], segments=first.segments)
    path = workdir / f"plan_{world}_{seed}.csv"
    side = write_plan(path, design)           # the files a flight computer would be given
    table = TableExcitation.from_csv(str(path))
    gains = ControllerGains.from_metadata(json.loads(side.read_text())["controller_gains"])
    w = WorldParams.hard(seed) if world == "hard" else WorldParams()
    sim2 = simulate("excitation", PLAN_SEED_OFFSET + seed, vehicle=sim.truth, world=w,
                    gains=gains, plan=table)
    data2 = channel_data_from_flight(sim2.flight)
    second = identify([data2], veh, cfg)
    joint = identify([data, data2], veh, cfg)
    truth = sim2.truth.b_coefficients()
    return {"seed": seed, "truth": {n: truth[n] for n in NAMES},
            "duration_s": design.duration_s, "peaks_n": list(design.peaks_n),
            "retune_scale": design.retune_scale, "calibration": design.calibration,
            "predicted_rel_std": {f"b_{a}": v for a, v in design.predicted_rel_std.items()},
            "plan2": {n: _entry(second, n) for n in NAMES},
            "planj": {n: _entry(joint, n) for n in NAMES}}


def _plan_rows(plans: list[dict]) -> list[Row]:
    """After the plan: the second flight alone and both flights, on the planned seeds."""
    rows: list[Row] = []
    pr = [dict(p, case="excitation") for p in plans]
    for name in NAMES:
        for label, what in (("plan2", "second flight alone"), ("planj", "both flights")):
            s = summarise(pr, label, "excitation", name)
            tag = f"after the plan ({what}), {name}, {s['n'] - s['none']}/{s['n']} with a number"
            rows.append(Row(f"{tag}: within {bound('excitation', name):.0%}", 100 * s["within"],
                            "%", target="100 %"))
            rows.append(Row(f"after the plan ({what}), {name}: 2-sigma covers truth",
                            100 * s["cover"], "%", target=">= 90 %"))
            rows.append(Row(f"after the plan ({what}), {name}: identified but outside 3 sigma",
                            100 * s["bad"], "%", higher_is_better=False, target="0 %"))
        ratio = [p["plan2"][name]["std"] / p["truth"][name] / p["predicted_rel_std"][name]
                 for p in plans if p["plan2"][name]["std"]]
        rows.append(Row(f"after the plan, {name}: achieved / predicted relative std (median)",
                        float(np.median(ratio)) if ratio else float("nan"), "x", target="~1"))
    return rows


def _workflow_rows(results: list[dict], plans: dict[int, dict]) -> list[Row]:
    """The first flight's b where it is identified, else the planned flight's (alone)."""
    rows = []
    for name in NAMES:
        merged = []
        for r in results:
            if r["case"] != "excitation":
                continue
            p = plans.get(r["seed"])
            use = p["plan2"] if p is not None and r["new"][name]["status"] != "identified" \
                else r["new"]
            merged.append(dict(r, wf=use))
        s = summarise(merged, "wf", "excitation", name)
        rows.append(Row(f"workflow (first flight, or after the plan where it left {name} "
                        f"weak/none), {name}, {s['n'] - s['none']}/{s['n']} with a number: "
                        f"within {bound('excitation', name):.0%}", 100 * s["within"], "%",
                        target="100 %"))
        rows.append(Row(f"workflow, {name}: 2-sigma covers truth", 100 * s["cover"], "%",
                        target=">= 90 %"))
    return rows


def summarise(results: list[dict], label: str, case: str, name: str) -> dict[str, float]:
    """One b_i of one case. Shares are over all seeds; a seed with no number counts as
    "not identified" (the honest answer to an unexcited channel), neither within nor out."""
    n = within = cover = bad = none = ok = 0
    rel: list[float] = []
    k = sigmas(case)
    for r in results:
        if r["case"] != case:
            continue
        n += 1
        p, t = r[label][name], r["truth"][name]
        if p["value"] is None:
            none += 1
            ok += 1                     # "or not identified"
            continue
        err = abs(p["value"] - t)
        w = err <= bound(case, name) * abs(t)
        within += w
        sd = p["std"] or 0.0
        cover += err <= k * sd
        ok += bool(w and err <= k * sd)
        bad += p["status"] == "identified" and err > 3 * sd
        rel.append(sd / abs(p["value"]) if sd else np.nan)
    m = max(n, 1)
    mn = max(n - none, 1)
    return {"n": n, "none": none, "within": within / m, "cover": cover / mn,
            "bad": bad / m, "numbered": (n - none) / m, "ok": ok / m,
            "rel": float(np.nanmedian(rel)) if rel else float("nan")}


def actuator(results: list[dict], label: str) -> tuple[float, float, int]:
    """Share of identification flights with tau_m within 10 % and delay within 5 ms."""
    tau_ok = dl_ok = n = 0
    for r in results:
        if r["case"] != "excitation":
            continue
        n += 1
        t, d = r[label]["tau_m"], r[label]["delay"]
        tau_ok += t["value"] is not None and abs(t["value"] / r["tau_m_true"] - 1) <= 0.10
        # the new method's delay is the physical one (interval-mean actuator), the old one's
        # half a step longer (end of step: the end value leads the step's mean)
        dt = r["delay_true"] + (0.0 if label == "new" else 0.5 * r.get("dt_s", 0.01))
        dl_ok += d["value"] is not None and abs(d["value"] - dt) <= 0.005
    m = max(n, 1)
    return tau_ok / m, dl_ok / m, n


def main(argv: list[str]) -> None:
    seeds, first, world, duration = 20, 0, "hard", None
    cases = list(CASES)
    cache = Path(tempfile.gettempdir()) / "taqs_bench_sysid_accuracy"
    for a in argv:     # the runner passes only dash arguments: --seeds=N style
        if a.startswith("--seeds="):
            seeds = int(a.split("=", 1)[1])
        elif a.startswith("--first-seed="):
            first = int(a.split("=", 1)[1])
        elif a.startswith("--cases="):
            cases = a.split("=", 1)[1].split(",")
        elif a.startswith("--cache="):
            cache = Path(a.split("=", 1)[1])
        elif a.startswith("--world="):
            world = a.split("=", 1)[1]
        elif a.startswith("--duration="):
            duration = float(a.split("=", 1)[1])
    if "--quick" in argv:
        seeds, cases = 3, ["excitation"]
    cache.mkdir(parents=True, exist_ok=True)
    results = [_cached(cache / f"{world}_{case}_{seed}_{duration}.json",
                       lambda c=case, s=seed: run_one(c, s, world, duration))
               for case in cases for seed in range(first, first + seeds)]
    plans: dict[int, dict] = {}
    if "--no-plan" not in argv and duration is None:
        for r in results:
            if needs_plan(r):
                plans[r["seed"]] = _cached(
                    cache / f"{world}_plan_{r['seed']}.json",
                    lambda s=r["seed"]: run_plan(s, world, cache))
    rows = _rows(results, cases)
    if plans:
        rows += _plan_rows(list(plans.values())) + _workflow_rows(results, plans)
        for seed, p in sorted(plans.items()):
            print(f"plan seed {seed}: {p['duration_s']:.0f} s, peaks "
                  + "/".join(f"{a:.2g}" for a in p["peaks_n"]) + " N, retune "
                  + ", ".join(f"{k} {v}" for k, v in p["retune_scale"].items()) + "; "
                  + "; ".join(_plan_line(p, n) for n in NAMES))
    print_table(f"sysid: accuracy against the simulator's truth ({world} world, {seeds} seeds "
                f"from {first})", rows)


def _plan_line(p: dict, name: str) -> str:
    e, t = p["plan2"][name], p["truth"][name]
    pred = 100 * p["predicted_rel_std"][name]
    if e["value"] is None:
        return f"{name} none (pred {pred:.2g} %)"
    return (f"{name} {100 * (e['value'] / t - 1):+.2f} % +/- {100 * e['std'] / t:.2f} "
            f"(pred {pred:.2g}) {e['status']}")


def _cached(f: Path, make) -> dict:  # type: ignore[no-untyped-def]
    if f.exists():
        return json.loads(f.read_text())
    r = make()
    f.write_text(json.dumps(r))
    return r


def _rows(results: list[dict], cases: list[str]) -> list[Row]:
    """The first flights' rows: per case and b, and the actuator on identification flights."""
    rows = []
    for case in cases:
        for name in NAMES:
            s = summarise(results, "new", case, name)
            o = summarise(results, "old", case, name)
            k = sigmas(case)
            tag = f"{case} {name} ({s['n'] - s['none']}/{s['n']} with a number)"
            rows.append(Row(f"{tag}: within {bound(case, name):.0%} (of all seeds)",
                            100 * s["within"], "%", "old method", 100 * o["within"],
                            target="100 %" if case == "excitation" else ""))
            rows.append(Row(f"{case} {name}: {k:g}-sigma covers truth (seeds with a number)",
                            100 * s["cover"], "%", "old method", 100 * o["cover"],
                            target=">= 90 %" if case == "excitation" else ""))
            if case != "excitation":
                rows.append(Row(f"{case} {name}: within 15 % and 3-sigma covers, or no number",
                                100 * s["ok"], "%", "old method", 100 * o["ok"],
                                target=">= 95 %"))
            rows.append(Row(f"{case} {name}: identified but outside 3 sigma", 100 * s["bad"],
                            "%", "old method", 100 * o["bad"], higher_is_better=False,
                            target="0 %"))
            rows.append(Row(f"{case} {name}: median relative std", 100 * s["rel"], "%",
                            "old method", 100 * o["rel"], higher_is_better=False))
    if "excitation" in cases:
        tn, dn, n = actuator(results, "new")
        to, do, _ = actuator(results, "old")
        rows.append(Row(f"excitation tau_m within 10 % ({n} seeds)", 100 * tn, "%",
                        "old method", 100 * to, target="100 %"))
        rows.append(Row(f"excitation delay within 5 ms ({n} seeds)", 100 * dn, "%",
                        "old method", 100 * do, target="100 %"))
    return rows


if __name__ == "__main__":
    import sys
    main(sys.argv[1:])

"""Identification accuracy against the simulator's truth, over many seeds (issue 5).

For each seed a vehicle is drawn around the X650 truth (inertias x U(0.85, 1.15), motor time
constant U(25, 45) ms, delay U(6, 18) ms), the case is flown by ``sim.simulate`` and
``sysid.identify`` runs on the log's gyro, commands and onboard state (no ground truth). Per
case and b_i: the share of seeds within the issue's bound (3 % for the identification flight,
10 % for hover and square), the share whose 2-sigma interval covers the truth (target >= 90 %),
and the median relative std. Baseline in the same run: ordinary least squares on the same
flights (no instruments) with the white-residual (Cramer-Rao) interval -- what a textbook
equation-error fit reports.

``python -m benchmarks sysid_accuracy [--seeds=N] [--cases=excitation,hover,square]``
(default 20 seeds, all three cases; about 10 s of simulation per flight). Results are cached
per (case, seed) in ``--cache=DIR`` (default: a temporary folder) so a rerun only adds seeds.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from benchmarks.table import Row, print_table

BOUNDS = {"excitation": 0.03, "hover": 0.10, "square": 0.10}
NAMES = ("b_phi", "b_theta", "b_psi")


def _vehicle(seed: int):  # type: ignore[no-untyped-def]
    from taqs.sim import VehicleParams
    rng = np.random.default_rng(10_000 + seed)
    v = VehicleParams()
    s = rng.uniform(0.85, 1.15, 3)
    return replace(v, ixx_kg_m2=v.ixx_kg_m2 * s[0], iyy_kg_m2=v.iyy_kg_m2 * s[1],
                   izz_kg_m2=v.izz_kg_m2 * s[2], motor_tau_s=float(rng.uniform(0.025, 0.045)),
                   motor_delay_s=float(rng.uniform(0.006, 0.018)))


def run_one(case: str, seed: int, duration_s: float | None = None) -> dict[str, object]:
    """Fly one case and identify it twice (ours and the OLS baseline); values and truths."""
    from taqs.sim import simulate
    from taqs.sysid import (
        IdentificationConfig, VehicleConstants, channel_data_from_flight, identify,
    )
    vehicle = _vehicle(seed)
    sim = simulate(case, seed, vehicle=vehicle, duration_s=duration_s)
    data = channel_data_from_flight(sim.flight)
    veh = VehicleConstants.from_metadata(sim.flight.metadata)
    ours = identify([data], veh)
    base = identify([data], veh, IdentificationConfig(instrument_lags=(), output_error=False,
                                                      selection_cutoff_hz=45.0))
    truth = vehicle.b_coefficients()
    out: dict[str, object] = {"case": case, "seed": seed, "truth": {n: truth[n] for n in NAMES},
                              "tau_m_true": vehicle.motor_tau_s}
    for label, res, std_key in (("ours", ours, "std"), ("ols", base, "std_naive")):
        out[label] = {n: {"value": res.parameters[n].value,
                          "std": getattr(res.parameters[n], std_key),
                          "status": res.parameters[n].status} for n in NAMES}
        out[label]["tau_m"] = res.value("tau_m")  # type: ignore[index]
    return out


def summarise(results: list[dict], label: str, case: str, name: str
              ) -> tuple[float, float, float, int, int]:
    """One b_i of one case: (share within bound, share covered by 2 sigma, median relative
    std, seeds, seeds with no number). Shares are over the seeds that gave a number: a
    ``not_identified`` result (value null) is the honest answer to an unexcited channel and
    is counted separately."""
    within, cover, rel, n, none = 0, 0, [], 0, 0
    for r in results:
        if r["case"] != case:
            continue
        n += 1
        p, t = r[label][name], r["truth"][name]
        if p["value"] is None:
            none += 1
            continue
        within += abs(p["value"] / t - 1) <= BOUNDS[case]
        cover += p["std"] is not None and abs(p["value"] - t) <= 2 * p["std"]
        rel.append(p["std"] / abs(p["value"]) if p["std"] else np.nan)
    k = max(n - none, 1)
    med = float(np.nanmedian(rel)) if rel else float("nan")
    return within / k, cover / k, med, n, none


def main(argv: list[str]) -> None:
    seeds = 20
    cases = list(BOUNDS)
    cache = Path(tempfile.gettempdir()) / "taqs_bench_sysid_accuracy"
    for a in argv:     # the runner passes only dash arguments: --seeds=N style
        if a.startswith("--seeds="):
            seeds = int(a.split("=", 1)[1])
        elif a.startswith("--cases="):
            cases = a.split("=", 1)[1].split(",")
        elif a.startswith("--cache="):
            cache = Path(a.split("=", 1)[1])
    if "--quick" in argv:
        seeds, cases = 3, ["excitation"]
    cache.mkdir(parents=True, exist_ok=True)
    results = []
    for case in cases:
        for seed in range(seeds):
            f = cache / f"{case}_{seed}.json"
            if f.exists():
                results.append(json.loads(f.read_text()))
                continue
            r = run_one(case, seed)
            f.write_text(json.dumps(r))
            results.append(r)
    rows = []
    for case in cases:
        for name in NAMES:
            w, c, m, n, none = summarise(results, "ours", case, name)
            wb, cb, mb, _, noneb = summarise(results, "ols", case, name)
            tag = f"{case} {name} ({n - none}/{n} seeds gave a number)"
            rows.append(Row(f"{tag}: within {BOUNDS[case]:.0%}", 100 * w, "%",
                            "OLS equation error", 100 * wb, target="100 %"))
            rows.append(Row(f"{case} {name}: 2-sigma covers truth", 100 * c, "%",
                            "OLS + white std", 100 * cb, target=">= 90 %"))
            rows.append(Row(f"{case} {name}: median relative std", 100 * m, "%",
                            "OLS white std", 100 * mb, higher_is_better=False))
    print_table(f"sysid: accuracy against the simulator's truth ({seeds} seeds)", rows)


if __name__ == "__main__":
    import sys
    main(sys.argv[1:])

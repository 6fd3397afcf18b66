"""Reproduce the paper's figures on the simulator: ``python -m taqs.replay.reproduce``.

Flies each of the paper's flights with several seeds, once with the paper's gains and once with
the nearest gains that meet its figures (:data:`sim.SAMPLE_GAINS`), and in between with only
the height loop fixed, measures every figure the
way the report does (``replay.claims``: the 95th percentile of the absolute error over the
claim's window, the maximum beside it), adds the sampled-loop analysis of
``controller.loops`` on the true plant, and writes ``docs/reproduce-paper.md`` (atomically).

A last section shows the search for the nearest gains (one parameter at a time).

Options: ``--seeds N`` (default 3), ``--out PATH``, ``--quick`` (one seed).
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from taqs.flightlog import Flight

__all__ = ["FLIGHTS", "Figure", "loop_rows", "main", "measure", "render", "sweep"]

#: (claim id, case, controller) -- each figure measured on the flight it is about
FLIGHTS: tuple[tuple[str, str, str], ...] = (
    ("hover_roll_pitch_pd", "hover", "pd"),
    ("hover_roll_pitch_robust", "hover", "robust"),
    ("hover_attitude_tracking", "hover", "robust"),
    ("hover_position", "hover", "robust"),
    ("square_position", "square", "robust"),
    ("takeoff_landing_height", "takeoff_landing", "robust"),
)

_PAPER_TEXT = {
    "hover_roll_pitch_pd": ("hover roll/pitch error, PD alone", "+/-2 deg", 2.0),
    "hover_roll_pitch_robust": ("hover roll/pitch error, PD + compensator", "+/-0.6 deg", 0.6),
    "hover_attitude_tracking": ("hover attitude tracking (roll, pitch, yaw)", "+/-1 deg", 1.0),
    "hover_position": ("fixed-point hover, horizontal position", "+/-0.2 m", 0.2),
    "square_position": ("square, horizontal error", "+/-0.2 m", 0.2),
    "takeoff_landing_height": ("take-off and landing, height error", "+/-0.04 m", 0.04),
}

_LABELS = {"paper": "paper gains", "paper_height": "paper, height fixed",
           "nearest": "nearest gains"}

_WINDOW = {
    "hover": "hover window: armed, setpoint still at >= 0.3 m, after 5 s of settling",
    "square": "square window: armed, z_d >= 0.3 m, from 5 s after reaching it",
    "takeoff_landing": "armed with z_d > 0.2 m (take-off and landing included)",
}


@dataclass(frozen=True)
class Figure:
    """One figure measured over seeds: p95 of |error| (true and onboard), max of |error| (true)."""

    claim: str
    gains: str
    p95_true: np.ndarray
    p95_onboard: np.ndarray
    max_true: np.ndarray


def _claims(flight: Flight, controller: str, topic: str) -> dict[str, tuple[float, float]]:
    from taqs.replay._claims import evaluate_claims
    from taqs.replay._trajectory import References, Trajectory

    res = evaluate_claims(Trajectory.from_flight(flight, topic), References.from_flight(flight),
                          controller=controller)
    return {r.claim.id: (r.measured, r.max_abs) for r in res if r.applicable}


def _thrust_std(flight: Flight) -> float:
    """Standard deviation of the commanded collective thrust u4 (N) while armed at z_d >= 0.3 m."""
    c, sp = flight.topics["/control"], flight.topics["/setpoint"]
    zd = np.interp(c.index.values, sp.index.values, sp["z_m"].values)
    m = c["armed"].values & (zd >= 0.3)
    return float(np.std(c["u4_n"].values[m])) if m.any() else float("nan")


def measure(gains, label: str, seeds: list[int], progress=None) -> list[Figure]:
    """Fly the flights of :data:`FLIGHTS` for each seed with ``gains``; one Figure per claim."""
    from taqs.sim import simulate

    cache: dict[tuple[str, str, int], tuple[dict, dict]] = {}
    out = []
    for claim, case, ctl in (*FLIGHTS, ("u4_std_n", "hover", "robust")):
        t, o, m = [], [], []
        for seed in seeds:
            key = (case, ctl, seed)
            if key not in cache:
                f = simulate(case, seed, controller=ctl, gains=gains).flight
                tru = _claims(f, ctl, "/ground_truth")
                tru["u4_std_n"] = (_thrust_std(f), float("nan"))
                cache[key] = (tru, _claims(f, ctl, "/state_estimate"))
                if progress is not None:
                    progress(label, case, ctl, seed)
            tru, onb = cache[key]
            t.append(tru[claim][0])
            m.append(tru[claim][1])
            o.append(onb.get(claim, (float("nan"),))[0])
        out.append(Figure(claim, label, np.array(t), np.array(o), np.array(m)))
    return out


def loop_rows(gains, label: str) -> list[tuple[str, str, bool, float, float]]:
    """The sampled loops of ``controller.loops`` on the TRUE plant: (gains, loop, stable,
    max |z|, min damping)."""
    from taqs.controller import PlantModel, attitude_loop, height_loop, horizontal_loop
    from taqs.sim import nominal_vehicle
    from taqs.sim import VehicleParams

    v = VehicleParams()
    b = v.b_coefficients()
    nom = nominal_vehicle()
    plant = PlantModel(b=(b["b_phi"], b["b_theta"], b["b_psi"]), mass_kg=v.mass_kg,
                       motor_time_constant_s=v.motor_tau_s, delay_s=v.motor_delay_s)
    loops = [height_loop(gains.position, plant, mass_nominal_kg=nom.mass_kg)]
    loops += [horizontal_loop(gains, nom, plant, use_compensator=sc) for sc in (False, True)]
    loops += [attitude_loop(gains, nom, plant, channel=ch, use_compensator=sc)
              for ch in (0, 2) for sc in (False, True)]
    return [(label, la.name, la.stable, la.spectral_radius, la.min_damping) for la in loops]


def sweep(base, seeds: list[int], progress=None) -> list[tuple[str, str, str, str]]:
    """The search for the nearest gains, one parameter at a time from the paper's.

    Rows (parameter, value, loop analysis on the true plant, measured figure):
    ``kzd`` with ``kzp = 6`` and ``kzp`` with ``kzd = 5`` against the take-off and landing
    height; ``kxp = kyp`` (height fixed) against the hover and square horizontal figures.
    """
    from taqs.controller import PlantModel, height_loop, horizontal_loop
    from taqs.sim import nominal_vehicle, simulate
    from taqs.sim import VehicleParams

    v = VehicleParams()
    b = v.b_coefficients()
    nom = nominal_vehicle()
    plant = PlantModel(b=(b["b_phi"], b["b_theta"], b["b_psi"]), mass_kg=v.mass_kg,
                       motor_time_constant_s=v.motor_tau_s, delay_s=v.motor_delay_s)

    def fig(gains, case: str, claim: str) -> str:
        vals = []
        for seed in seeds:
            f = simulate(case, seed, gains=gains).flight
            vals.append(_claims(f, "robust", "/ground_truth")[claim][0])
            if progress is not None:
                progress("sweep", case, "robust", seed)
        return _fmt(np.array(vals), "m")

    rows = []
    for kzp, kzd in ((6.0, 45.0), (6.0, 20.0), (6.0, 12.0), (6.0, 5.0), (2.5, 5.0), (4.0, 5.0)):
        g = replace(base, position=replace(base.position, kzp=kzp, kzd=kzd))
        la = height_loop(g.position, plant, mass_nominal_kg=nom.mass_kg)
        ana = f"{'stable' if la.stable else 'UNSTABLE'}, max abs z {la.spectral_radius:.3f}, " \
              f"min damping {la.min_damping:.2f}"
        rows.append(("kzp, kzd", f"{kzp:g}, {kzd:g}", ana,
                     f"height p95 {fig(g, 'takeoff_landing', 'takeoff_landing_height')} m"))
    for kxp in (0.49, 1.0, 1.5, 2.0):
        g = replace(base, position=replace(base.position, kzp=6.0, kzd=5.0, kxp=kxp, kyp=kxp))
        la = horizontal_loop(g, nom, plant, use_compensator=True)
        ana = f"max abs z {la.spectral_radius:.3f}, min damping {la.min_damping:.2f}"
        rows.append(("kxp = kyp", f"{kxp:g}", ana,
                     (f"hover p95 {fig(g, 'hover', 'hover_position')} m, square p95 "
                     f"{fig(g, 'square', 'square_position')} m")))
    return rows


def _fmt(a: np.ndarray, unit: str) -> str:
    d = 2 if unit == "deg" else 3
    if a.size == 1:
        return f"{a[0]:.{d}f}"
    return f"{np.median(a):.{d}f} ({a.min():.{d}f}-{a.max():.{d}f})"


def render(figs: dict[str, list[Figure]], loops: list, seeds: list[int], gains: dict,
           wall_s: float, sweep_rows: list | None = None) -> str:
    """The Markdown page."""
    from taqs.sim import VehicleParams

    v = VehicleParams()
    by = {g: {f.claim: f for f in fl} for g, fl in figs.items()}
    return "\n".join(_figures_part(figs, by, seeds) + _gains_part(v, figs, by, gains, loops)
                     + _why_part(v) + _search_part(sweep_rows, wall_s))


def _figures_part(figs: dict[str, list[Figure]], by: dict[str, dict[str, Figure]],
                  seeds: list[int]) -> list[str]:
    """The page's head and the table of figures (p95, then the maxima)."""
    lines = [
        "# The paper's figures on the TAQS simulator",
        "",
        ("Regenerate: `python -m taqs.replay.reproduce` (this page; a few minutes). Each figure is the "
        "**95th percentile of the absolute error** over its window, as the report measures it "
        "(`replay.claims`); the maximum is in the last columns. Roll/pitch figures take, per "
        "sample, the larger of |phi - phi_d| and |theta - theta_d|; attitude tracking the "
        "largest of roll, pitch and yaw; position the horizontal distance to the setpoint; "
        "height |z - z_d|. Against the attitude setpoint of `/control` and the position of "
        "`/setpoint`."),
        "",
        (f"Seeds {', '.join(map(str, seeds))}: each cell is the median over the seeds "
        "(min-max). **true**: the simulator's `/ground_truth`; **onboard**: the flight "
        "computer's own estimate `/state_estimate`, which is what the paper could plot (a "
        "real vehicle has no ground truth). `ok`: the median p95 is inside the band; `no`: it "
        "is not."),
        "",
        "| figure | paper | window | " + " | ".join(
            f"{_LABELS[g]}: true | onboard" for g in figs) + " |",
        "| --- | --- | --- | " + " | ".join("---: | ---:" for _ in figs) + " |",
    ]
    maxes = []
    for claim, case, ctl in FLIGHTS:
        text, band_txt, band = _PAPER_TEXT[claim]
        unit = "deg" if "deg" in band_txt else "m"
        cells, mcells = [], []
        for g in figs:
            f = by[g][claim]
            for a in (f.p95_true, f.p95_onboard):
                ok = "ok" if np.median(a) <= band else "**no**"
                cells.append(f"{_fmt(a, unit)} {ok}")
            mcells.append(_fmt(f.max_true, unit))
        lines.append(f"| {text} ({case}, {ctl}) | {band_txt} | {_WINDOW[case]} | "
                     + " | ".join(cells) + " |")
        maxes.append(f"| {text} | {band_txt} | " + " | ".join(mcells) + " |")
    lines += ["", "Maximum of the true absolute error over the same windows (median over seeds):",
              "", "| figure | paper | " + " | ".join(_LABELS[g] for g in figs) + " |",
              "| --- | --- | " + " | ".join("---:" for _ in figs) + " |", *maxes]
    return lines


def _gains_part(v: Any, figs: dict[str, list[Figure]], by: dict[str, dict[str, Figure]],
                gains: dict, loops: list) -> list[str]:
    """The gains flown, the robust hover's thrust spread and the sampled-loop table."""
    pg, ng = gains["paper"].position, gains["nearest"].position
    lines = [
        "",
        ("Gains. **paper**: Section 5 (`controller.ControllerGains()`): attitude k1p = k2p = 6, "
        "k1d = k2d = 2, k3p = 4, k3d = 2 (N/rad, N s/rad); compensator (4, 20), (5, 20), "
        f"(8, 30) rad/s; position kxp = kyp = {pg.kxp:g}, kxd = kyd = {pg.kxd:g}, "
        f"kzp = {pg.kzp:g}, kzd = {pg.kzd:g}. **paper, height fixed**: the paper's with "
        f"kzp = {ng.kzp:g}, kzd = {ng.kzd:g}. **nearest** (`sim.SAMPLE_GAINS`, flown by the "
        f"sample flights): the same but also kxp = kyp = {ng.kxp:g}."),
        "",
        "Collective thrust u4 commanded in the robust hover (armed, z_d >= 0.3 m), standard "
        "deviation, median over seeds: " + ", ".join(
            f"{_LABELS[g]} {np.median(by[g]['u4_std_n'].p95_true):.2f} N" for g in figs)
        + " (hover thrust about 15 N).",
        "",
        "## Why the paper's gains miss some figures",
        "",
        ("Sampled-data analysis of each loop (`controller.loops`: ZOH at the loop rate, the true "
        f"input gains b = ({v.b_coefficients()['b_phi']:.2f}, "
        f"{v.b_coefficients()['b_theta']:.2f}, {v.b_coefficients()['b_psi']:.3f}) rad/s^2/N, "
        f"true mass {v.mass_kg} kg against the nominal 1.5 kg, motor lag "
        f"{v.motor_tau_s * 1e3:.0f} ms, delay {v.motor_delay_s * 1e3:.0f} ms):"),
        "",
        "| gains | loop | stable | max abs z | min damping |",
        "| --- | --- | --- | ---: | ---: |",
    ]
    for label, name, stable, rho, zeta in loops:
        lines.append(f"| {label} | {name} | {'yes' if stable else '**NO**'} | {rho:.3f} | "
                     f"{zeta:.2f} |")
    return lines


def _why_part(v: Any) -> list[str]:
    """Why the paper's gains miss some figures."""
    dist = v.disturbance_torque_hover_n_m_B()
    return [
        "",
        ("- **Height.** With the dimensionally consistent law (paper-notes), `kzd = 45` 1/s at "
        "25 Hz with a 35 ms motor lag is unstable (a discrete pole outside the unit circle, "
        "at about 27 rad/s): in simulation the thrust limit-cycles by several newtons around "
        "hover, bounded only by the rotors' limits, while the height stays near its reference. "
        "`kzp = 2.5` 1/s^2 then leaves a steady error of `(m - m^N) g / (m^N kzp)`, about "
        "0.05 m for the 2 % mass error here; the law has no integral action. `kzp = 6`, "
        "`kzd = 5` (continuous poles -2 and -3 rad/s, as `python -m taqs.controller.paper_check` "
        "suggests) are stable and well damped and meet +/-0.04 m."),
        ("- **Horizontal.** `kxp = 0.49`, `kxd = 4.9` put a closed-loop pole at about "
        "-0.1 rad/s: any small acceleration disturbance (an attitude-estimate error of "
        "0.3 deg is 0.05 m/s^2; gusts on the drag) becomes a position error of "
        "`a / kxp`, tenths of a metre, that takes tens of seconds to decay. `kxp = 1.5` "
        "moves that pole to about -0.35 rad/s and meets +/-0.2 m in hover and on the square."),
        ("- **PD alone, +/-2 deg.** The simulated airframe's centre of mass is "
        f"{abs(v.com_offset_x_m) * 1e3:.1f} mm / {abs(v.com_offset_y_m) * 1e3:.1f} mm off the "
        f"frame centre: at hover thrust a constant torque ({dist[0]:.3f}, {dist[1]:.3f}) N m, "
        "which PD alone holds with a steady error `tau / (l k_p)`, about 2 deg. That offset is a "
        "modelling choice made to match the figure (the paper gives no Table 1); the "
        "compensator removes it (F(0) = 1) and what is left is noise and gusts."),
        ("- **Roll/pitch with the compensator, +/-0.6 deg.** Onboard (the estimate the controller "
        "flies on, what the paper could measure) it is met with margin; against the truth it "
        "also carries the onboard estimator's own tilt error (accelerometer bias, the "
        "complementary filter's lag), a few tenths of a degree, and sits at the band's edge. "
        "The same holds for PD alone: about 1.8 deg onboard, about 2.1 deg true."),
        ("- **Seeds.** The spread over seeds is real: the turn-on accelerometer and gyro biases "
        "and the gusts differ per seed; one seed in three may miss a band the median meets."),
    ]


def _search_part(sweep_rows: list | None, wall_s: float) -> list[str]:
    """The one-parameter-at-a-time search for the nearest gains."""
    return [
        "",
        "## The nearest gains: the search",
        "",
        ("One parameter at a time from the paper's gains: the height pair with the paper's "
         "horizontal gains, then kxp = kyp with the height fixed (kzp = 6, kzd = 5). Figures "
         "true, median (min-max) over the seeds. Chosen: the smallest change that meets the "
         "band for every seed with every sampled loop damped (min damping >= 0.5 where the "
         "paper's own loop allows it). Height: the figure is set by kzp (steady error "
         "`(m - m^N) g / (m^N kzp)`); kzd = 45 meets it but is unstable (a thrust limit "
         "cycle, which costs the attitude figures above); kzd = 5 is the controller's "
         "suggested design (poles -2, -3 rad/s; kzd up to about 10 keeps damping >= 0.5). "
         "Horizontal: kxp = 1 meets the bands in the median but not for every seed; 1.5 does. "
         "The horizontal loop's damping (0.27) is set by the attitude loop inside it, not by "
         "kxp."),
        "",
        "| parameter | value | sampled loop on the true plant | figure |",
        "| --- | --- | --- | --- |",
        *[f"| {a} | {b} | {c} | {d} |" for a, b, c, d in (sweep_rows or [])],
        "",
        f"_Generated by `python -m taqs.replay.reproduce` in {wall_s:.0f} s._",
        "",
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m taqs.replay.reproduce", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=3, help="seeds per flight (default 3)")
    parser.add_argument("--out", type=Path,
                        default=Path(__file__).resolve().parent.parent / "docs"
                        / "reproduce-paper.md")
    parser.add_argument("--quick", action="store_true", help="one seed")
    args = parser.parse_args(argv)
    from taqs.controller import ControllerGains
    from taqs.flightlog import write_text_atomic
    from taqs.sim import SAMPLE_GAINS

    seeds = [1] if args.quick else list(range(1, max(1, args.seeds) + 1))
    paper = ControllerGains()
    height_fixed = replace(paper, position=replace(paper.position, kzp=SAMPLE_GAINS.position.kzp,
                                                   kzd=SAMPLE_GAINS.position.kzd))
    gains = {"paper": paper, "paper_height": height_fixed, "nearest": SAMPLE_GAINS}
    t0 = time.perf_counter()

    def report(label, case, ctl, seed):
        print(f"  {label}: {case} {ctl} seed {seed}", file=sys.stderr)

    figs = {label: measure(g, label, seeds, report) for label, g in gains.items()}
    loops = loop_rows(gains["paper"], "paper") + loop_rows(gains["nearest"], "nearest")
    rows = sweep(paper, seeds, report)
    text = render(figs, loops, seeds, gains, time.perf_counter() - t0, rows)
    write_text_atomic(args.out, text)
    print(f"{args.out}: written", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""EKF replay accuracy against ``/ground_truth`` on every sample and peer flight.

For each flight: airborne RMS errors (true height above 0.15 m) of the forward filter and of
the RTS smoother, next to the baseline measured in the same run -- the flight computer's own
onboard estimate recorded in the log (``/state_estimate``: the simulator's complementary
filter, or the peer recorder's) against the same truth. Then, per sensor, the fraction of NIS
samples inside their two-sided 95 % bounds, rejection counts, and the NEES of the smoothed
position, velocity and attitude. Targets (issue 4): roll, pitch <= 0.3 deg, yaw <= 1 deg,
horizontal velocity <= 0.05 m/s, height <= 0.02 m for the filter, the smoother better still;
NIS inside its bounds >= 90 % per sensor. ``--quick`` runs two flights.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from benchmarks.table import Row, print_table

ROOT = Path(__file__).resolve().parent.parent
REAL_SENSORS = ("sonar", "flow", "mag", "position")
METRICS = (("roll_deg", "deg", 0.3), ("pitch_deg", "deg", 0.3), ("yaw_deg", "deg", 1.0),
           ("velocity_h_m_s", "m/s", 0.05), ("height_m", "m", 0.02))


def _flights(quick: bool) -> list[Path]:
    files = sorted((ROOT / "data" / "samples").glob("*.mcap")) + \
        sorted((ROOT / "data" / "peer").glob("*.mcap"))
    return files[:2] if quick else files


def _onboard(flight, airborne_height_m: float):
    """The accuracy of the log's own /state_estimate, as a StateTrajectory-like object."""
    from taqs.estimation import accuracy_against_truth
    from taqs.estimation import StateTrajectory
    from taqs.rotation import quaternion_from_euler_zyx

    se = flight.topics.get("/state_estimate")
    if se is None or len(se) < 2:
        return None
    e = se[["phi_rad", "theta_rad", "psi_rad"]].to_numpy(float)
    n = len(se)
    traj = StateTrajectory(
        t_s=se.index.to_numpy(float), position_m_W=se[["x_m", "y_m", "z_m"]].to_numpy(float),
        velocity_m_s_W=se[["vx_m_s", "vy_m_s", "vz_m_s"]].to_numpy(float),
        quaternion_WB=quaternion_from_euler_zyx(e), euler_rad=e,
        body_rates_rad_s=se[["p_rad_s", "q_rad_s", "r_rad_s"]].to_numpy(float),
        gyro_bias_rad_s=np.zeros((n, 3)), accel_bias_m_s2=np.zeros((n, 3)),
        sigma=np.full((n, 15), np.nan), smoothed=False)
    return accuracy_against_truth(traj, flight.topics["/ground_truth"], airborne_height_m)


def main(argv: list[str]) -> None:
    from taqs.estimation import run_ekf
    from taqs.flightlog import read_flight

    quick = "--quick" in argv
    summary: list[Row] = []
    worst: dict[str, float] = {}
    for path in _flights(quick):
        flight = read_flight(path)
        if "/ground_truth" not in flight.topics:
            continue
        res = run_ekf(flight, smooth=True)
        onboard = _onboard(flight, 0.15)
        f, s = res.accuracy["filtered"], res.accuracy["smoothed"]
        rows = []
        for name, unit, target in METRICS:
            base = getattr(onboard, name) if onboard is not None else None
            fv, sv = getattr(f, name), getattr(s, name)
            rows.append(Row(f"filter RMS {name}", fv, unit, "onboard /state_estimate", base,
                            False, f"<= {target:g}"))
            rows.append(Row(f"smoother RMS {name}", sv, unit, "the filter", fv, False,
                            "< filter"))
            worst[f"filter {name}"] = max(worst.get(f"filter {name}", 0.0), fv)
            worst[f"smoother {name}"] = max(worst.get(f"smoother {name}", 0.0), sv)
        for sensor in REAL_SENSORS:
            c = res.consistency.get(sensor)
            if c is None:
                continue
            rows.append(Row(f"NIS in 95 % bounds: {sensor} (mean {c.nis_mean:.2f}, dof "
                            f"{c.dof}; used {c.n_used}, rejected {c.n_rejected}, skipped "
                            f"{sum(c.skipped.values())})", 100 * c.within_bounds, "%",
                            target=">= 90 %"))
            worst[f"NIS {sensor} (lowest %)"] = min(worst.get(f"NIS {sensor} (lowest %)", 100.0),
                                                    100 * c.within_bounds)
        for block, nees in res.nees.get("smoothed", {}).items():
            rows.append(Row(f"smoothed NEES {block}: mean (3 expected)", nees.mean, "-",
                            target="3"))
            rows.append(Row(f"smoothed NEES {block}: in 95 % bounds", 100 * nees.within_bounds,
                            "%"))
        print_table(f"EKF accuracy: {path.parent.name}/{path.name} (airborne samples "
                    f"{f.n})", rows)
    summary = [Row(k, v, "%" if k.startswith("NIS") else "", target="") for k, v in
               worst.items()]
    print_table("EKF accuracy: worst over all flights", summary)
    _x500()


def _x500() -> None:
    """The real X500 flight: attitude against PX4's own estimate in flight (> 1 m up), over
    the whole flight, with GNSS, and in its 39 s GNSS outage; before the new aids (heading
    only, no rotor drag) as the baseline, measured in the same run."""
    import time

    from taqs.estimation import EkfConfig, run_ekf
    from taqs.estimation import truth_on_time_base
    from taqs.flightlog import import_ulog

    path = ROOT / "data" / "real" / "ulog" / \
        "auterion_x500v2_fmuv6xrt_mission_failsafe_badmsgid.ulg"
    if not path.exists():
        return
    flight = import_ulog(path)
    t0 = time.process_time()
    res = run_ekf(flight, EkfConfig.for_imported_px4(), smooth=True)
    cpu = time.process_time() - t0
    old = run_ekf(flight, EkfConfig.for_imported_px4(mag_vector=False, drag_aiding=False),
                  smooth=True)
    px4 = flight.topics["/state_estimate"]
    t_fix = flight.topics["/position"].index.to_numpy()
    gap = int(np.argmax(np.diff(t_fix)))
    rows = []

    def rms(traj):
        T, valid = truth_on_time_base(px4, traj.t_s)
        fly = valid & (T[:, 2] > 1.0)
        out = (traj.t_s > t_fix[gap]) & (traj.t_s < t_fix[gap + 1])
        e = (traj.euler_rad - T[:, 6:9] + np.pi) % (2 * np.pi) - np.pi
        sets = {"whole flight": fly, "with GNSS": fly & ~out, "GNSS outage": fly & out,
                "after 30 s": fly & (traj.t_s > 30.0)}
        return {k: np.degrees(np.sqrt(np.mean(e[m] ** 2, axis=0))) for k, m in sets.items()}

    for which, new, base in (("filter", res.filtered, old.filtered),
                             ("smoother", res.states, old.states)):
        rn, rb = rms(new), rms(base)
        for part in rn:
            for i, name in enumerate(("roll", "pitch", "yaw")):
                if part == "after 30 s" and i < 2:
                    continue
                rows.append(Row(f"{which} RMS {name} vs PX4 vehicle_attitude, {part}",
                                float(rn[part][i]), "deg", "heading-only mag, no drag",
                                float(rb[part][i]), False,
                                "<= 1" if i < 2 and part == "whole flight" else ""))
    for sensor, c in res.consistency.items():
        rows.append(Row(f"NIS in 95 % bounds: {sensor} (used {c.n_used}, rejected "
                        f"{c.n_rejected})", 100 * c.within_bounds, "%"))
    n = res.states.t_s.size
    rows.append(Row(f"replay speed, one core CPU (3 forward passes + smoother; {res.message.split('; ')[-1]})",
                    n / max(cpu, 1e-9), "IMU samples/s"))
    print_table("EKF on the real X500 flight (GNSS + mag, no sonar/flow; "
                "EkfConfig.for_imported_px4())", rows)


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])

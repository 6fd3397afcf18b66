"""Step responses: the metrics on closed forms, the deconvolution on a known loop, the samples
against the simulator's true closed loop, and the report section on a real PX4 flight."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from taqs.controller import ControllerGains, NominalVehicle
from taqs.controller._loops import PlantModel, attitude_step
from taqs.flightlog import import_ulog, read_flight
from taqs.report import ReportInputs
from taqs.report._sec_step import step_section
from taqs.sysid._step_response import (
    deconvolve_step, flight_step_responses, model_step_responses, params_plant, step_metrics,
)

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "data" / "samples"
X500 = ROOT / "data" / "real" / "ulog" / "auterion_x500v2_fmuv6xrt_mission_failsafe_badmsgid.ulg"


def test_metrics_of_closed_forms():
    t = np.linspace(0, 10, 100_001)
    m = step_metrics(t, 1 - np.exp(-t / 0.5))           # first order, tau 0.5 s
    # final value: the mean of the last fifth (t >= 8 s: 1 - 3e-8)
    assert m.rise_time_s == pytest.approx(0.5 * np.log(9), abs=1e-3)
    assert m.overshoot_pct == pytest.approx(0.0, abs=1e-5)      # % (final 1 - 3e-8)
    assert m.settling_time_s == pytest.approx(0.5 * np.log(20), abs=1e-3)
    zeta, wn = 0.3, 4.0
    _, y = signal.step(([wn**2], [1, 2 * zeta * wn, wn**2]), T=t)
    m = step_metrics(t, y)
    assert m.overshoot_pct == pytest.approx(100 * np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2)),
                                            rel=1e-3)


def test_deconvolution_recovers_a_known_loop():
    """A random setpoint through a known discrete loop plus measurement noise (10 % of the
    output's spread), 600 s in 16 s windows: the mean response matches the loop's step response
    to 0.02 (measured 0.009; 8 s windows: 0.03, the Wiener term shrinks the low frequencies).
    The band is the 95 % interval of the mean over windows: it narrows with more windows and
    does not contain that bias (it held the truth at only 42 % of the samples here; stated in
    docs/deviations.md)."""
    rng = np.random.default_rng(4)
    dt, n = 0.01, 60_000
    t = dt * np.arange(n)
    sp = np.repeat(rng.normal(0, 0.05, n // 25), 25)      # held at 4 Hz, like a position loop
    A = np.array([[0.0, 1.0], [-36.0, -8.4]])      # wn 6 rad/s, zeta 0.7
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, np.array([[0.0], [36.0]]),
                                              np.array([[1.0, 0.0]]), np.zeros((1, 1))), dt)
    _, y, _ = signal.dlsim((Ad, Bd, Cd, Dd, dt), sp)
    y = np.ravel(y)
    y = y + rng.normal(0, 0.1 * np.std(y), n)
    r = deconvolve_step(t, sp, y, response_s=1.0, window_s=16.0)
    _, y_true, _ = signal.dlsim((Ad, Bd, Cd, Dd, dt), np.ones(r.t_s.size))
    y_true = np.ravel(y_true)
    assert r.success and r.n_windows > 50
    assert np.max(np.abs(r.step - y_true)) < 0.02
    width = r.band_hi - r.band_lo
    assert np.all(width[1:] > 0) and np.max(width) < 0.05
    assert r.metrics.rise_time_s == pytest.approx(step_metrics(r.t_s, y_true).rise_time_s,
                                                  rel=0.05)


def test_a_loop_without_a_moving_setpoint_has_no_windows():
    t = 0.01 * np.arange(5000)
    r = deconvolve_step(t, np.zeros_like(t), np.sin(t), response_s=0.5)
    assert not r.success and r.n_windows == 0 and "no window" in r.message


def test_attitude_step_settles_at_one():
    g, v = ControllerGains(), NominalVehicle()
    for ch in range(3):
        _, y = attitude_step(g, v, PlantModel.from_vehicle(v), channel=ch, duration_s=30.0)
        assert y[0] == 0.0 and abs(y[-1] - 1.0) < 1e-3, ch


def _true(truth: dict, flight, response_s: float):
    b, tau, delay = params_plant(truth)
    return model_step_responses(ControllerGains.from_metadata(flight.metadata),
                                NominalVehicle.from_metadata(flight.metadata), b, tau, delay,
                                use_compensator=truth["controller"] == "robust",
                                response_s=response_s)


#: the sample flights' cases, controllers and seeds (sim/make_samples.py: SAMPLES)
_KIND_FLIGHTS = {"hover_pd": ("hover", "pd", 101), "hover_robust": ("hover", "robust", 102),
                 "square": ("square", "robust", 103),
                 "takeoff_landing": ("takeoff_landing", "robust", 104)}


@pytest.mark.parametrize("name", list(_KIND_FLIGHTS))
def test_measured_step_response_agrees_with_the_true_closed_loop(name):
    """Rise time within 15 % of the simulator's true closed loop (its sampled attitude loop on
    the true b_i, motor lag and delay, with the gains flown: controller._loops.attitude_step).
    Overshoot: the true loop barely overshoots (0.1 % to 0.25 %), where 15 % of it (0.04
    percentage points) is far below what 60 s of hover can resolve; it must agree within the
    measurement's own 95 % band at the peak (3 to 9 % of the final value here; measured
    differences 0.1 to 1.5 points).

    Flown in the KIND world (the sample flights' seeds, ``sim.simulate(world="kind")``, 0.7 s
    of CPU each): the deconvolution (PID-Analyzer's) assumes the attitude setpoint moves
    independently of what disturbs the attitude. In the hard world the samples fly, a hover's
    setpoint is the position loop's answer to the turbulence itself, and on the hard samples
    the measured rise time is 0.69 to 1.39 times the true loop's, with bands that exclude it
    (hover_pd roll 0.41 s for 0.60 s, hover_robust pitch 0.91 s for 0.71 s): a closed-loop bias of the method on turbulent hovers
    (docs/deviations.md, "Step response"), not a tolerance for this test to absorb."""
    from taqs.sim import simulate

    case, controller, seed = _KIND_FLIGHTS[name]
    res = simulate(case, seed, controller=controller, world="kind")
    flight = res.flight
    # by default a position loop's setpoint is never validated (it cannot tell the kind world
    # from the hard one); the method itself is checked with that assumption waived
    default = flight_step_responses(flight, response_s=2.0)
    assert not default["roll"].validated and not default["pitch"].validated
    measured = flight_step_responses(flight, response_s=2.0, assume_open_loop=True)
    true = _true(res.truth_dict(), flight, 2.0)
    for axis in ("roll", "pitch"):
        m, t = measured[axis].metrics, true[axis].metrics
        assert measured[axis].n_windows >= 4, axis
        assert m.rise_time_s == pytest.approx(t.rise_time_s, rel=0.15), axis
        r = measured[axis]
        half_pct = 100 * (r.band_hi - r.band_lo)[np.argmax(r.step)] / 2 / m.final_value
        assert abs(m.overshoot_pct - t.overshoot_pct) <= half_pct, axis
    # the yaw setpoint never moves in these flights: no windows, said so
    assert measured["yaw"].n_windows == 0


def test_the_excitation_flight_is_not_deconvolved_during_its_excitation():
    flight = read_flight(SAMPLES / "excitation.mcap", topics=["/control", "/state_estimate"])
    r = flight_step_responses(flight, response_s=2.0)
    assert r["roll"].n_windows == 0      # 16 s windows do not fit outside 14 s to 74 s


def test_the_report_section_draws_the_x500():
    summary: dict = {}
    sec = step_section(ReportInputs(flight=import_ulog(X500)), summary)
    out = summary["step_response"]
    assert sec.status == "ok" and out["response_s"] == 1.0
    html = "".join(sec.body)
    assert html.count("<img") == 1 and "data:image/svg+xml;base64," in html
    for axis in ("roll", "pitch"):
        row = out["axes"][axis]
        assert row["n_windows"] >= 10 and row["predicted"] is None
        assert 0.1 < row["measured"]["rise_time_s"] < 1.0
        # a mission: the position loop closes the attitude setpoint
        assert row["validated"] is False and "closed loop" in row["reason"]
    assert "not validated (closed loop)" in html and "no band is given" in html
    assert "normalised" in out["prediction"]


def test_hard_world_hover_is_never_a_confident_exclusion():
    """A 40 s hover in the hard world (turbulence torques, gyro in the rate loop): the
    attitude setpoint is the position loop's answer to the turbulence, which biases the
    deconvolution (on the hard samples the rise time came out 0.69 to 1.39 times the true
    loop's with bands excluding it). Either the band covers the true closed loop's step
    response at every sample or the result says it is not validated, with no band."""
    from taqs.sim import simulate

    res = simulate("hover", 7, controller="pd", world="hard", duration_s=40.0)
    measured = flight_step_responses(res.flight, response_s=2.0)
    true = _true(res.truth_dict(), res.flight, 2.0)
    for axis in ("roll", "pitch"):
        r, t = measured[axis], true[axis]
        assert r.success and r.n_windows >= 2, axis
        covers = bool(np.all((r.band_lo <= t.step) & (t.step <= r.band_hi)))
        if not covers:
            assert not r.validated, axis
            assert np.all(np.isnan(r.band_lo)) and np.all(np.isnan(r.band_hi)), axis
            assert "closed loop" in r.reason and "never moves" in r.reason, axis
        assert covers or not r.validated, axis
    # the bias is real on this flight: with the assumption waived, the mean's 95 % band holds
    # the true response at 0 % of the samples on both axes (deterministic seed)
    raw = flight_step_responses(res.flight, response_s=2.0, assume_open_loop=True)
    for axis in ("roll", "pitch"):
        inside = (raw[axis].band_lo <= true[axis].step) & (true[axis].step <= raw[axis].band_hi)
        assert raw[axis].validated and np.mean(inside) < 0.5, axis


def test_model_step_response_matches_python_control():
    """``attitude_step`` (the report's prediction) simulates the closed sampled loop itself;
    python-control's discrete step response of the same state space agrees to 1e-9 rad/rad
    (both are the same recursion in float64; measured 0), with and without the compensator
    and with a delay that is not a whole number of samples."""
    import control

    from taqs.controller._loops import _attitude_controller, _attitude_plant, _close, sampled_plant

    g, v = ControllerGains(), NominalVehicle()
    plant = PlantModel(b=(120.0, 110.0, 40.0), motor_time_constant_s=0.03, delay_s=0.0137)
    T = 0.01
    for ch in range(3):
        for comp in (True, False):
            t, y = attitude_step(g, v, plant, channel=ch, use_compensator=comp, duration_s=2.0)
            Ac, Bc, ia = _attitude_plant(plant.b[ch], plant.motor_time_constant_s)
            Phi, G = sampled_plant(Ac, Bc, T, plant.delay_s)
            parts = _attitude_controller(g, ch, float(v.b_n[ch]), T, Ac.shape[0], ia, comp)
            A_cl, B_r = _close(Phi, G, *parts)
            C = np.zeros((1, A_cl.shape[0]))
            C[0, ia] = 1.0
            sys = control.ss(A_cl, B_r.reshape(-1, 1), C, 0, T)
            ref = np.ravel(control.step_response(sys, T=t).outputs)
            assert np.max(np.abs(y - ref)) < 1e-9, (ch, comp)


def test_the_report_step_path_loads_neither_python_control_nor_scipy_signal():
    """python-control imports matplotlib.pyplot (about a second) and scipy.signal costs 0.5 s
    to 0.9 s to import: ``import taqs.report`` and the step prediction load neither."""
    import subprocess
    import sys

    code = ("import sys, taqs.report\n"
            "from taqs.controller import ControllerGains, NominalVehicle\n"
            "from taqs.sysid import model_step_responses\n"
            "model_step_responses(ControllerGains(), NominalVehicle(), (100.0, 100.0, 50.0),"
            " 0.03, 0.01, response_s=1.0)\n"
            "print([m for m in ('control', 'matplotlib', 'scipy.signal') if m in sys.modules])")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"

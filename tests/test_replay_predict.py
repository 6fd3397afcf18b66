"""Issue 13: ``taqs predict``: flight B's figures from flight A, with intervals."""

from __future__ import annotations

import subprocess
import sys

import pytest

from taqs.replay import MonteCarloConfig
from taqs.replay import predict_flight
from taqs.replay import Trajectory


@pytest.fixture(scope="module")
def pair():
    """A short PD hover and a short compensated hover of the same simulated vehicle."""
    from taqs.sim import simulate

    a = simulate("hover", 21, controller="pd", duration_s=20.0).flight
    b = simulate("hover", 22, controller="robust", duration_s=20.0).flight
    return a, b


def test_a_prediction_says_whether_the_recording_is_inside(pair) -> None:
    a, b = pair
    # the ground truth stands in for our smoothed EKF here (the test is of the plumbing;
    # the benchmark replay_prediction runs the report's EKF): the estimate error is then the
    # onboard estimate's true error
    ra = Trajectory.from_flight(a, "/ground_truth")
    rb = Trajectory.from_flight(b, "/ground_truth")
    pred = predict_flight(a, None, ra, b, rb, mc=MonteCarloConfig(n_realisations=3, workers=1))
    assert pred.controller == "robust"
    assert pred.case.n == 3 and pred.case.n_ok == 3
    ids = {c.claim_id for c in pred.claims}
    assert "hover_roll_pitch_robust" in ids and "hover_roll_pitch_pd" not in ids
    for c in pred.claims:
        iv = c.interval
        assert iv.lo <= iv.median <= iv.hi
        assert c.inside == (iv.lo <= c.recorded <= iv.hi)
    doc = pred.as_dict()
    assert doc["compared"] == len(pred.claims) and doc["source"]["controller"].startswith(
        "flight B (robust")
    # the compensated hover predicted from a PD flight is not perfect: the estimate error of
    # flight A is in the loop (a perfect-feedback replay predicts < 0.05 deg)
    rp = {c.claim_id: c for c in pred.claims}["hover_roll_pitch_robust"]
    assert rp.interval.median > 0.1


def test_the_command_refuses_bad_arguments(tmp_path) -> None:
    r = subprocess.run([sys.executable, "-m", "taqs", "predict", "a.mcap", "--against",
                        "b.mcap", "-n", "1"], check=False, capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 4 and "--realisations" in r.stderr
    r = subprocess.run([sys.executable, "-m", "taqs", "predict", "--help"], check=False,
                       capture_output=True, text=True)
    assert r.returncode == 0 and "--against" in r.stdout


def test_the_prediction_benchmark_pairs_flights_of_one_airframe() -> None:
    """benchmarks/bench_replay_prediction: the PD and the compensated flight of a vehicle fly
    the same rotors in the hard world (drawn once per vehicle). Drawn per flight seed, the pair
    differed by ~1.5 % of hover thrust -- ~0.01 m of steady height offset under the shared PD
    height law -- which no controller what-if can predict (issue 13, take-off/landing)."""
    from benchmarks.bench_replay_prediction import flight_vehicle

    a, b = flight_vehicle(600, "hard"), flight_vehicle(601, "hard")
    assert a == b
    assert tuple(a.rotor_thrust_scale) != (1.0,) * 4       # the hard world's scatter is there
    assert tuple(flight_vehicle(600, "hard", rotors="flight").rotor_thrust_scale) == (1.0,) * 4
    assert tuple(flight_vehicle(600, None).rotor_thrust_scale) == (1.0,) * 4

"""The what-if sweep and the replay's failure reporting, on a short synthetic hover."""

from __future__ import annotations

import numpy as np
import pytest
from test_replay_closed_loop import MD, _hover_refs, _params

from taqs.controller import ControllerGains, NominalVehicle, PositionGains, RobustController
from taqs.replay import (
    ReplayConfig, identified_model, replay_closed_loop, run_what_if, what_if_cases,
)
from taqs.errors import ConfigError

GAINS = ControllerGains(position=PositionGains(kzd=5.0, kzp=4.0))


def _make(gains: ControllerGains, use_sc: bool) -> RobustController:
    return RobustController(gains, NominalVehicle.from_metadata(MD), use_compensator=use_sc)


def test_the_full_sweep_runs_every_case_and_predicts_the_figures() -> None:
    refs, rec = _hover_refs(14.0)
    params = _params(d_phi=1.0, d_theta=-0.8)
    cases = run_what_if(rec, refs, params, MD, _make, GAINS, kind="full", rho=0.3)
    names = [c.name for c in cases]
    assert names == what_if_cases("full")
    assert len(names) == 9
    assert all(c.result is not None and c.result.success for c in cases), \
        [(c.name, c.message) for c in cases]
    by = {c.name: c.result for c in cases}
    fig = {n: {k.claim.id: k for k in r.claims} for n, r in by.items()}
    # PD alone holds the trims with a steady tracking error; the compensator does not
    assert fig["pd"]["hover_attitude_tracking"].measured > \
        20 * fig["robust"]["hover_attitude_tracking"].measured
    # each b_i moved by 30 %: the robust loop still holds the hover (Assumption 1: rho < 1)
    for n in names:
        if n.startswith("b_"):
            assert fig[n]["hover_position"].passed is True, n
    # the b sweep really changed the plant: a different trajectory from the baseline
    d = np.abs(by["b_phi_minus"].trajectory.euler_rad[:, 0] -
               by["robust"].trajectory.euler_rad[:, 0]).max()
    assert d > 1e-6
    pp = next(c for c in cases if c.name == "pole_placement")
    assert "k1p=" in pp.description and "k1p=6," not in pp.description


def test_a_replay_that_leaves_the_recording_is_stopped_and_says_so() -> None:
    refs, rec = _hover_refs(20.0)
    m = identified_model(_params(d_phi=1.0), MD)
    r = replay_closed_loop(rec, refs, m, _make(GAINS, False),
                           config=ReplayConfig(divergence_m=0.05))
    assert r.success is False
    assert "diverged" in r.message
    assert r.trajectory.t_s[-1] < 19.0          # stopped early, the rest not simulated


def test_sweep_arguments_are_checked() -> None:
    refs, rec = _hover_refs(2.0)
    with pytest.raises(ConfigError, match="rho"):
        run_what_if(rec, refs, _params(), MD, _make, GAINS, kind="full", rho=1.2)
    with pytest.raises(ConfigError, match="unknown sweep"):
        what_if_cases("everything")
    assert what_if_cases("none") == []


def test_replay_flight_reports_progress_per_replay(peer_ros2) -> None:
    from taqs.flightlog import read_flight
    from taqs.replay import replay_flight

    calls: list[tuple[int, int]] = []
    suite = replay_flight(read_flight(peer_ros2), None, what_if="basic",
                          progress=lambda d, t: calls.append((d, t)))
    assert calls[-1] == (4, 4)                   # closed, open, robust (reused), pd
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)
    assert suite.closed_loop is not None and suite.closed_loop.success
    assert suite.disturbance is not None         # /control present: injected by default

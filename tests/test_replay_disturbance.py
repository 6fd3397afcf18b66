"""The recorded equivalent disturbance: recovered from a recording, and replayed."""

from __future__ import annotations

import numpy as np
import pytest
from test_replay_closed_loop import MD, _controller, _hover_refs, _params

from taqs.replay import (
    Disturbance, Trajectory, equivalent_disturbance, identified_model, replay_closed_loop,
)
from taqs.errors import ConfigError


@pytest.fixture(scope="module")
def flown():
    """A 20 s hover of a known model through a known disturbance (the 'recording')."""
    refs, rec = _hover_refs(20.0)
    model = identified_model(_params(d_phi=0.5), MD)
    t = np.arange(0.0, 20.0, 0.01)
    d = np.column_stack([0.8 * np.sin(1.3 * t) + 0.3 * np.sin(5.0 * t), 0.6 * np.cos(0.7 * t),
                         0.05 * np.sin(2.0 * t)])
    d[t < 2.5] = 0.0                       # nothing while on the ground and lifting off
    truth = Disturbance(t, d)
    rec_flight = replay_closed_loop(rec, refs, model, _controller(), disturbance=truth)
    assert rec_flight.success
    return refs, model, truth, rec_flight


def test_the_disturbance_of_a_recording_is_recovered(flown) -> None:
    _refs, model, truth, r = flown
    tr = r.trajectory
    est = equivalent_disturbance(tr, tr.t_s, r.thrust_cmd_n, r.armed, model)
    late = tr.t_s > 4.0
    got, want = est.on(tr.t_s)[late], truth.on(tr.t_s)[late]
    for j in range(3):
        rms = np.sqrt(np.mean(want[:, j] ** 2))
        err = np.sqrt(np.mean((got[:, j] - want[:, j]) ** 2))
        # the Savitzky-Golay derivative (0.09 s) attenuates the 5 rad/s component by ~0.5 %
        # and the control-rate sampling adds rounding: within 5 % of the disturbance's RMS
        assert err < 0.05 * rms, (j, err, rms)
    # on the ground the gear, not a disturbance, holds the vehicle: nothing is reported
    _, ground = _hover_refs(5.0, z_m=0.11)
    n = ground.t_s.size
    est0 = equivalent_disturbance(ground, ground.t_s, np.zeros((n, 4)), np.ones(n, bool), model)
    assert np.all(est0.accel_rad_s2_B == 0.0)


def test_replaying_with_the_recovered_disturbance_reproduces_the_recording(flown) -> None:
    refs, model, _truth, r = flown
    tr = r.trajectory
    est = equivalent_disturbance(tr, tr.t_s, r.thrust_cmd_n, r.armed, model)
    still = replay_closed_loop(tr, refs, model, _controller())
    windy = replay_closed_loop(tr, refs, model, _controller(), disturbance=est)
    for ch in ("x_m", "y_m", "phi_rad", "theta_rad"):
        # without the disturbance the replay misses what the air did; with it, 10x closer
        assert windy.comparison[ch].rms < 0.1 * still.comparison[ch].rms, ch
    assert windy.comparison["phi_rad"].rms < 2e-4      # rad: the same flight


def test_disturbance_checks() -> None:
    with pytest.raises(ConfigError, match="shape"):
        Disturbance(np.arange(3.0), np.zeros((2, 3)))
    _refs, rec = _hover_refs(2.0)
    model = identified_model(_params(), MD)
    with pytest.raises(ConfigError, match="smooth_s"):
        equivalent_disturbance(rec, rec.t_s, np.zeros((rec.t_s.size, 4)),
                               np.ones(rec.t_s.size, bool), model, smooth_s=0.0)


def test_a_what_if_keeps_the_airframes_thrust_to_mass() -> None:
    """Issue 13 (take-off/landing what-ifs): the height law is the same PD (nominal mass, no
    integral) with and without the compensator, so a vehicle short of thrust holds the same
    steady height offset under either controller. The replay carries that shortfall in the
    force residual's mean (the identified model has the metadata's mass); a what-if with the
    other controller must keep it -- a what-if that dropped it would predict the other
    flight's height error as the model's, not the airframe's."""
    from taqs.replay import fit_disturbance_process

    refs, rec = _hover_refs(20.0)
    md_heavy = {"taqs.vehicle": dict(MD["taqs.vehicle"], mass_kg="1.53")}   # 2 % heavier
    truth = identified_model(_params(), md_heavy)
    flown = replay_closed_loop(rec, refs, truth, _controller(use_sc=False))   # PD flight
    assert flown.success
    tr = flown.trajectory
    model = identified_model(_params(), MD)        # the metadata's mass: 1.5 kg
    est = equivalent_disturbance(tr, tr.t_s, flown.thrust_cmd_n, flown.armed, model)
    proc = fit_disturbance_process(est)
    assert proc.force is not None
    # the compensated what-if in a realisation of this flight's air, and without any air
    air = proc.realise(est, np.random.default_rng(3))
    what_if = replay_closed_loop(tr, refs, model, _controller(use_sc=True), disturbance=air)
    still = replay_closed_loop(tr, refs, model, _controller(use_sc=True))
    assert what_if.success and still.success

    def offset(traj: Trajectory) -> float:      # mean height error once settled at 0.5 m, m
        return float(np.mean(traj.states[traj.t_s > 8.0, 2] - 0.5))

    sag = offset(tr) - offset(still.trajectory)
    # kzp = 4 /s^2: the 2 % shortfall (0.19 m/s^2 at 1 g) sags the hover by ~0.048 m below
    # where the model's own mass holds it (0.046 m measured)
    assert -0.06 < sag < -0.035, sag
    # the same airframe, the same sag: within 15 % (the residual's mean is fitted on the
    # airborne samples, take-off included, and the force enters through the drag model)
    sag_wi = offset(what_if.trajectory) - offset(still.trajectory)
    assert sag_wi == pytest.approx(sag, rel=0.15), (sag_wi, sag)

"""The recorded equivalent disturbance: recovered from a recording, and replayed."""

from __future__ import annotations

import numpy as np
import pytest
from test_replay_closed_loop import MD, _controller, _hover_refs, _params

from taqs.replay import Disturbance, equivalent_disturbance, identified_model, replay_closed_loop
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

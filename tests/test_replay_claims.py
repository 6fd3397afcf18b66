"""The paper's figures measured on synthetic trajectories with known errors."""

from __future__ import annotations

import numpy as np
import pytest

from taqs.replay import PAPER_CLAIMS, claim_windows, evaluate_claims
from taqs.replay import References, Trajectory


def _refs(t: np.ndarray, pos: np.ndarray) -> References:
    vel = np.gradient(pos, t, axis=0)
    acc = np.gradient(vel, t, axis=0)
    z = np.zeros(t.size)
    return References(t, pos, vel, acc, z, z, z, t, np.zeros((t.size, 3)),
                      np.ones(t.size, dtype=bool))


def _traj(t: np.ndarray, pos: np.ndarray, euler: np.ndarray) -> Trajectory:
    z = np.zeros((t.size, 3))
    return Trajectory(t, pos, z, euler, z, label="test")


def _hover(n_s: float = 40.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, n_s, 0.01)
    pos = np.zeros((t.size, 3))
    pos[:, 2] = 0.5
    return t, pos


def _by_id(results):
    return {r.claim.id: r for r in results}


def test_hover_offsets_are_measured_and_judged_against_the_bands() -> None:
    t, pos = _hover()
    refs = _refs(t, pos)
    flown = pos + [0.15, 0.0, 0.0]                 # 0.15 m off: inside +/-0.2 m
    euler = np.zeros((t.size, 3))
    euler[:, 0] = np.deg2rad(0.5)                  # 0.5 deg roll: inside +/-0.6 deg
    r = _by_id(evaluate_claims(_traj(t, flown, euler), refs, controller="robust"))
    assert r["hover_position"].measured == pytest.approx(0.15, abs=1e-12)
    assert r["hover_position"].passed is True
    assert r["hover_roll_pitch_robust"].measured == pytest.approx(0.5, abs=1e-9)
    assert r["hover_roll_pitch_robust"].passed is True
    assert r["hover_roll_pitch_pd"].passed is None          # another controller's claim
    assert "controller" in r["hover_roll_pitch_pd"].note
    assert r["square_position"].applicable is False
    # the window skips the settling time (5 s) at the start of the hover
    assert r["hover_position"].t_start_s == pytest.approx(5.0, abs=0.011)
    flown2 = pos + [0.0, 0.25, 0.0]
    r2 = _by_id(evaluate_claims(_traj(t, flown2, euler * 2), refs, controller="robust"))
    assert r2["hover_position"].passed is False
    assert r2["hover_roll_pitch_robust"].passed is False


def test_the_figure_is_the_95th_percentile_not_the_maximum() -> None:
    t, pos = _hover()
    flown = pos.copy()
    flown[::50, 0] = 1.0                           # 2 % of samples are wild outliers
    r = _by_id(evaluate_claims(_traj(t, flown, np.zeros((t.size, 3))), _refs(t, pos)))
    assert r["hover_position"].max_abs == pytest.approx(1.0)
    assert r["hover_position"].measured == pytest.approx(0.0, abs=1e-12)
    assert r["hover_position"].passed is True


def test_square_and_takeoff_windows_are_found_from_the_references() -> None:
    t = np.arange(0.0, 60.0, 0.01)
    pos = np.zeros((t.size, 3))
    pos[:, 2] = np.where((t > 5) & (t < 55), 0.5, 0.11)
    pos[:, 0] = np.where((t > 20) & (t < 40), 2.0, 0.0)
    refs = _refs(t, pos)
    w = claim_windows(_traj(t, pos, np.zeros((t.size, 3))), refs)
    assert w["square"].any() and w["takeoff_landing"].any()
    # take-off/landing: every armed sample above the 0.2 m cut-off
    assert np.array_equal(w["takeoff_landing"], pos[:, 2] > 0.2)
    # the square starts settle_s after the vehicle is first at altitude
    assert t[np.argmax(w["square"])] == pytest.approx(10.0, abs=0.02)
    flown = pos + [0.0, 0.0, 0.03]
    r = _by_id(evaluate_claims(_traj(t, flown, np.zeros((t.size, 3))), refs))
    assert r["takeoff_landing_height"].measured == pytest.approx(0.03, abs=1e-12)
    assert r["takeoff_landing_height"].passed is True
    assert r["square_position"].measured == pytest.approx(0.0, abs=1e-12)


def test_disarmed_samples_are_outside_every_window() -> None:
    t, pos = _hover()
    refs = _refs(t, pos)
    refs = References(refs.t_s, refs.position_m_W, refs.velocity_m_s_W,
                      refs.acceleration_m_s2_W, refs.yaw_rad, refs.yaw_rate_rad_s,
                      refs.yaw_acc_rad_s2, t, np.zeros((t.size, 3)), np.zeros(t.size, bool))
    r = evaluate_claims(_traj(t, pos, np.zeros((t.size, 3))), refs)
    assert not any(c.applicable for c in r)


def test_every_paper_claim_is_evaluated_once() -> None:
    t, pos = _hover(10.0)
    r = evaluate_claims(_traj(t, pos, np.zeros((t.size, 3))), _refs(t, pos))
    assert [c.claim.id for c in r] == [c.id for c in PAPER_CLAIMS]
    bands = {c.id: c.band for c in PAPER_CLAIMS}
    assert bands == {"hover_roll_pitch_robust": 0.6, "hover_roll_pitch_pd": 2.0,
                     "hover_attitude_tracking": 1.0, "hover_position": 0.2,
                     "square_position": 0.2, "takeoff_landing_height": 0.04}


def test_an_identification_flight_is_measured_not_judged() -> None:
    """On case 'excitation' the attitude is perturbed on purpose: the same errors that fail a
    hover are measured (same numbers) but not judged, and the note says why."""
    t, pos = _hover()
    refs = _refs(t, pos)
    euler = np.zeros((t.size, 3))
    euler[:, 0] = np.deg2rad(3.0)                  # 3 deg: fails every attitude band
    hover = _by_id(evaluate_claims(_traj(t, pos, euler), refs, controller="robust"))
    ident = _by_id(evaluate_claims(_traj(t, pos, euler), refs, controller="robust",
                                   case="excitation"))
    assert hover["hover_roll_pitch_robust"].passed is False
    assert ident["hover_roll_pitch_robust"].passed is None
    assert ident["hover_roll_pitch_robust"].measured == hover["hover_roll_pitch_robust"].measured
    assert "identification flight" in ident["hover_attitude_tracking"].note
    assert all(r.passed is None for r in ident.values())
    # any other case is judged as before
    other = _by_id(evaluate_claims(_traj(t, pos, euler), refs, controller="robust", case="hover"))
    assert other["hover_roll_pitch_robust"].passed is False

"""Issue 13, second pass: the estimate error's size per flight phase, pooled biases, and the
model-form term that widens the Monte Carlo intervals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from taqs.errors import ConfigError
from taqs.replay import References
from taqs.replay._feedback import (
    PHASES, FeedbackError, phase_rms, pooled_pairs, reference_phase,
)
from taqs.replay._montecarlo import claim_interval, model_form_log_sd, segments_of
from taqs.replay._noise import fit_spectral_noise


def _climb_then_hover(duration_s: float = 60.0) -> tuple[References, np.ndarray]:
    """References that climb from 0.11 m to 0.5 m over 10 s, then hold (25 Hz)."""
    t = np.arange(0.0, duration_s, 0.04)
    z = np.where(t < 10.0, 0.11 + 0.039 * t, 0.5)
    pos = np.zeros((t.size, 3))
    pos[:, 2] = z
    vel = np.zeros_like(pos)
    vel[:, 2] = np.where(t < 10.0, 0.039, 0.0)
    zero = np.zeros(t.size)
    refs = References(t, pos, vel, np.zeros_like(pos), zero, zero, zero, t,
                      np.zeros((t.size, 3)), np.ones(t.size, bool))
    return refs, t


def test_the_phases_of_a_climb_and_hover() -> None:
    refs, _ = _climb_then_hover()
    t = np.arange(0.0, 60.0, 0.01)
    ph = reference_phase(refs, t)
    assert set(PHASES) == {"low", "still", "moving"}
    assert np.all(ph[t < 4.0] == 0)                        # below 0.3 m: low
    assert np.all(ph[(t > 5.5) & (t < 9.9)] == 2)          # climbing above 0.3 m: moving
    assert np.all(ph[t > 10.1] == 1)                       # holding: still


def test_a_noisy_climb_does_not_set_the_hover_noise() -> None:
    """The onboard velocity error is 5x larger while climbing than in the hover (as on the
    simulator's hover flights, where the take-off's velocity error is 3-5x the hover's). A
    stationary model spreads the climb's variance over the hover; the phase model keeps the
    hover's own size (within 10 %: 50 s of white noise per channel, about 1 % sampling error,
    and the Welch spectrum's scaling)."""
    refs, _ = _climb_then_hover()
    rng = np.random.default_rng(21)
    t = np.arange(0.0, 60.0, 0.01)
    ph = reference_phase(refs, t)
    size = np.where(ph == 2, 0.05, 0.01)                  # m/s: climb vs hover
    e = np.zeros((t.size, 12))
    e[:, 3] = rng.standard_normal(t.size) * size
    e[:, 4] = rng.standard_normal(t.size) * size
    model = fit_spectral_noise(e, 0.01)
    rms = phase_rms(e, model.mean, ph, None)
    assert rms[2, 3] == pytest.approx(0.05, rel=0.1) and rms[1, 3] == pytest.approx(0.01, rel=0.1)
    scale = np.where(rms[ph] > 0, rms[ph], 1.0)
    unit = pooled_pairs(fit_spectral_noise((e - model.mean) / scale, 0.01))
    fe = FeedbackError(t, e, model, phase_rms=rms, unit_model=unit, phase_t_s=t, phase=ph)
    y = fe.realise(t, np.random.default_rng(2))
    hover = t > 12.0
    assert np.std(y[hover, 3]) == pytest.approx(0.01, rel=0.1)
    # a stationary realisation (no phases) puts the climb's variance into the hover
    flat = FeedbackError(t, e, model).realise(t, np.random.default_rng(2))
    assert np.std(flat[hover, 3]) > 1.5 * 0.01
    # on another flight's references the phases are that flight's: all still -> hover size
    t2 = np.arange(0.0, 30.0, 0.04)
    p2 = np.zeros((t2.size, 3))
    p2[:, 2] = 0.5
    z2 = np.zeros(t2.size)
    still = References(t2, p2, np.zeros_like(p2), np.zeros_like(p2), z2, z2, z2, t2,
                       np.zeros((t2.size, 3)), np.ones(t2.size, bool))
    y2 = fe.for_references(still).realise(np.arange(0.0, 30.0, 0.01), np.random.default_rng(3))
    assert np.std(y2[:, 3]) == pytest.approx(0.01, rel=0.1)


def test_the_bias_of_x_and_y_is_pooled() -> None:
    """Roll and pitch biases are two draws of one accelerometer's turn-on bias: each
    realisation draws both from their pooled RMS, not each from its own single draw."""
    t = np.arange(0.0, 20.0, 0.01)
    e = np.zeros((t.size, 12))
    e[:, 6] = math.radians(0.4)
    e[:, 7] = 0.0
    fe = FeedbackError(t, e, fit_spectral_noise(e, 0.01))
    s = math.radians(0.4) / math.sqrt(2.0)
    assert fe.bias_scale[6] == pytest.approx(s) and fe.bias_scale[7] == pytest.approx(s)
    draws = np.array([fe.realise(t[:10], np.random.default_rng(k))[0, 6:8] for k in range(400)])
    # 400 draws: the std of each channel within 4 standard errors (1/sqrt(800) relative)
    assert np.std(draws, axis=0) == pytest.approx([s, s], rel=4 / math.sqrt(800))


def test_the_model_form_term_is_the_mismatch_beyond_the_realisations() -> None:
    """Four segments: realisations scattered by 5 % (log), the recording 30 % above them on
    every segment. The model-form sd is the 30 % log offset less nothing but the scatter;
    when the recording is one more draw, it is near zero."""
    rng = np.random.default_rng(7)
    n, k = 12, 4
    base = np.array([1.0, 1.2, 0.9, 1.1])
    reps = [{"c": list(base * np.exp(0.05 * rng.standard_normal(k)))} for _ in range(n)]
    off = {"c": list(base * 1.3)}
    sd = model_form_log_sd(off, reps)["c"]
    # tolerance: the realisations' mean log on each segment is within ~0.03 of the truth
    assert sd == pytest.approx(math.log(1.3), abs=0.04)
    same = {"c": list(base * np.exp(0.05 * rng.standard_normal(k)))}
    assert model_form_log_sd(same, reps)["c"] < 0.06
    # one measured segment only: no term (cannot tell model error from chance)
    one = {"c": [1.0, float("nan"), float("nan"), float("nan")]}
    assert "c" not in model_form_log_sd(one, reps)
    segs = segments_of(0.0, 8.0, 4)
    assert len(segs) == 4 and segs[0][0] == 0.0 and segs[-1][1] > 8.0      # the end included
    assert all(abs((b - a) - 2.0) < 1e-6 for a, b in segs)
    assert segments_of(0.0, 8.0, 0) == ()


def test_the_model_form_term_widens_the_interval() -> None:
    v = list(np.exp(0.05 * np.random.default_rng(1).standard_normal(8)))
    med, lo, hi = claim_interval(v, 0.9)
    med2, lo2, hi2 = claim_interval(v, 0.9, extra_log_sd=0.2)
    assert med2 == med and lo2 < lo and hi2 > hi
    # log half-width: t_{0.95,7} sqrt(s^2 (1 + 1/8) + 0.2^2)
    s = float(np.std(np.log(v), ddof=1))
    from scipy.stats import t as student_t

    k = float(student_t.ppf(0.95, 7)) * math.sqrt(s * s * 1.125 + 0.04)
    assert math.log(hi2) - float(np.mean(np.log(v))) == pytest.approx(k, rel=1e-9)


def test_segment_figures_are_the_claims_measured_within_each_segment() -> None:
    from test_replay_closed_loop import _hover_refs

    from taqs.replay import Trajectory, evaluate_claims
    from taqs.replay._claims import segment_figures

    refs, rec = _hover_refs(20.0)
    rng = np.random.default_rng(4)
    st = rec.states.copy()
    st[:, 6] = np.radians(0.3) * rng.standard_normal(st.shape[0])
    st[:, 0] = 0.05 * np.sin(np.linspace(0, 9, st.shape[0]))
    tr = Trajectory.from_states(rec.t_s, st, thrust_n=rec.thrust_n, label="x")
    segs = segments_of(0.0, 20.0, 5)
    got = segment_figures(tr, refs, segs)
    for k, seg in enumerate(segs):
        for c in evaluate_claims(tr, refs, within=seg):
            want = c.measured if c.applicable else float("nan")
            assert got[c.claim.id][k] == pytest.approx(want, nan_ok=True, rel=1e-12)
    # the first segment (0-4 s) lies inside the 5 s settling: no hover figure there
    assert math.isnan(got["hover_position"][0]) and got["hover_position"][1] > 0


def test_the_monte_carlo_flies_the_armed_span_and_at_most_max_replay_s() -> None:
    """``mc_window``: the ground before arming and after disarming (beyond 3 s) is not
    replayed, and a span longer than ``max_replay_s`` is cut to its first seconds (with a
    note); the recording's own window is kept when it is armed throughout."""
    from taqs.replay import MonteCarloConfig, Trajectory
    from taqs.replay._montecarlo import ARM_MARGIN_S, mc_window

    t = np.arange(0.0, 200.0, 0.04)
    pos = np.zeros((t.size, 3))
    zero = np.zeros(t.size)
    armed = (t >= 20.0) & (t < 120.0)
    refs = References(t, pos, pos, pos, zero, zero, zero, t, np.zeros((t.size, 3)), armed)
    tr = np.arange(0.0, 201.0, 0.01)
    z3 = np.zeros((tr.size, 3))
    rec = Trajectory(tr, z3, z3, z3, z3)
    a, b, note = mc_window(rec, refs, MonteCarloConfig())
    # the 0.1 s grid of the armed test: within a grid step of the true arm/disarm times
    assert a == pytest.approx(20.0 - ARM_MARGIN_S, abs=0.11)
    assert b == pytest.approx(120.0 + ARM_MARGIN_S, abs=0.11)
    assert note == ""
    a2, b2, note2 = mc_window(rec, refs, MonteCarloConfig(max_replay_s=50.0))
    assert a2 == a and b2 == pytest.approx(a + 50.0) and "first 50 s" in note2
    always = References(t, pos, pos, pos, zero, zero, zero, t, np.zeros((t.size, 3)),
                        np.ones(t.size, bool))
    a3, b3, _ = mc_window(rec, always, MonteCarloConfig())
    assert (a3, b3) == (0.0, pytest.approx(200.96))
    with pytest.raises(ConfigError, match="max_replay_s"):
        MonteCarloConfig(max_replay_s=0.0)

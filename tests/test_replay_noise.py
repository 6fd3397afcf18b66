"""Issue 13: noise models, the estimate error in the loop, the disturbance process, Monte Carlo."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_replay_closed_loop import MD, _controller, _hover_refs, _params

from taqs.replay import identified_model, replay_closed_loop
from taqs.replay import Disturbance, fit_disturbance_process
from taqs.replay._feedback import FeedbackError, white_sigma
from taqs.replay._montecarlo import (
    ControllerSpec, McCaseSpec, MonteCarloConfig, auto_realisations, claim_interval,
    run_monte_carlo,
)
from taqs.replay._noise import (
    GaussMarkov, fit_gauss_markov, fit_spectral_noise, realise_gauss_markov,
)
from taqs.errors import ConfigError


def test_a_gauss_markov_process_is_recovered_within_its_standard_errors() -> None:
    truth = GaussMarkov(0.2, 0.5, 0.3)
    rng = np.random.default_rng(3)
    x = realise_gauss_markov([truth], 60_000, 0.01, rng)[:, 0]
    fit = fit_gauss_markov(x, 0.01)
    # 600 s of a 0.3 s process: ~2000 correlation times; 4 standard errors (the large-sample
    # ones of the fit, which this record length makes valid), and the 1/e-crossing estimate
    # of tau is read between lags: half a sample on top
    assert abs(fit.sigma - truth.sigma) < 4 * fit.sigma_std + 1e-3
    assert abs(fit.tau_s - truth.tau_s) < 4 * fit.tau_std_s + 0.005
    assert abs(fit.mean - truth.mean) < 4 * truth.sigma * math.sqrt(2 * 0.3 / 600)
    assert fit.sigma_std > 0 and fit.tau_std_s > 0


def test_white_noise_is_fitted_as_white_and_a_mask_is_respected() -> None:
    rng = np.random.default_rng(4)
    x = rng.standard_normal(20_000)
    fit = fit_gauss_markov(x, 0.01)
    assert fit.tau_s <= 0.0101           # one sample: no correlation
    mask = np.ones(x.size, bool)
    mask[:10_000] = False
    x2 = x.copy()
    x2[:10_000] = 100.0                  # garbage where the mask is off is not seen
    fit2 = fit_gauss_markov(x2, 0.01, mask)
    assert fit2.sigma == pytest.approx(1.0, rel=0.05)
    # too few samples: a zero process rather than a number from nothing
    assert fit_gauss_markov(x[:10], 0.01).sigma == 0.0
    with pytest.raises(ConfigError):
        fit_gauss_markov(x, 0.0)


def test_spectral_noise_reproduces_std_mean_and_colour() -> None:
    rng = np.random.default_rng(5)
    slow = realise_gauss_markov([GaussMarkov(0.0, 1.0, 1.0)], 30_000, 0.01, rng)[:, 0]
    fast = rng.standard_normal(30_000) * 0.5
    x = np.column_stack([slow + 2.0, fast])
    model = fit_spectral_noise(x, 0.01)
    y = model.realise(30_000, 0.01, np.random.default_rng(6))
    assert np.allclose(y.std(axis=0), model.std, rtol=1e-9)     # scaled to the fit
    # a stationary realisation's sample mean: within 3 sd of sqrt(2 tau / T) = 0.08 of it
    assert y[:, 0].mean() == pytest.approx(model.mean[0], abs=0.25)
    # colour: lag-1 autocorrelation of the slow channel near exp(-0.01), the fast one near 0
    r = [np.corrcoef(y[1:, j], y[:-1, j])[0, 1] for j in range(2)]
    assert r[0] > 0.95 and abs(r[1]) < 0.05


def test_white_sigma_reads_noise_under_a_smooth_signal() -> None:
    t = np.arange(0.0, 60.0, 0.01)
    rng = np.random.default_rng(7)
    x = 0.3 * np.sin(1.5 * t) + 0.004 * rng.standard_normal(t.size)
    # the second difference of the 1.5 rad/s sine is 2e-5 of its amplitude: 10 % on sigma
    assert white_sigma(x) == pytest.approx(0.004, rel=0.1)


def test_the_interval_covers_new_draws_90_percent_of_the_time() -> None:
    rng = np.random.default_rng(8)
    hits = 0
    trials = 400
    for _ in range(trials):
        v = np.exp(rng.normal(0.0, 0.2, 6))
        _med, lo, hi = claim_interval(v, 0.9)
        x = math.exp(rng.normal(0.0, 0.2))
        hits += lo <= x <= hi
    # a prediction interval of a log-normal: coverage 0.9; binomial sd over 400 is 1.5 %
    assert 0.85 < hits / trials < 0.95


def test_the_budget_chooses_the_realisations() -> None:
    cfg = MonteCarloConfig(flight_s_budget=1400.0, min_realisations=5, max_realisations=20)
    assert auto_realisations(100.0, 2, cfg) == 7            # a 100 s flight, 2 cases
    assert auto_realisations(100.0, 2, MonteCarloConfig()) == 5     # the default budget
    assert auto_realisations(600.0, 2, cfg) == 5            # the floor
    assert auto_realisations(10.0, 2, cfg) == 20            # the ceiling
    assert auto_realisations(100.0, 2, MonteCarloConfig(n_realisations=9)) == 9
    with pytest.raises(ConfigError):
        MonteCarloConfig(n_realisations=1)


def _fb(n_s: float, offset_rad: float, rate_white: float = 0.0) -> FeedbackError:
    t = np.arange(0.0, n_s, 0.01)
    e = np.zeros((t.size, 12))
    e[:, 6] = offset_rad
    model = fit_spectral_noise(e, 0.01)
    return FeedbackError(t, e, model, rate_white_rad_s=np.full(3, rate_white))


def test_an_estimate_error_fed_back_shows_in_the_compensated_hover() -> None:
    """The replayed controller holds its *estimate* level: an estimate off by 0.5 deg in roll
    leaves the vehicle 0.5 deg off the attitude setpoint, which perfect feedback hides."""
    refs, rec = _hover_refs(12.0)
    model = identified_model(_params(), MD)
    off = math.radians(0.5)
    fb = _fb(12.0, off)
    clean = replay_closed_loop(rec, refs, model, _controller())
    fed = replay_closed_loop(rec, refs, model, _controller(), feedback_error=fb.recorded_on)
    hover = {c.claim.id: c for c in clean.claims}["hover_roll_pitch_robust"]
    hover_fb = {c.claim.id: c for c in fed.claims}["hover_roll_pitch_robust"]
    assert hover.measured < 0.05                              # deg: perfect feedback
    # the integrating compensator drives the estimate to the setpoint: the truth sits 0.5 deg
    # off it (within 0.1 deg: the position loop moves the setpoint a little in response)
    assert hover_fb.measured == pytest.approx(0.5, abs=0.1)
    with pytest.raises(ConfigError, match="shape"):
        replay_closed_loop(rec, refs, model, _controller(),
                           feedback_error=lambda t: np.zeros((3, 12)))


def test_monte_carlo_gives_ordered_reproducible_intervals() -> None:
    refs, rec = _hover_refs(9.0)
    t = np.arange(0.0, 9.0, 0.01)
    air = t > 2.5
    like = Disturbance(t, np.zeros((t.size, 3)), 0.09, np.zeros((t.size, 3)), air)
    rng = np.random.default_rng(9)
    d = realise_gauss_markov([GaussMarkov(0.0, 0.3, 0.2)] * 3, t.size, 0.01, rng)
    d[~air] = 0.0
    proc = fit_disturbance_process(Disturbance(t, d, 0.09, 0.1 * d, air))
    assert proc.torque[0].sigma == pytest.approx(0.3, rel=0.35)   # 6.5 s of a 0.2 s process
    from taqs.controller import ControllerGains, NominalVehicle, PositionGains

    spec = McCaseSpec("as_flown", "test", ControllerSpec(
        ControllerGains(position=PositionGains(kzd=5.0, kzp=4.0)),
        NominalVehicle.from_metadata(MD), None, True), "robust", "realised")
    fb = _fb(9.0, 0.0, rate_white=0.004)
    mc = MonteCarloConfig(n_realisations=3, workers=1, seed=1)
    out = run_monte_carlo([spec], rec, refs, _params(), MD, feedback=fb, process=proc,
                          like=like, mc=mc)
    again = run_monte_carlo([spec], rec, refs, _params(), MD, feedback=fb, process=proc,
                            like=like, mc=mc)
    c = out[0]
    assert c.n == 3 and c.n_ok == 3 and c.b_sampled
    iv = c.intervals["hover_roll_pitch_robust"]
    assert 0 < iv.lo <= iv.median <= iv.hi
    assert iv.verdict in ("pass", "fail", "straddles")
    assert iv.values == again[0].intervals["hover_roll_pitch_robust"].values  # same seed


def test_the_mean_of_a_gauss_markov_fit_has_its_standard_error() -> None:
    """``mean_std`` is the scatter of the fitted mean over records of the same length, and
    ``with_mean_drawn`` draws the mean with that scatter (issue 13: the fitted trim and
    thrust-offset are one flight's estimates). 400 records of 20 s of a 0.3 s process: the
    sample std of 400 draws is within ~7 % (2 sigma) of the true one; 15 % allowed for the
    fit's own error in sigma and tau."""
    truth = GaussMarkov(0.2, 0.5, 0.3)
    rng = np.random.default_rng(5)
    x = realise_gauss_markov([truth] * 400, 2000, 0.01, rng)
    means = x.mean(axis=0)
    fit = fit_gauss_markov(x[:, 0], 0.01)
    assert fit.mean_std == pytest.approx(float(np.std(means, ddof=1)), rel=0.15)
    drawn = np.array([fit.with_mean_drawn(rng).mean for _ in range(400)])
    assert float(np.std(drawn, ddof=1)) == pytest.approx(fit.mean_std, rel=0.15)
    assert float(np.mean(drawn)) == pytest.approx(fit.mean, abs=4 * fit.mean_std / 20)
    # without a fit (no samples) nothing is drawn
    empty = GaussMarkov(0.0, 0.0, 0.01)
    assert math.isnan(empty.mean_std) and empty.with_mean_drawn(rng) == empty

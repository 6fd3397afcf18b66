"""Identification on flights with a known truth: synthetic (exact model), simulator samples."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from taqs.sysid import (
    IdentificationConfig, SyntheticTruth, VehicleConstants, identify, load_params, params_to_dict,
    synthetic_flight,
)
from taqs.errors import ConfigError

VEH = VehicleConstants(arm_length_m=0.325, k_f_m=0.0165)


@pytest.fixture(scope="module")
def synthetic_result():
    truth = replace(SyntheticTruth(), process_noise_rad_s2=0.2)
    data = synthetic_flight(truth, np.random.default_rng(7), duration_s=40.0)
    return truth, identify([data], VEH)


def test_synthetic_b_within_three_sigma_and_two_percent(synthetic_result) -> None:
    truth, res = synthetic_result
    for k, ch in enumerate(("phi", "theta")):
        p = res.parameters[f"b_{ch}"]
        # the model is exact here: 3 standard errors (0.3 % chance each of a false alarm)
        assert abs(p.value - truth.b[k]) < 3 * p.std, (ch, p)
        assert abs(p.value / truth.b[k] - 1) < 0.02
        assert p.status == "identified"
    # yaw: excitation 4x weaker relative to the noise; only the interval is checked
    p = res.parameters["b_psi"]
    assert p.value is None or abs(p.value - truth.b[2]) < 3 * p.std
    assert res.parameters["a_phi1"].value == pytest.approx(res.parameters["b_phi"].value / 0.325)


def test_synthetic_actuator_recovered(synthetic_result) -> None:
    truth, res = synthetic_result
    # 3 ms: about a third of a sample, the resolution the lag/delay split allows at 100 Hz
    assert abs(res.parameters["tau_m"].value - truth.tau_m_s) < 0.003
    assert abs(res.parameters["delay"].value - truth.delay_s) < 0.003


def test_synthetic_validation_fit_is_reported(synthetic_result) -> None:
    _, res = synthetic_result
    f = res.fits["phi"]
    assert f.validation is not None and f.validation.n_samples > 100
    # the model is exact: the held-out 2 s rate simulation must explain most of the signal
    assert f.validation.vaf_pct > 80.0
    assert 0.0 <= f.validation.theil_u < 0.3
    assert res.segments and res.segments[0].n_samples > 1000


def test_standard_error_matches_monte_carlo_spread() -> None:
    # 10 seeds of a short synthetic flight: the spread of b_phi around the truth must match
    # the reported (Newey-West) standard error within a factor 1.8 (10 samples: the ratio
    # of a sample std to the true one lies in [0.55, 1.45] with 95 % probability)
    truth = replace(SyntheticTruth(), process_noise_rad_s2=0.2)
    cfg = IdentificationConfig(output_error=False, validation_fraction=0.0)
    est, se = [], []
    for seed in range(10):
        data = synthetic_flight(truth, np.random.default_rng(100 + seed), duration_s=12.0)
        p = identify([data], VEH, cfg).parameters["b_phi"]
        est.append(p.value)
        se.append(p.std)
    spread = float(np.sqrt(np.mean((np.array(est) - truth.b[0]) ** 2)))
    ratio = float(np.median(se)) / spread
    assert 1 / 1.8 < ratio < 1.8, (ratio, est, se)


def test_grounded_flight_gives_no_number() -> None:
    data = synthetic_flight(SyntheticTruth(), np.random.default_rng(1), duration_s=10.0)
    grounded = replace(data, z_m=np.full(data.n, 0.11))   # never leaves the ground
    res = identify([grounded], VEH)
    assert not res.success and not res.parameters
    assert any(w.code == "no_segments" and "never leaves the ground" in w.message
               for w in res.warnings)


def test_unexcited_channel_is_flagged() -> None:
    # no excitation and almost no noise: u is nearly zero; b_psi cannot be a confident number
    truth = replace(SyntheticTruth(), process_noise_rad_s2=0.02)
    data = synthetic_flight(truth, np.random.default_rng(2), duration_s=20.0, excitation=0.0)
    res = identify([data], VEH)
    flagged = {w.channel for w in res.warnings if w.code in ("not_identified",
                                                              "low_excitation")}
    assert flagged, res.warnings
    for ch in flagged:
        p = res.parameters[f"b_{ch}"]
        assert p.status in ("weak", "not_identified")


def test_two_flights_share_b_and_get_own_trims() -> None:
    truth = replace(SyntheticTruth(), process_noise_rad_s2=0.2)
    d1 = synthetic_flight(truth, np.random.default_rng(3), duration_s=25.0, name="a")
    d2 = synthetic_flight(replace(truth, d=(-0.05, 0.04, 0.0)), np.random.default_rng(4),
                          duration_s=25.0, name="b")
    res = identify([d1, d2], VEH, IdentificationConfig(output_error=False))
    tr = res.trims["d_phi"]
    # trims within 0.02 rad/s^2 (about 3 standard errors) of their truths
    assert abs(tr[0] - 0.05) < 0.02 and abs(tr[1] + 0.05) < 0.02
    assert abs(res.parameters["b_phi"].value / truth.b[0] - 1) < 0.02


def test_params_round_trip(synthetic_result, tmp_path) -> None:
    _, res = synthetic_result
    doc = params_to_dict(res, [{"path": "x.mcap", "sha256": "0" * 64}])
    text = json.dumps(doc, allow_nan=False)          # strict JSON: no NaN anywhere
    for key in ("parameters", "fit", "segments", "warnings", "source"):
        assert key in doc
    assert doc["source"]["logs"][0]["sha256"] == "0" * 64 and doc["source"]["version"]
    for name in ("b_phi", "b_theta", "b_psi", "a_phi1", "tau_m", "delay"):
        assert set(doc["parameters"][name]) >= {"value", "std", "unit"}
    assert set(doc["fit"]["phi"]) >= {"train", "validation"}
    path = tmp_path / "P.json"
    path.write_text(text)
    loaded = load_params(path)
    assert loaded.get("b_phi") == pytest.approx(res.parameters["b_phi"].value, rel=1e-7)
    assert load_params(doc).b[0] == loaded.b[0]
    with pytest.raises(ConfigError, match="schema"):
        load_params({**doc, "schema": "other/1"})
    with pytest.raises(ConfigError, match="not JSON"):
        bad = tmp_path / "bad.json"
        bad.write_text("{")
        load_params(bad)
    with pytest.raises(ConfigError, match="b_phi.value"):
        load_params({**doc, "parameters": {"b_phi": {"value": "x", "unit": "1"}}})


def test_saturated_stretch_is_excluded_and_warned() -> None:
    from taqs.sysid import select_segments
    data = synthetic_flight(SyntheticTruth(), np.random.default_rng(0), duration_s=20.0)
    thr = data.thrust_cmd_n.copy()
    thr[500:700, 0] = 7.0                       # rotor 1 at its declared limit, 5 s to 7 s
    sat = replace(data, thrust_cmd_n=thr, thrust_max_n=7.0)
    mask, segs = select_segments(sat, IdentificationConfig())
    t = sat.t_s
    # no used sample within the saturated stretch or the 0.2 s after it
    assert not mask[(t >= 5.0) & (t < 7.2)].any()
    assert len(segs) == 2 and segs[0].saturated_fraction == pytest.approx(0.1, abs=0.01)
    assert any(w.code == "saturation" for w in identify([sat], VEH).warnings)


def test_saturated_samples_stay_only_where_the_log_records_what_was_applied() -> None:
    """A rotor at its limit: when the logged u1..u4 are what the clipped rotor commands apply
    (the mixer's output, u = f M as on the unsaturated samples) the samples stay; when the
    log keeps the controller's demand (u unchanged, thrust clipped) they go, with 0.2 s."""
    from taqs.sysid import select_segments
    data = synthetic_flight(SyntheticTruth(), np.random.default_rng(0), duration_s=20.0)
    thr = data.thrust_cmd_n.copy()
    thr[500:700, 0] = 7.0                       # rotor 1 at its declared limit, 5 s to 7 s
    f1, f2, f3, f4 = thr.T           # u of the clipped rotors ('+' frame, the synthetic mixer)
    applied = np.column_stack([f2 - f4, f1 - f3, f1 - f2 + f3 - f4, thr.sum(axis=1)])
    t = data.t_s
    inside = (t >= 5.0) & (t < 7.0)
    kept = replace(data, thrust_cmd_n=thr, u_cmd=applied, thrust_max_n=7.0)
    mask, _ = select_segments(kept, IdentificationConfig())
    assert mask[inside].mean() > 0.95
    demand = replace(data, thrust_cmd_n=thr, thrust_max_n=7.0)   # u: the unclipped demand
    mask, _ = select_segments(demand, IdentificationConfig())
    assert not mask[(t >= 5.0) & (t < 7.2)].any()
    # the old rule drops them even when they were applied
    mask, _ = select_segments(kept, IdentificationConfig(saturated_samples="exclude"))
    assert not mask[inside].any()


def test_long_flight_chooses_actuator_on_a_stretch_and_fits_all() -> None:
    # 250 s (25 000 rows > 20 000): (tau_m, delay) chosen on the most excited 200 s
    truth = replace(SyntheticTruth(), process_noise_rad_s2=0.2)
    data = synthetic_flight(truth, np.random.default_rng(5), duration_s=250.0)
    res = identify([data], VEH, IdentificationConfig(validation_fraction=0.0))
    assert abs(res.value("tau_m") - truth.tau_m_s) < 0.002      # a fifth of a sample
    assert abs(res.value("delay") - truth.delay_s) < 0.002
    p = res.parameters["b_phi"]
    assert abs(p.value - truth.b[0]) < 3 * p.std
    # theta is fitted on every usable sample, not on the 200 s stretch
    assert sum(s.n_samples for s in res.segments) > 24_000
    assert res.fits["phi"].n_train > 24_000


def test_cropping_a_flight_to_its_used_span_changes_no_number(monkeypatch) -> None:
    """The design keeps a flight from 10 s before its first used sample to 10 s after its
    last (speed); the filters' and the lag's start transients are gone by then, so every
    value and std is the whole flight's to 1e-9 relative (measured: 0 with only the tail
    cut, 2e-11 with the head)."""
    import taqs.sysid._attitude as att
    truth = replace(SyntheticTruth(), process_noise_rad_s2=0.2)
    data = synthetic_flight(truth, np.random.default_rng(3), duration_s=70.0)
    armed = data.armed.copy()
    armed[: 1500] = False                       # 15 s on the ground before and after
    armed[-1500:] = False
    data = replace(data, armed=armed)
    cfg = IdentificationConfig(output_error=False, validation_fraction=0.0)
    cropped = identify([data], VEH, cfg)
    monkeypatch.setattr(att, "_CROP_MARGIN_S", 1e9)
    whole = identify([data], VEH, cfg)
    for name, p in whole.parameters.items():
        q = cropped.parameters[name]
        assert p.status == q.status, name
        for a, b in ((p.value, q.value), (p.std, q.std)):
            if a is not None:
                assert b == pytest.approx(a, rel=1e-9, abs=1e-300), name

"""Accuracy and consistency of the EKF replay on a peer flight, against /ground_truth.

The hover flight of the independent recorder (68 s: ground, take-off at 1.7 s, hover at
0.5 m, landing) is replayed with the default configuration. The tolerances are the issue's
targets (airborne RMS: roll, pitch 0.3 deg, yaw 1 deg, horizontal velocity 0.05 m/s, height
0.02 m; NIS inside its 95 % bounds at least 90 % of the time per sensor); the values measured
are 5 to 20 times smaller (docs/estimation.md), so the tests fail on a real regression, not on
noise. Corrupted copies (spikes, dropouts) are made here from the good log.
"""

from __future__ import annotations

import numpy as np
import pytest

from taqs.estimation import EkfConfig, run_ekf
from taqs.errors import ConfigError, MissingTopicError

REAL_SENSORS = ("sonar", "flow", "mag", "position")


@pytest.fixture(scope="module")
def flight(peer_ros2):
    from taqs.flightlog import read_flight

    return read_flight(peer_ros2)


@pytest.fixture(scope="module")
def result(flight):
    return run_ekf(flight, smooth=True)


def test_airborne_accuracy_meets_targets(result) -> None:
    for which in ("filtered", "smoothed"):
        a = result.accuracy[which]
        assert a.n > 5000  # airborne samples: 63 s at 100 Hz
        assert a.roll_deg <= 0.3 and a.pitch_deg <= 0.3, (which, a)
        assert a.yaw_deg <= 1.0, (which, a)
        assert a.velocity_h_m_s <= 0.05, (which, a)
        assert a.height_m <= 0.02, (which, a)


def test_smoother_is_better_than_filter(result) -> None:
    f, s = result.accuracy["filtered"], result.accuracy["smoothed"]
    for name in ("roll_deg", "pitch_deg", "yaw_deg", "velocity_h_m_s", "height_m"):
        assert getattr(s, name) < getattr(f, name), name
    assert result.states.smoothed and not result.filtered.smoothed
    # smoothing uses more data: its uncertainty is nowhere larger than the filter's
    assert np.all(result.states.sigma <= result.filtered.sigma * (1 + 1e-9) + 1e-12)


def test_nis_within_bounds_for_each_sensor(result) -> None:
    for name in REAL_SENSORS:
        c = result.consistency[name]
        assert c.n_used > 500, c
        assert c.within_bounds >= 0.90, c
        assert 0.7 * c.dof < c.nis_mean < 1.5 * c.dof, c


def test_landed_constraints_are_marked_pseudo(result) -> None:
    assert result.consistency["zupt"].pseudo and result.consistency["level"].pseudo
    assert not any(result.consistency[s].pseudo for s in REAL_SENSORS)
    assert result.consistency["zupt"].n_used > 50  # before take-off and after landing


def test_nees_reported_against_ground_truth(result) -> None:
    for which in ("filtered", "smoothed"):
        for block in ("position", "velocity", "attitude"):
            s = result.nees[which][block]
            assert s.n == result.states.t_s.size
            # heavy tails at touch-down aside, most samples sit inside the 95 % bounds
            assert s.within_bounds > 0.7, s


def test_starts_on_the_ground_without_a_jump(result) -> None:
    st = result.filtered
    first = st.t_s < 1.5  # before take-off at 1.7 s
    # the landed height of the profile, no step: within 1 cm and moving by < 1 mm per sample
    assert np.all(np.abs(st.position_m_W[first, 2] - 0.11) < 0.01)
    assert np.max(np.abs(np.diff(st.position_m_W[first], axis=0))) < 1e-3
    assert np.all(np.linalg.norm(st.velocity_m_s_W[first], axis=1) < 0.02)
    assert np.all(np.abs(np.degrees(st.euler_rad[first])) < 0.3)


def test_no_echo_and_quality_zero_are_counted_not_fused(result) -> None:
    assert result.consistency["sonar"].skipped["no_echo"] > 0
    assert result.consistency["flow"].skipped["low_quality"] > 0
    # on the ground the flow is outside its working range (landed height 0.11 m < 0.15 m)
    assert result.consistency["flow"].n_out_of_range > 0


def _corrupt(flight, rng):
    topics = {k: v.copy() for k, v in flight.topics.items()}
    son = topics["/sonar"]
    air = np.flatnonzero((son.index > 5) & (son.index < 60))
    spikes = rng.choice(air, size=40, replace=False)
    son.iloc[spikes, son.columns.get_loc("range_m")] += rng.choice([-0.3, 0.4, 1.5], size=40)
    # a 3 s sonar dropout and a 3 s flow dropout (quality 0) in hover
    son.loc[(son.index > 20) & (son.index < 23), "range_m"] = np.inf
    fl = topics["/flow"]
    fl.loc[(fl.index > 30) & (fl.index < 33), "quality"] = 0
    fair = np.flatnonzero((fl.index > 5) & (fl.index < 60))
    fsp = rng.choice(fair, size=30, replace=False)
    fl.iloc[fsp, fl.columns.get_loc("flow_x_rad_s")] += 3.0
    mag = topics["/mag"]
    msp = rng.choice(np.flatnonzero(mag.index > 5), size=30, replace=False)
    mag.iloc[msp, mag.columns.get_loc("mag_x_t")] += 3e-5  # a field-sized disturbance
    return topics, len(spikes), len(fsp)


def test_spikes_and_dropouts_do_not_pull_the_estimate_off(flight, result) -> None:
    topics, n_sonar_spikes, n_flow_spikes = _corrupt(flight, np.random.default_rng(7))
    bad = run_ekf(topics, smooth=True)
    # most injected spikes are rejected by the innovation gate (small ones may pass unnoticed)
    assert bad.consistency["sonar"].n_rejected >= 0.8 * n_sonar_spikes
    assert bad.consistency["flow"].n_rejected >= 0.8 * n_flow_spikes
    for which in ("filtered", "smoothed"):
        a = bad.accuracy[which]
        assert a.roll_deg <= 0.3 and a.pitch_deg <= 0.3 and a.yaw_deg <= 1.0, a
        assert a.velocity_h_m_s <= 0.05 and a.height_m <= 0.02, a
        # and it stays close to the clean replay: within 2x of its errors plus 5 mm / 1 cm/s
        g = result.accuracy[which]
        assert a.height_m <= 2 * g.height_m + 0.005
        assert a.velocity_h_m_s <= 2 * g.velocity_h_m_s + 0.01


def test_progress_is_reported_monotonically(flight) -> None:
    seen: list[tuple[int, int]] = []
    short = {k: v.loc[v.index < 10] for k, v in flight.topics.items()}
    run_ekf(short, smooth=True, progress=lambda d, t: seen.append((d, t)))
    done = [d for d, _ in seen]
    assert done == sorted(done) and done[-1] == seen[-1][1] and len(seen) > 2


def test_missing_imu_is_a_profile_error(flight) -> None:
    topics = {k: v for k, v in flight.topics.items() if k != "/imu"}
    with pytest.raises(MissingTopicError, match="/imu"):
        run_ekf(topics)


def test_config_checks_and_overrides() -> None:
    with pytest.raises(ConfigError, match="sonar_sigma_m"):
        EkfConfig(sonar_sigma_m=-1.0)
    with pytest.raises(ConfigError, match="unknown EKF parameter 'sonar_sigma'"):
        EkfConfig.from_mapping({"sonar_sigma": 0.1}, source="noise.toml")
    with pytest.raises(ConfigError, match="must be a number"):
        EkfConfig.from_mapping({"sonar_sigma_m": "0.1"}, source="noise.toml")
    cfg = EkfConfig.from_mapping({"sonar_sigma_m": 0.02, "noise_adaptation_iterations": 0})
    assert cfg.sonar_sigma_m == 0.02 and cfg.noise_adaptation_iterations == 0
    assert cfg.flow_sigma_rad_s == EkfConfig().flow_sigma_rad_s

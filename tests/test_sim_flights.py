"""Simulated flights: determinism, a stable hover, the log's contract, the CLI, the samples."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from taqs.flightlog import profile_columns, read_flight
from taqs.sim import SAMPLE_GAINS, simulate
from taqs.sim._excitation import ExcitationPlan
from taqs.sim._references import SQUARE_X, SQUARE_Y, SQUARE_Z, TAKEOFF_LANDING_Z
from taqs.cli.main import main as taqs_main
from taqs.errors import ConfigError


@pytest.fixture(scope="module")
def hover():
    return simulate("hover", 7, duration_s=22.0)


def test_deterministic_by_seed(hover) -> None:
    again = simulate("hover", 7, duration_s=22.0).flight
    other = simulate("hover", 8, duration_s=22.0).flight
    for topic, df in hover.flight.topics.items():
        pd.testing.assert_frame_equal(df, again.topics[topic])
    assert not np.allclose(hover.flight.topics["/imu"].values[:100],
                           other.topics["/imu"].values[:100])


def test_hover_closed_loop_is_stable(hover) -> None:
    gt = hover.flight.topics["/ground_truth"]
    late = gt.loc[15.0:]
    # take-off at 6 s to 0.5 m: 9 s later it holds height and stays level
    assert late["z_m"].between(0.44, 0.56).all()
    assert np.degrees(late[["phi_rad", "theta_rad"]].abs().values).max() < 3.0
    assert np.hypot(late["x_m"], late["y_m"]).max() < 0.5
    assert late[["vx_m_s", "vy_m_s", "vz_m_s"]].abs().values.max() < 0.3


def test_onboard_estimate_tracks_the_truth_but_is_not_it(hover) -> None:
    est = hover.flight.topics["/state_estimate"].loc[8.0:]
    gt = hover.flight.topics["/ground_truth"].loc[8.0:]
    att = np.degrees(est[["phi_rad", "theta_rad"]].values - gt[["phi_rad", "theta_rad"]].values)
    rms = np.sqrt(np.mean(att ** 2))
    assert 0.01 < rms < 1.0                         # a complementary filter: near, not equal
    assert np.sqrt(np.mean((est["z_m"] - gt["z_m"]) ** 2)) < 0.02
    assert est["thrust1_n"].isna().all()             # the onboard estimate knows no thrusts


def test_log_follows_the_contract(hover) -> None:
    f = hover.flight
    for topic, df in f.topics.items():
        assert list(df.columns) == profile_columns(topic), topic
        assert df.index.name == "t_s" and df.index.is_monotonic_increasing
    assert f.topics["/imu"].index[0] == 0.0
    assert f.topics["/flow"]["quality"].dtype == np.uint8
    assert f.topics["/control"]["armed"].dtype == bool
    veh, fl = f.metadata["taqs.vehicle"], f.metadata["taqs.flight"]
    assert float(veh["mass_kg"]) == 1.5 != hover.truth.mass_kg     # nominal, not true
    assert veh["frame"] == "plus" and veh["rotor2_y_m"] == repr(0.325)
    assert (fl["case"], fl["controller"], fl["seed"]) == ("hover", "robust", "7")
    assert float(f.metadata["taqs.controller"]["kzd"]) == SAMPLE_GAINS.position.kzd
    # start at rest: position (0, 0, 0.11), level, yaw 0 (the profile's W)
    np.testing.assert_allclose(f.topics["/ground_truth"].iloc[0][["x_m", "y_m", "z_m", "phi_rad",
                                                                  "theta_rad", "psi_rad"]],
                               [0, 0, 0.11, 0, 0, 0], atol=1e-12)


def test_paper_references() -> None:
    # continuity (z_d2 = -0.39) and the exact derivatives of each piece
    for ax in (SQUARE_X, SQUARE_Y, SQUARE_Z, TAKEOFF_LANDING_Z):
        for t in (ax.t1, ax.t2):
            a, b = ax(t - 1e-9), ax(t + 1e-9)
            assert a[0] == pytest.approx(b[0], abs=1e-6) and a[1] == pytest.approx(b[1], abs=1e-6)
        for t in (ax.t1 + 0.7, ax.t2 + 1.3):
            h = 1e-5
            assert ax(t)[1] == pytest.approx((ax(t + h)[0] - ax(t - h)[0]) / (2 * h), abs=1e-7)
            assert ax(t)[2] == pytest.approx((ax(t + h)[1] - ax(t - h)[1]) / (2 * h), abs=1e-6)
    assert SQUARE_Z(8.0)[0] == pytest.approx(0.11) and SQUARE_Z(60.0)[0] == pytest.approx(0.5, abs=1e-6)
    assert SQUARE_X(70.0)[0] == pytest.approx(-2.0, abs=1e-6)
    assert TAKEOFF_LANDING_Z(200.0)[0] == pytest.approx(0.11)


def test_excitation_plan_channels_are_orthogonal() -> None:
    plan = ExcitationPlan(t_start_s=0.0)
    _t0, tab = plan.table()
    assert np.abs(tab).max(axis=0) == pytest.approx(
        np.maximum(plan.doublet_amplitude_n, plan.multisine_amplitude_n), rel=0.02)
    ms = tab[round(plan.doublet_end_s * 100):][:1000]    # one multisine period (10 s)
    c = np.corrcoef(ms.T)
    assert np.abs(c[np.triu_indices(3, 1)]).max() < 0.05   # interleaved harmonics
    assert plan.t_end_s - plan.t_start_s >= 60.0


def test_bad_arguments() -> None:
    with pytest.raises(ConfigError, match="case"):
        simulate("loop", 1)
    with pytest.raises(ConfigError, match="controller"):
        simulate("hover", 1, controller="lqr")


def test_cli_writes_log_and_truth(tmp_path, capsys) -> None:
    out = tmp_path / "h.mcap"
    rc = taqs_main(["simulate", "hover", "--seed", "3", "--duration", "8", "--encoding", "json",
                    "--out", str(out)])
    assert rc == 0
    f = read_flight(out)
    assert f.encoding == "json" and f.metadata["taqs.flight"]["seed"] == "3"
    truth = json.loads((tmp_path / "h.truth.json").read_text())
    assert truth["vehicle"]["mass_kg"] == pytest.approx(1.53)
    assert truth["vehicle"]["b_phi"] == pytest.approx(0.325 / 0.0312, rel=1e-3)
    assert truth["seed"] == 3 and truth["case"] == "hover"
    assert truth["parameters"]["b_theta"]["value"] == pytest.approx(truth["vehicle"]["b_theta"])
    assert truth["parameters"]["tau_m"] == {"value": 0.035, "unit": "s"}
    assert taqs_main(["simulate", "hover", "--out", str(tmp_path / "no" / "x.mcap")]) == 4


def test_committed_samples_are_there_and_small(data_dir) -> None:
    from taqs.sim.make_samples import SAMPLES

    total = 0
    for s in SAMPLES:
        p = data_dir / "samples" / f"{s.name}.mcap"
        assert p.exists(), p
        assert (data_dir / "samples" / f"{s.name}.truth.json").exists()
        total += p.stat().st_size
    assert total < 30e6


def test_committed_samples_are_what_the_code_makes(data_dir, capsys) -> None:
    """``make_samples --check`` over every sample: the committed flights are what the simulator
    makes now, to SAME_FLIGHT_RTOL (1e-9 of each column's scale: floating-point reordering
    across refactors and numba builds stays near 1e-12; any change of the model, the controller
    or a seed moves values by 1e-6 and more), and the truth files byte for byte."""
    from taqs.sim.make_samples import main as make_samples

    assert make_samples(["--check", "--out", str(data_dir / "samples")]) == 0, \
        capsys.readouterr().err


def test_sample_check_tells_another_flight_apart(data_dir) -> None:
    """The tolerance of the check is not blind: two different committed flights differ."""
    from taqs.sim.make_samples import SAME_FLIGHT_RTOL, _flight_difference

    d = _flight_difference(data_dir / "samples" / "hover_pd.mcap",
                           data_dir / "samples" / "hover_robust.mcap")
    assert d is None or d > 1e3 * SAME_FLIGHT_RTOL


def test_excitation_is_in_the_applied_input() -> None:
    r = simulate("excitation", 4, duration_s=24.0)
    c = r.flight.topics["/control"]
    plan = r.spec.excitation
    t0, tab = plan.table()
    seg = c.loc[t0 + 0.5:23.0]
    k = np.rint((seg.index.values - t0) * 100).astype(int)
    du = tab[k]
    applied = seg[["u1_n", "u2_n", "u3_n"]].values
    pd_sc = (seg[["u_pd1_n", "u_pd2_n", "u_pd3_n"]].values
             + seg[["u_sc1_n", "u_sc2_n", "u_sc3_n"]].values)
    # u = u_pd + u_sc + excitation wherever the mixer did not saturate (it does not here)
    np.testing.assert_allclose(applied, pd_sc + du, atol=1e-9)
    assert np.abs(du[:, 0]).max() == pytest.approx(plan.doublet_amplitude_n[0])
    assert r.flight.metadata["taqs.flight"]["excitation_start_s"] == repr(14.0)


def test_reproduce_page_claims_hold_for_the_loops() -> None:
    # docs/reproduce-paper.md says: the paper's height loop is unstable on the true plant at
    # 25 Hz, the nearest gains' is stable and damped; every loop of the nearest gains is stable
    from taqs.controller import ControllerGains
    from taqs.replay.reproduce import loop_rows

    paper = {name: (stable, zeta) for _, name, stable, _, zeta in
             loop_rows(ControllerGains(), "paper")}
    near = {name: (stable, zeta) for _, name, stable, _, zeta in loop_rows(SAMPLE_GAINS, "n")}
    assert paper["height"][0] is False
    assert near["height"][0] is True and near["height"][1] > 0.5
    assert all(stable for stable, _ in near.values())


@pytest.mark.parametrize("encoding", ["ros2", "json"])
def test_simulated_flight_survives_write_and_read(hover, tmp_path, encoding) -> None:
    from taqs.flightlog import write_flight

    path = tmp_path / f"h_{encoding}.mcap"
    write_flight(hover.flight, path, encoding)
    back = read_flight(path)
    assert back.metadata == hover.flight.metadata
    for topic, df in hover.flight.topics.items():
        got = back.topics[topic]
        np.testing.assert_array_equal(got.index.values, df.index.values)
        if topic == "/sonar" and encoding == "ros2":
            # sensor_msgs/Range holds float32: float32 rounding, NaN (no echo) kept
            np.testing.assert_allclose(got.values, df.values.astype(np.float32), rtol=0,
                                       atol=0, equal_nan=True)
        else:
            pd.testing.assert_frame_equal(got, df, check_exact=True)


def test_hard_world_turbulence_and_gyro_in_the_loop() -> None:
    """The hard world: drawn per seed within the documented ranges, coloured torques that
    move the true rates far more than the kind world's, the controller on the logged gyro."""
    from taqs.sim import WorldParams
    w = WorldParams.hard(5)
    assert w.gyro_in_loop and w.name == "hard"
    assert all(0.1 <= r <= 0.5 for r in w.turb_rms_rad_s2[:2])
    assert all(0.15 <= t <= 0.6 for t in w.turb_tau_s)
    turb, _ = w.draw_torques(np.random.default_rng(0), 200_000, 0.01)
    # RMS within 5 % (200 000 samples of a process correlated over <= 60 samples: ~2 %)
    np.testing.assert_allclose(turb.std(axis=0), w.turb_rms_rad_s2, rtol=0.05)
    lag = round(w.turb_tau_s[0] / 0.01)      # autocorrelation e^-1 at one tau
    c = np.corrcoef(turb[:-lag, 0], turb[lag:, 0])[0, 1]
    assert c == pytest.approx(np.exp(-1), abs=0.03)
    kind = simulate("hover", 3, duration_s=20.0)
    hard = simulate("hover", 3, duration_s=20.0, world="hard")
    assert hard.flight.metadata["taqs.flight"]["world"] == "hard"
    assert "world" not in kind.flight.metadata["taqs.flight"]
    assert hard.truth.rotor_thrust_scale != (1.0,) * 4
    air = slice(1200, 1800)                     # hovering
    ax = int(np.argmax(hard.world.turb_rms_rad_s2[:2]))   # the more turbulent axis
    col = ("p_rad_s", "q_rad_s")[ax]
    gk = kind.flight.topics["/ground_truth"][col].to_numpy()[air]
    gh = hard.flight.topics["/ground_truth"][col].to_numpy()[air]
    # the loop rejects much of it; seed 3 (0.36 rad/s^2 RMS about y): 1.9 times the kind
    # world's rate RMS, which is mostly the kind world's own gyro-noise jitter
    assert gh.std() > 1.5 * gk.std()
    assert hard.truth_dict()["world"]["name"] == "hard"


def test_simulate_command_flies_the_hard_world_when_asked(tmp_path) -> None:
    """``taqs simulate --world hard`` flies the hard world (its truth says so: the rate loop on
    the logged gyro, turbulence drawn per seed); the default is the kind world of the samples."""
    assert taqs_main(["simulate", "hover", "--seed", "3", "--duration", "4", "--world", "hard",
                      "--out", str(tmp_path / "h.mcap")]) == 0
    assert taqs_main(["simulate", "hover", "--seed", "3", "--duration", "4",
                      "--out", str(tmp_path / "k.mcap")]) == 0
    hard = json.loads((tmp_path / "h.truth.json").read_text())
    kind = json.loads((tmp_path / "k.truth.json").read_text())
    assert hard["world"]["name"] == "hard" and hard["world"]["gyro_in_loop"] is True
    assert len(hard["world"]["turb_rms_rad_s2"]) == 3 and min(hard["world"]["turb_rms_rad_s2"]) > 0
    assert not kind.get("world")  # the kind world writes no world block
    # rotor scatter: the hard vehicle's thrust_to_mass is not the nominal 1/m
    assert hard["parameters"]["thrust_to_mass"]["value"] != \
        pytest.approx(kind["parameters"]["thrust_to_mass"]["value"], rel=1e-6)

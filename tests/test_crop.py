"""``flightlog.crop`` and ``taqs crop``: a window of a log as a small, anonymised fixture."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from taqs.flightlog import Flight, import_ulog, read_flight, write_flight
from taqs.flightlog._crop import ANON_ORIGIN, ANON_T0_NS, crop_flight, shift_gnss
from taqs.sysid import VehicleConstants, channel_data_from_flight, identify
from taqs.testing import assert_params_close

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "data" / "samples" / "excitation.mcap"
X500 = ROOT / "data" / "real" / "ulog" / "auterion_x500v2_fmuv6xrt_mission_failsafe_badmsgid.ulg"
WINDOW = (20.0, 50.0)   # inside the excitation (14 s to 74 s), airborne throughout
B = ("b_phi", "b_theta", "b_psi")


@pytest.fixture
def sample(taqs_sample) -> Flight:
    """The identification sample, through the project's own pytest plugin (``testing``)."""
    return taqs_sample("excitation")


def _all_metadata_text(f: Flight) -> str:
    return json.dumps(f.metadata, sort_keys=True)


def test_cropped_sample_reads_back_strictly_and_equals_the_crop(sample, tmp_path):
    small = crop_flight(sample, *WINDOW, topics=["/imu", "/control", "/state_estimate"],
                        anonymise=True)
    out = tmp_path / "small.mcap"
    write_flight(small, out)
    back = read_flight(out, strict=True)   # strict: any error finding raises
    assert back.equals(small)              # values bit for bit, index, t0, metadata, types
    assert set(back.topics) == {"/imu", "/control", "/state_estimate"}
    assert back.t0_ns == ANON_T0_NS
    imu, src = back.topics["/imu"], sample.topics["/imu"]
    sel = src[(src.index >= WINDOW[0]) & (src.index <= WINDOW[1])]
    np.testing.assert_array_equal(imu.to_numpy(), sel.to_numpy())
    # re-based: whole nanoseconds from the first kept stamp, which is the window start here
    np.testing.assert_allclose(imu.index.to_numpy(), sel.index.to_numpy() - WINDOW[0],
                               atol=1e-9)
    assert imu.index[0] == 0.0
    fl = back.metadata["taqs.flight"]
    assert float(fl["excitation_start_s"]) == pytest.approx(14.0 - WINDOW[0], abs=1e-9)
    assert float(fl["duration_s"]) == pytest.approx(WINDOW[1] - WINDOW[0], abs=1e-9)
    assert back.metadata["taqs.crop"]["rule"] == "taqs.anonymise/1"
    assert back.metadata["taqs.vehicle"]["vehicle_id"] == "anonymous"
    assert out.stat().st_size < SAMPLE.stat().st_size / 3


def test_cropped_sample_identifies_the_same_b_as_the_full_flight_window(sample, tmp_path,
                                                                       taqs_sample_truth):
    """Identification of the written crop equals that of the full flight cut to the same window.

    Two ways to take the full flight's window. (1) ``crop_flight`` in memory, then identify:
    equal to the file's result exactly (tolerance 1e-9 as the issue asks; measured 0).
    (2) sysid's own window, ``ChannelData.slice`` of the whole flight's grid: the same held
    commands sample for sample (sysid holds /control onto the IMU grid with a 1 us tolerance, so
    a grid point 4e-13 s before a stamp takes that stamp's command) and the same b_i to 1e-9
    (the rest differs by float rounding of the interpolation, 1e-12).
    """
    veh = VehicleConstants.from_metadata(sample.metadata)
    out = tmp_path / "small.mcap"
    write_flight(crop_flight(sample, *WINDOW, topics=["/imu", "/control", "/state_estimate"],
                             anonymise=True), out)
    cd_crop = channel_data_from_flight(read_flight(out, strict=True))
    from_file = identify([cd_crop], veh)
    in_memory = identify([channel_data_from_flight(crop_flight(sample, *WINDOW))], veh)
    assert from_file.success and in_memory.success
    for k in B:
        assert abs(from_file.parameters[k].value - in_memory.parameters[k].value) <= 1e-9, k
    # and 30 s of the excitation still hold the truth within 3 standard errors
    assert_params_close(from_file, taqs_sample_truth("excitation"), sigmas=3, names=B)

    cd_full = channel_data_from_flight(sample)
    i0 = int(np.searchsorted(cd_full.t_s, WINDOW[0] - 1e-9))
    i1 = int(np.searchsorted(cd_full.t_s, WINDOW[1] + 1e-9))
    assert i1 - i0 == cd_crop.n
    edge = np.flatnonzero(np.any(cd_full.u_cmd[i0:i1] != cd_crop.u_cmd, axis=1))
    assert edge.tolist() == []            # every held command the same (docstring)
    sliced = identify([cd_full.slice(slice(i0, i1))], veh)
    cropped = identify([cd_crop], veh)
    for k in B:
        assert abs(sliced.parameters[k].value - cropped.parameters[k].value) <= 1e-9, k


def test_shift_gnss_keeps_the_track_and_moves_its_start():
    rng = np.random.default_rng(1)
    lat = 47.3977 + np.cumsum(rng.normal(0, 2e-6, 50))
    lon = 8.5456 + np.cumsum(rng.normal(0, 2e-6, 50))
    alt = 488.0 + np.cumsum(rng.normal(0, 0.1, 50))
    lat[3] = np.nan
    la, lo, al = shift_gnss(lat, lon, alt)
    assert (la[0], lo[0]) == pytest.approx(ANON_ORIGIN[:2], abs=1e-12)
    assert al[0] == pytest.approx(ANON_ORIGIN[2], abs=1e-6)
    assert np.isnan(la[3]) and np.isnan(lo[3])
    from taqs.flightlog._crop import _ecef
    ok = np.isfinite(lat)

    def dists(a, b, c):
        p = _ecef(a[ok], b[ok], c[ok])
        return np.linalg.norm(p[:, None] - p[None], axis=2)
    # rigid: every pairwise distance kept (mm over a track of metres: 1e-6 m tolerance
    # covers the geodetic round trip)
    np.testing.assert_allclose(dists(la, lo, al), dists(lat, lon, alt), atol=1e-6)


def test_anonymise_moves_a_gnss_topic_and_drops_identifying_metadata(sample):
    f = crop_flight(sample, 0, 10)
    t = np.linspace(0.5, 9.5, 10)
    f.topics["/gnss"] = pd.DataFrame({"latitude_deg": 47.4 + 1e-5 * t,
                                      "longitude_deg": 8.5 + 1e-5 * t,
                                      "altitude_m": 488.0 + t},
                                     index=pd.Index(t, name="t_s"))
    f.metadata["taqs.vehicle"]["serial"] = "0009000000000000000082"
    f.metadata["px4.info"] = {"sys_uuid": "abc"}
    a = crop_flight(f, 1, 9, anonymise=True)
    g = a.topics["/gnss"]
    assert g["latitude_deg"].iloc[0] == pytest.approx(0.0, abs=1e-12)
    assert g["longitude_deg"].abs().max() < 1e-3 and g["latitude_deg"].abs().max() < 1e-3
    assert "px4.info" not in a.metadata and "serial" not in a.metadata["taqs.vehicle"]
    assert f.topics["/gnss"]["latitude_deg"].iloc[1] == pytest.approx(47.4 + 1.5e-5)  # input kept
    # a NavSatFix whose position columns are not recognised is refused, never copied
    from taqs.errors import ConfigError
    f.topics["/gnss"] = f.topics["/gnss"].rename(columns={"latitude_deg": "y_deg",
                                                          "longitude_deg": "x_deg"})
    f.types["/gnss"] = "sensor_msgs/msg/NavSatFix"
    with pytest.raises(ConfigError, match="NavSatFix"):
        crop_flight(f, 1, 9, anonymise=True)


def test_cropped_real_ulog_reads_back_strictly_without_identifying_data(tmp_path):
    ulog = import_ulog(X500)
    text = _all_metadata_text(ulog)
    assert "px4-PX4_FMU_V6XRT-0009" in text       # the board serial is in the import
    small = crop_flight(ulog, 40.0, 50.0, anonymise=True)
    out = tmp_path / "x500.mcap"
    write_flight(small, out)
    back = read_flight(out, strict=True)
    assert back.equals(small)
    assert back.t0_ns == ANON_T0_NS
    assert "0009" not in _all_metadata_text(back) and "utc" not in _all_metadata_text(back)
    assert back.metadata["taqs.vehicle"]["control_units"] == "normalised"
    assert 9.9 < back.duration_s <= 10.0
    assert back.topics["/imu"].index[0] >= 0.0


def test_crop_rejects_bad_windows_and_topics(sample):
    from taqs.errors import ConfigError, MissingTopicError
    with pytest.raises(ConfigError, match="after"):
        crop_flight(sample, 10, 5)
    with pytest.raises(ConfigError, match="no message"):
        crop_flight(sample, 200, 300)
    with pytest.raises(ConfigError, match="finite"):
        crop_flight(sample, float("nan"), 5)
    with pytest.raises(MissingTopicError, match="/gnss"):
        crop_flight(sample, 0, 5, topics=["/gnss"])


def test_crop_command(tmp_path):
    out = tmp_path / "fixture.mcap"
    r = subprocess.run(["taqs", "crop", str(X500), "--start", "40", "--end", "45",
                        "--topics", "/imu", "/control", "--anonymise", "--out", str(out)],
                       check=False, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    back = read_flight(out, strict=True)
    assert set(back.topics) == {"/imu", "/control"} and back.t0_ns == ANON_T0_NS
    r = subprocess.run(["taqs", "crop", str(SAMPLE), "--start", "5", "--end", "1",
                        "--out", str(tmp_path / "x.mcap")], check=False, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 4 and "Traceback" not in r.stderr
    assert len(r.stderr.splitlines()) == 1 and "--end" in r.stderr
    assert not (tmp_path / "x.mcap").exists()

"""Values and user files the code did not expect: huge or non-finite numbers, stamps beyond
int64 nanoseconds, hostile PARAMS.json / TOML files. Each is a finding, a refusal or exit 4 with
one line, never an internal error (exit 1). Includes hypothesis fuzz targets per entry point."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_flightlog_bad_inputs import rewrite

from taqs import flightlog
from taqs.flightlog._synthetic import synthetic_flight
from taqs.sysid import load_params
from taqs.errors import ConfigError, TaqsError
from taqs.userfiles import parse_json, parse_toml

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "data" / "samples" / "hover_pd.mcap"


def _taqs(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["taqs", *args], check=False, capture_output=True, text=True,
                          timeout=timeout)


def _one_line(r: subprocess.CompletedProcess[str], code: int, text: str) -> None:
    assert r.returncode == code, r.stderr
    err = [ln for ln in r.stderr.splitlines() if "error" in ln]
    assert len(err) == 1 and text in err[0], r.stderr
    assert "Traceback" not in r.stderr


@pytest.fixture(scope="module")
def small_json(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("vals")
    p = d / "small.mcap"
    flightlog.write_flight(synthetic_flight(2.0, np.random.default_rng(5)), p, encoding="json")
    return p


def _edit_imu(src: Path, dst: Path, edit) -> Path:
    def msg_fn(i, m):
        topic, lt, pt, data = m
        if topic == "/imu":
            doc = json.loads(data)
            edit(doc)
            data = json.dumps(doc).encode()
        return [(topic, lt, pt, data)]
    return rewrite(src, dst, msg_fn=msg_fn)


def test_json_400_digit_integer_is_inf_not_overflow(small_json: Path, tmp_path: Path) -> None:
    """Beyond float64 it is +inf (as pyarrow's fast path parses it): a non_finite finding.
    One message with a string makes the fast path give up, so the generic path is tried too."""
    for mixed in (False, True):
        k = {"n": 0}

        def edit(doc, k=k, mixed=mixed):
            k["n"] += 1
            doc["angular_velocity"]["x"] = "x" if (mixed and k["n"] == 1) else 10**400
        p = _edit_imu(small_json, tmp_path / f"big{mixed}.mcap", edit)
        f = flightlog.read_flight(p)
        assert f.findings_for("/imu", "non_finite")
        assert bool(f.findings_for("/imu", "undecodable")) == mixed
        assert np.isposinf(f.topics["/imu"]["gyro_x_rad_s"]).all()
        r = _taqs("inspect", str(p))
        assert r.returncode == 0 and "non_finite" in r.stdout, r.stderr


def test_json_stamp_after_2262_is_undecodable_not_wrapped(small_json: Path,
                                                          tmp_path: Path) -> None:
    k = {"n": 0}

    def edit(doc):
        k["n"] += 1
        if k["n"] % 2:
            doc["header"]["stamp"]["sec"] = 10**10  # year 2286: int64 ns would wrap to 1830
    p = _edit_imu(small_json, tmp_path / "late.mcap", edit)
    f = flightlog.read_flight(p)
    und = f.findings_for("/imu", "undecodable")
    assert und and "1678 to 2262" in und[0].message
    good = flightlog.read_flight(small_json)
    assert len(f.topics["/imu"]) == len(good.topics["/imu"]) // 2
    assert f.topics["/imu"].index.min() >= 0  # nothing wrapped to before the flight


@pytest.fixture(scope="module")
def huge_values(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The hover sample with every float of every topic 1e300 (cdr)."""
    d = tmp_path_factory.mktemp("huge")
    f = flightlog.read_flight(SAMPLE)
    topics = {}
    for k, df in f.topics.items():
        df = df.iloc[: len(df) // 4].copy()  # 16 s is enough
        for c in df.columns:
            if df[c].dtype.kind == "f":
                df[c] = 1e300
        topics[k] = df
    g = flightlog.Flight(topics=topics, t0_ns=f.t0_ns, metadata=f.metadata, findings=[],
                         types=f.types, encoding="ros2", source=None)
    p = d / "huge.mcap"
    with np.errstate(over="ignore"):  # float32 fields of the profile become inf
        flightlog.write_flight(g, p, encoding="ros2")
    return p


def test_1e300_everywhere_is_non_physical_and_refused(huge_values: Path,
                                                      tmp_path: Path) -> None:
    f = flightlog.read_flight(huge_values)
    np_ = f.findings_for("/imu", "non_physical")
    assert np_ and "gyro_x_rad_s" in np_[0].message and "set to NaN" in np_[0].message
    assert np.isnan(f.topics["/imu"]["accel_z_m_s2"]).all()
    _one_line(_taqs("ekf-replay", str(huge_values), "--out", str(tmp_path / "e.mcap")), 3,
              "fewer than 2 usable IMU samples")
    # identify-params takes the EKF's states on a log with sonar and flow (the pipeline's
    # state-source rule), so it stops at the same place, naming /imu
    _one_line(_taqs("identify-params", str(huge_values), "--out", str(tmp_path / "p.json")), 3,
              "fewer than 2 usable IMU samples")


def test_all_nan_control_is_not_identified(tmp_path: Path) -> None:
    """It gave mass_eff = 1e10 kg +/- 0, identified (NaN commands zero-filled, then fitted)."""
    f = flightlog.read_flight(SAMPLE)
    topics = dict(f.topics)
    ctl = f.topics["/control"].copy()
    for c in ctl.columns:
        if ctl[c].dtype.kind == "f":
            ctl[c] = np.nan
    topics["/control"] = ctl
    g = flightlog.Flight(topics=topics, t0_ns=f.t0_ns, metadata=f.metadata, findings=[],
                         types=f.types, encoding="ros2", source=None)
    p = tmp_path / "nanctl.mcap"
    flightlog.write_flight(g, p, encoding="ros2")
    out = tmp_path / "p.json"
    _one_line(_taqs("identify-params", str(p), "--out", str(out)), 6,
              "no flight has a usable segment")
    assert not out.exists()


# --------------------------------------------------------------------------- user files

def _params_doc() -> dict:
    return {"schema": "taqs-params/1",
            "parameters": {k: {"value": 10.0, "std": 1.0, "unit": "rad/s^2/N"}
                           for k in ("b_phi", "b_theta", "b_psi")}}


@pytest.fixture()
def params_schema() -> str:
    from taqs.sysid import SCHEMA
    return SCHEMA


def _hostile_params(tmp_path: Path, schema: str) -> dict[str, tuple[bytes, str]]:
    doc = _params_doc()
    doc["schema"] = schema
    base = json.dumps(doc)
    bool_b = json.loads(base)
    bool_b["parameters"]["b_phi"]["value"] = True
    missing = json.loads(base)
    del missing["parameters"]["b_theta"]
    fit_str = json.loads(base)
    fit_str["fit"] = {"phi": "fitted"}
    return {
        "non_utf8": (base.encode().replace(b"rad/s", b"rad/\xff\xfe"), "not UTF-8"),
        "deep": (b"[" * 100_000 + b"]" * 100_000, "nested deeper than"),
        "digits": (base.replace("10.0", "1" + "0" * 400, 1).encode(), "integer of 401 digits"),
        "bool_b": (json.dumps(bool_b).encode(), "parameters.b_phi.value: not a finite number"),
        "missing_b": (json.dumps(missing).encode(), "parameters.b_theta: missing"),
        "fit_string": (json.dumps(fit_str).encode(), "fit.phi: expected an object"),
        "not_a_file": (b"", "is a folder"),
    }


def test_hostile_params_files_are_config_errors(tmp_path: Path, params_schema: str) -> None:
    for name, (data, msg) in _hostile_params(tmp_path, params_schema).items():
        p = tmp_path / f"{name}.json"
        if name == "not_a_file":
            p.mkdir()
        else:
            p.write_bytes(data)
        with pytest.raises(ConfigError, match=msg.replace("(", r"\(")):
            load_params(p)
    good = tmp_path / "good.json"
    doc = _params_doc()
    doc["schema"] = params_schema
    good.write_text(json.dumps(doc))
    assert load_params(good).b == (10.0, 10.0, 10.0)


def test_hostile_params_on_the_command_line_exit_4(tmp_path: Path, params_schema: str) -> None:
    cases = _hostile_params(tmp_path, params_schema)
    for name in ("deep", "digits", "non_utf8"):
        p = tmp_path / f"{name}.json"
        p.write_bytes(cases[name][0])
        _one_line(_taqs("report", str(SAMPLE), "--params", str(p), "--out",
                        str(tmp_path / f"r_{name}")), 4, cases[name][1])


def test_hostile_toml_configs_exit_4(tmp_path: Path) -> None:
    cases = {
        "deep": (b"x = " + b"[" * 100_000 + b"]" * 100_000, "nested deeper than"),
        "digits": (b"gravity_m_s2 = 1" + b"0" * 400, "integer of more than 20 digits"),
        "non_utf8": (b"gravity_m_s2 = 1.0 # \xff\n", "not UTF-8"),
        "wrong_type": (b'gravity_m_s2 = "lots"', "must be a number"),
    }
    for name, (data, msg) in cases.items():
        p = tmp_path / f"{name}.toml"
        p.write_bytes(data)
        _one_line(_taqs("ekf-replay", str(SAMPLE), "--config", str(p), "--out",
                        str(tmp_path / f"{name}.mcap")), 4, msg)


# --------------------------------------------------------------------------- fuzz targets

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**500), 10**500)
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner,
                                                               max_size=3),
    max_leaves=8)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(field=st.sampled_from([("angular_velocity", "x"), ("linear_acceleration", "z"),
                              ("header", "stamp"), ("header", "frame_id")]),
       value=json_values)
def test_fuzz_json_profile_message_values(small_json: Path, tmp_path: Path,
                                          field: tuple[str, str], value: object) -> None:
    """Any JSON value in a profile message field: the reader returns or raises a project error."""
    def edit(doc):
        doc[field[0]][field[1]] = value
    try:
        p = _edit_imu(small_json, tmp_path / "fz.mcap", edit)
    except (ValueError, OverflowError):  # json.dumps refuses it (e.g. > 4300 digits)
        return
    try:
        flightlog.read_flight(p)
    except TaqsError:
        pass


@settings(max_examples=150, deadline=None)
@given(doc=json_values, b=json_values)
def test_fuzz_params_json(doc: object, b: object) -> None:
    """PARAMS.json: any tree (and any b_phi entry) is loaded or refused with ConfigError."""
    from taqs.sysid import SCHEMA
    for tree in (doc, {"schema": SCHEMA, "parameters": {"b_phi": b, "b_theta": b, "b_psi": b}},
                 {"schema": SCHEMA, "parameters": {k: {"value": b, "unit": "x"} for k in
                                                   ("b_phi", "b_theta", "b_psi")}, "fit": doc}):
        try:
            text = json.dumps(tree)
        except (ValueError, OverflowError):
            continue
        try:
            load_params(parse_json(text, "PARAMS"))
        except ConfigError:
            pass


toml_scalars = (st.integers(-(10**450), 10**450) | st.floats() | st.booleans()
                | st.text(max_size=6))


@settings(max_examples=150, deadline=None)
@given(key=st.sampled_from(["gravity_m_s2", "sonar_sigma_m", "imu_noise_from_static", "bogus"]),
       value=toml_scalars, nested=st.integers(0, 40))
def test_fuzz_ekf_toml_config(key: str, value: object, nested: int) -> None:
    """An EKF TOML config: parsed and mapped, or refused with ConfigError (exit 4)."""
    from taqs.estimation import EkfConfig
    if isinstance(value, str):
        lit = json.dumps(value)
    elif isinstance(value, bool):
        lit = "true" if value else "false"
    elif isinstance(value, float):
        lit = "nan" if np.isnan(value) else ("inf" if value == float("inf") else
                                            "-inf" if value == float("-inf") else repr(value))
    else:
        lit = str(value)
    text = f"{key} = {'[' * nested}{lit}{']' * nested}\n"
    try:
        EkfConfig.from_mapping(parse_toml(text, "config"), source="config")
    except ConfigError:
        pass

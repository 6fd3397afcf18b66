"""The report engine on small synthetic flights: sections, summary schema, self-containment."""

from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest

from taqs.flightlog import Finding, Flight
from taqs.replay import STATE_COLUMNS
from taqs.report import ReportInputs, build_report, dumps, json_safe, validate_summary, write_report
from taqs.report._html import esc, fmt
from taqs.report._plots import decimate
from taqs.errors import ConfigError


def _flight(duration_s: float = 30.0, with_setpoint: bool = True) -> Flight:
    t = np.round(np.arange(0.0, duration_s, 0.01), 6)
    idx = pd.Index(t, name="t_s")
    z = np.where(t < 3.0, 0.11, 0.5)
    st = {c: np.zeros(t.size) for c in STATE_COLUMNS}
    st["z_m"] = z
    st["x_m"] = 0.05 * np.sin(0.5 * t)            # 5 cm of horizontal wander
    st["phi_rad"] = np.deg2rad(0.3) * np.sin(2 * t)
    for i in range(1, 5):
        st[f"thrust{i}_n"] = np.full(t.size, np.nan)
    topics = {"/state_estimate": pd.DataFrame(st, index=idx)}
    if with_setpoint:
        ts = np.round(np.arange(0.0, duration_s, 0.04), 6)
        sp = {c: np.zeros(ts.size) for c in ("x_m", "y_m", "vx_m_s", "vy_m_s", "vz_m_s",
                                              "ax_m_s2", "ay_m_s2", "az_m_s2", "yaw_rad",
                                              "yaw_rate_rad_s", "yaw_acc_rad_s2")}
        sp["z_m"] = np.where(ts < 3.0, 0.11, 0.5)
        topics["/setpoint"] = pd.DataFrame(sp, index=pd.Index(ts, name="t_s"))
    findings = [Finding("warning", "rate_low", "/imu", "IMU <b>rate</b> low", 1.0, 2.0),
                Finding("error", "gap", "/sonar", "a gap", 5.0, 6.0)]
    return Flight(topics=topics, t0_ns=1_700_000_000_000_000_000,
                  metadata={"taqs.flight": {"case": "hover", "controller": "robust"}},
                  findings=findings, types={"/state_estimate": "taqs_msgs/msg/VehicleState"},
                  encoding="json", source="synthetic.mcap")


@pytest.fixture(scope="module")
def plain_report():
    """A report of the synthetic hover with nothing computed (built once: about a second)."""
    return build_report(ReportInputs(flight=_flight()))


def test_a_report_without_ekf_identification_or_replay_says_why_in_each_section() -> None:
    inp = ReportInputs(flight=_flight(),
                       stage_errors={"ekf": "topic /imu missing", "replay": "not run"})
    rep = build_report(inp)
    s = rep.summary
    validate_summary(s)
    assert s["ekf"]["status"] == "missing" and "/imu" in s["ekf"]["reason"]
    assert s["identification"]["status"] == "missing"
    assert s["replay"]["status"] == "missing"
    assert s["flight"]["status"] == "ok" and s["claims"]["status"] == "ok"
    # the flight's numbers: 5 cm of wander, 0.5 m high, airborne after 3 s
    assert s["flight"]["max_height_m"] == pytest.approx(0.5)
    assert s["flight"]["takeoff_t_s"] == pytest.approx(3.0, abs=0.011)
    items = {c["id"]: c for c in s["claims"]["items"]}
    hp = items["hover_position"]
    assert hp["applicable"] and hp["passed"] is True
    # p95 of |0.05 sin(0.5 t)| over the window: 0.05 sin(0.95 pi / 2) up to sampling, 2 %
    assert hp["measured"] == pytest.approx(0.05 * np.sin(0.95 * np.pi / 2), rel=0.02)
    for sid in ("claims", "flight", "quality", "ekf", "identification", "replay"):
        assert f'id="{sid}"' in rep.html
    assert 'data-status="missing"' in rep.html
    # findings are escaped, sorted by severity, counted
    assert s["data_quality"]["counts"] == {"error": 1, "warning": 1, "info": 0}
    assert s["data_quality"]["findings"][0]["severity"] == "error"
    assert "IMU &lt;b&gt;rate&lt;/b&gt; low" in rep.html and "<b>rate</b>" not in rep.html


def test_the_page_is_self_contained(plain_report) -> None:
    html = plain_report.html
    assert "<script" not in html.lower()
    assert "<link" not in html.lower()
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html, re.IGNORECASE)
    srcs = re.findall(r'<img src="([^"]+)"', html)
    assert srcs and all(s.startswith(("data:image/svg+xml;base64,", "data:image/png;base64,"))
                        for s in srcs)
    assert "url(" not in html                   # no CSS resource either


def test_a_flight_without_setpoints_has_no_claims_but_a_report() -> None:
    rep = build_report(ReportInputs(flight=_flight(with_setpoint=False)))
    assert rep.summary["claims"]["status"] == "missing"
    assert "/setpoint" in rep.summary["claims"]["reason"]
    validate_summary(rep.summary)


def test_every_claim_number_of_the_page_is_in_the_summary(plain_report) -> None:
    rep = plain_report
    for c in rep.summary["claims"]["items"]:
        if c["applicable"]:
            assert esc(fmt(c["measured"])) in rep.html


def test_summary_json_is_strict_json_and_the_schema_check_bites(plain_report, tmp_path) -> None:
    rep = plain_report
    html, js = tmp_path / "r.html", tmp_path / "s.json"
    write_report(rep, html, js)
    text = js.read_text()
    assert "NaN" not in text and "Infinity" not in text
    data = json.loads(text)
    validate_summary(data)
    assert html.read_text().startswith("<!DOCTYPE html>")
    broken = dict(data)
    del broken["claims"]
    with pytest.raises(ConfigError, match="claims"):
        validate_summary(broken)
    bad = json.loads(text)
    bad["ekf"]["status"] = "fine"
    with pytest.raises(ConfigError, match="ekf.status"):
        validate_summary(bad)
    assert json_safe({"a": np.float64("nan"), "b": np.int64(3), "c": np.array([1.0, np.inf])}) \
        == {"a": None, "b": 3, "c": [1.0, None]}
    assert dumps({"x": float("nan")}).strip() == '{\n  "x": null\n}'


def test_decimation_keeps_the_extremes() -> None:
    x = np.linspace(0.0, 1.0, 100_001)
    y = np.sin(40 * x)
    y[12_345] = 7.0                                 # one spike
    xs, ys = decimate(x, y, 900)
    assert xs.size <= 900
    assert ys.max() == 7.0 and ys.min() == pytest.approx(-1.0, abs=1e-6)
    assert np.all(np.diff(xs) >= 0)

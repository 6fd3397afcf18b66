"""`taqs report` end to end on a bundled flight, and the page in a real browser (Chromium)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from taqs.report import validate_summary
from taqs.cli.main import main

ROOT = Path(__file__).resolve().parent.parent
#: screenshots and the browser's DOM dump are kept here (build/ is not versioned)
OUTPUT = Path(os.environ.get("TAQS_TEST_OUTPUT", ROOT / "build" / "test-output")) / "report"

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync"]

# records script errors, failed resources and console.error calls, and how many images decoded
_HOOK = """<script>(function(){var errs=[];function rec(m){errs.push(String(m));
document.documentElement.setAttribute('data-test-errors',errs.join(' | '));}
window.addEventListener('error',function(e){rec(e.message||('resource failed: '+
(e.target&&(e.target.src||e.target.href))))},true);
var ce=console.error;console.error=function(){rec(Array.prototype.join.call(arguments,' '));
ce.apply(console,arguments)};
window.addEventListener('load',function(){var im=document.images,ok=0;
for(var i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0)ok++;}
document.documentElement.setAttribute('data-test-images',ok+'/'+im.length);
document.documentElement.setAttribute('data-test-loaded','1');});})();</script>"""


@pytest.fixture(scope="module")
def run(tmp_path_factory, peer_ros2):
    """`taqs report` on the bundled hover flight: EKF, identification, replay, report."""
    out = tmp_path_factory.mktemp("report")
    html, summary = out / "report.html", out / "summary.json"
    rc = main(["report", str(peer_ros2), "--out", str(html), "--summary", str(summary),
               "--quiet"])
    return rc, html, summary


def test_the_command_writes_the_report_and_a_valid_summary(run) -> None:
    rc, html, summary = run
    assert rc == 0
    s = json.loads(summary.read_text())
    validate_summary(s)
    assert s["generated_by"]["status"] == {k: "ok" for k in
                                           ("claims", "flight", "quality", "ekf",
                                            "identification", "replay", "step_response")}
    assert s["identification"]["source"] == "identified"
    b = s["identification"]["parameters"]["b_phi"]
    assert b["value"] > 0 and b["ci95"][0] < b["value"] < b["ci95"][1]
    assert len(s["log"]["sha256"]) == 64
    text = html.read_text()
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    assert len(text) < 8_000_000          # plots are decimated: a few MB, not tens


def test_the_replay_follows_the_recording(run) -> None:
    s = json.loads(run[2].read_text())
    cl = s["replay"]["closed_loop"]
    assert cl["success"] is True
    ch = cl["comparison"]["channels"]
    # the replay flies the recorded disturbance and is fed the recorded estimate error (issue
    # 13): centimetres and tenths of a degree from the recording, not more
    assert ch["z_m"]["rms"] < 0.05 and ch["x_m"]["rms"] < 0.1 and ch["y_m"]["rms"] < 0.1
    assert ch["phi_deg"]["rms"] < 1.0 and ch["theta_deg"]["rms"] < 1.0
    ol = s["replay"]["open_loop"]
    assert ol["windows"] > 30
    # the identified model predicts the recorded rates 1 s ahead: most of their variance
    assert min(ol["vaf_percent"].values()) > 50.0
    wi = {w["name"]: w for w in s["replay"]["what_if"]}
    assert set(wi) == {"robust", "pd"}
    # the identified trim (d_phi, d_theta) is what the compensator is for: PD alone holds it
    # with a steady attitude error, PD + compensator does not; what is left with the
    # compensator is the estimate error fed back (about 0.5 deg here, issue 13), so the ratio
    # is near 3, not the 20 of a perfect-feedback replay
    pd_e = wi["pd"]["claims"]["hover_attitude_tracking"]["measured"]
    sc_e = wi["robust"]["claims"]["hover_attitude_tracking"]["measured"]
    assert pd_e > 2 * sc_e
    # the Monte Carlo as flown and the other controller, each with an interval
    mc = {c["name"]: c for c in s["replay"]["monte_carlo"]}
    assert set(mc) == {"as_flown", "pd"} and mc["as_flown"]["n_ok"] >= 5
    iv = mc["as_flown"]["claims"]["hover_attitude_tracking"]
    assert iv["lo"] <= iv["median"] <= iv["hi"]


def test_the_claims_table_measures_the_recording(run) -> None:
    s = json.loads(run[2].read_text())
    items = {c["id"]: c for c in s["claims"]["items"]}
    hp = items["hover_position"]
    assert hp["applicable"] and hp["unit"] == "m" and hp["band"] == 0.2
    assert 0.0 < hp["measured"] <= hp["max_abs"]
    assert hp["passed"] is (hp["measured"] <= 0.2)
    assert items["square_position"]["applicable"] is False      # a hover flight
    assert s["claims"]["judged"] >= 3


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    pytest.fail("no Chromium: install Debian's package (apt-get install -y chromium); "
                "the report is tested in a real browser")


def test_the_report_renders_in_chromium_without_errors(run, tmp_path) -> None:
    html = run[1]
    OUTPUT.mkdir(parents=True, exist_ok=True)
    hooked = tmp_path / "report_hooked.html"
    hooked.write_text(html.read_text().replace("<head>", "<head>" + _HOOK, 1))
    browser = _chromium()
    dom = subprocess.run(
        [browser, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile-dom'}",
         "--enable-logging=stderr", "--v=0", "--virtual-time-budget=3000", "--dump-dom",
         hooked.as_uri()], check=False, capture_output=True, text=True, timeout=180)
    assert dom.returncode == 0, dom.stderr[-2000:]
    (OUTPUT / "report_dom.html").write_text(dom.stdout)
    root = re.search(r"<html[^>]*>", dom.stdout)
    assert root is not None, "Chromium returned no DOM"
    tag = root.group(0)
    assert 'data-test-loaded="1"' in tag
    assert "data-test-errors" not in tag, tag
    console = [ln for ln in dom.stderr.splitlines() if ":CONSOLE" in ln]
    assert console == [], console
    m = re.search(r'data-test-images="(\d+)/(\d+)"', tag)
    assert m and int(m.group(2)) >= 8 and m.group(1) == m.group(2), tag   # every plot decoded
    for sid in ("claims", "flight", "quality", "ekf", "identification", "replay"):
        assert f'id="{sid}"' in dom.stdout
    shot = OUTPUT / "report.png"
    if shot.exists():
        shot.unlink()
    cap = subprocess.run(
        [browser, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile-shot'}",
         "--hide-scrollbars", "--window-size=1280,4000", f"--screenshot={shot}",
         html.as_uri()], check=False, capture_output=True, text=True, timeout=180)
    assert cap.returncode == 0, cap.stderr[-2000:]
    data = shot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 50_000


def test_a_given_params_file_is_used_and_bad_arguments_are_refused(run, tmp_path,
                                                                     peer_ros2) -> None:
    s = json.loads(run[2].read_text())
    params = {"schema": "taqs.params/1",
              "parameters": {k: {"value": v["value"], "std": v["std"], "unit": v["unit"]}
                             for k, v in s["identification"]["parameters"].items()}}
    pfile = tmp_path / "PARAMS.json"
    pfile.write_text(json.dumps(params))
    out, summ = tmp_path / "r.html", tmp_path / "s.json"
    rc = main(["report", str(peer_ros2), "--params", str(pfile), "--out", str(out),
               "--summary", str(summ), "--no-ekf", "--what-if", "none", "--quiet"])
    s2 = json.loads(summ.read_text())
    if rc != 0 or s2["identification"].get("source") != "file":
        pytest.fail(f"--params run: rc {rc}, {s2['identification']}")
    assert s2["ekf"]["status"] == "missing"
    assert s2["replay"]["model"]["sources"]["ixx_kg_m2"] == "identified"
    assert s2["replay"]["model"]["b"]["b_phi"] == pytest.approx(
        params["parameters"]["b_phi"]["value"], rel=1e-9)
    assert np.isfinite(s2["replay"]["closed_loop"]["comparison"]["channels"]["z_m"]["rms"])
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["report", str(peer_ros2), "--params", str(bad), "--out", str(out)]) == 4
    assert main(["report", str(peer_ros2), "--out", str(tmp_path / "no" / "r.html")]) == 4
    assert main(["report", str(peer_ros2), "--out", str(out), "--rho", "1.5"]) == 4
    assert main(["report", str(peer_ros2), "--out", str(peer_ros2)]) == 4
    assert main(["report", str(tmp_path / "missing.mcap"), "--out", str(out)]) == 2


def test_a_gains_file_overrides_the_log(tmp_path, peer_ros2) -> None:
    gains = tmp_path / "gains.toml"
    gains.write_text("[attitude]\nk1p = 7.5\n[position]\nkzd = 8.0\n")
    out, summ = tmp_path / "r.html", tmp_path / "s.json"
    rc = main(["report", str(peer_ros2), "--gains", str(gains), "--out", str(out),
               "--summary", str(summ), "--no-ekf", "--no-identify", "--what-if", "none",
               "--quiet"])
    assert rc == 0
    s = json.loads(summ.read_text())
    assert s["replay"]["gains_source"] == "argument"
    assert s["replay"]["gains"]["attitude"]["k1p"] == 7.5
    assert s["replay"]["gains"]["position"]["kzd"] == 8.0
    assert s["replay"]["gains"]["attitude"]["k2p"] == 6.0        # the rest: defaults
    assert s["identification"]["status"] == "missing"
    assert s["replay"]["model"]["sources"]["ixx_kg_m2"] == "metadata"   # nominal vehicle
    bad = tmp_path / "bad.toml"
    bad.write_text("[attitude]\nk9p = 1\n")
    assert main(["report", str(peer_ros2), "--gains", str(bad), "--out", str(out)]) == 4

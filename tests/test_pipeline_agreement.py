"""``identify-params``, ``taqs report`` and ``taqs batch`` give the same numbers for one log.

All three run the single-flight pipeline (``pipeline``): the EKF configuration by metadata,
one state source, one EKF verdict, one claims judgement, one PARAMS.json writer. The test
runs the installed console scripts (as a user does) on a sample flight and on the X500 PX4
ULog imported to MCAP (the case where the batch used to pick the EKF defaults by suffix,
judge the claims on our EKF and identify from other states), and compares b_i, a_i1, tau_m,
delay, the claims figures, the EKF verdict and the state source.

Tolerance: exact equality of the numbers as written (PARAMS.json rounds to 8 significant
digits, the same rounding in every output): the same code on the same input is
deterministic, so any difference is a drift between the commands.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parent.parent
#: the square: the samples fly the hard world, where a hover identifies no b_i (exit 6: that
#: agreement is the X500's case below) and the identification flight has no claim to judge; the
#: square has both, an identified b_theta, lag and delay (b_phi, b_psi not identified: compared
#: as None) and the paper's square claim
SAMPLE = ROOT / "data" / "samples" / "square.mcap"
X500 = ROOT / "data" / "real" / "ulog" / "auterion_x500v2_fmuv6xrt_mission_failsafe_badmsgid.ulg"
BIN = Path(sys.executable).parent
TAQS = str(BIN / "taqs")
IDENTIFY = str(BIN / "identify-params")

#: the parameters compared (the identified ones of each log; None where not identified)
PARAMS = ("b_phi", "b_theta", "b_psi", "a_phi1", "a_theta1", "a_psi1", "tau_m", "delay")


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(list(args), check=False, capture_output=True, text=True,
                          timeout=900)
    assert proc.returncode == 0, f"{args}: exit {proc.returncode}\n{proc.stderr[-2000:]}"
    return proc


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


def _outputs(log: Path, d: Path, identify_exit: int = 0) -> dict[str, Any]:
    """Run the three commands on ``log``; their PARAMS, summaries, claims and fleet row.

    ``identify_exit`` 6: no b is identifiable on the log; identify-params then writes no PARAMS
    (and says why on stderr), and the agreement is that no command has a b.
    """
    idp = subprocess.run([IDENTIFY, str(log), "--out", str(d / "P.json")], check=False,
                         capture_output=True, text=True, timeout=900)
    assert idp.returncode == identify_exit, idp.stderr[-2000:]
    _run(TAQS, "report", str(log), "--out", str(d / "r.html"), "--summary", str(d / "s.json"),
         "--what-if", "none")
    _run(TAQS, "batch", str(log), "--out", str(d / "B"), "--jobs", "1")
    (folder,) = (d / "B" / "logs").iterdir()

    def read(p: Path) -> Any:
        return json.loads(p.read_text(encoding="utf-8")) if p.exists() else None

    return {"idp": read(d / "P.json"), "idp_stderr": idp.stderr, "summary": read(d / "s.json"),
            "b_params": read(folder / "PARAMS.json"), "b_summary": read(folder / "summary.json"),
            "b_claims": read(folder / "claims.json"),
            "row": pd.read_csv(d / "B" / "fleet.csv").iloc[0].to_dict()}


def _check_agreement(o: dict[str, Any]) -> None:
    idp, rep, bp, bs, bc, row = (o["idp"], o["summary"], o["b_params"], o["b_summary"],
                                 o["b_claims"], o["row"])
    # one state source, recorded everywhere, printed by identify-params
    src = rep["generated_by"]["state_source"]
    assert bs["generated_by"]["state_source"] == src
    assert row["state_source"] == src["label"]
    assert src["label"] in o["idp_stderr"]
    if idp is None:  # nothing identifiable: no command has a b
        assert bp is None or all(bp["parameters"].get(f"b_{c}", {}).get("value") is None
                                 for c in ("phi", "theta", "psi"))
        for c in ("phi", "theta", "psi"):
            r = rep["identification"].get("parameters", {}).get(f"b_{c}", {}).get("value")
            assert r is None, (c, r)
            assert f"b_{c}" not in row or not math.isfinite(float(row[f"b_{c}"])), c
    else:
        assert idp["source"]["logs"][0]["state_source"] == src
        assert bp["source"]["logs"][0]["state_source"] == src
        # one PARAMS.json writer: identical vehicle block and parameters
        assert idp["vehicle"] == bp["vehicle"] and set(idp["vehicle"]) == {
            "arm_length_m", "k_f_m", "mass_kg", "control_units"}
        for name in PARAMS:
            v = idp["parameters"].get(name, {}).get("value")
            assert bp["parameters"].get(name, {}).get("value") == v, name
            r = rep["identification"].get("parameters", {}).get(name, {}).get("value")
            assert r == v, (name, r, v)
            if v is not None:
                assert row[name] == pytest.approx(v, rel=1e-12), name
    # one claims judgement: claims.json, summary.json of report and of batch, fleet.csv
    items = {i["id"]: i for i in rep["claims"]["items"]}
    # the report adds the Monte Carlo's interval to each claim; the batch replays once (its
    # table keeps no intervals) and says so: everything else is the same judgement
    mc_only = {"replay_measured", "replay_passed", "replay_interval", "replay_verdict",
               "recording_inside_interval", "recording_near_band_edge"}

    def common(its: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
        return {i["id"]: {k: v for k, v in i.items() if k not in mc_only} for i in its}

    assert common(bs["claims"]["items"]) == common(rep["claims"]["items"])
    assert bs["claims"]["replay_statistic"] == "single replay"
    assert rep["claims"]["replay_statistic"] in ("Monte Carlo median", "single replay")
    assert {i["id"]: (i["measured"], i["passed"]) for i in bc["items"]} == \
        {k: (i["measured"], i["passed"]) for k, i in items.items()}
    assert rep["claims"].get("trajectory_source") == bc.get("trajectory_source") == \
        src["label"]
    for k, i in items.items():
        if i["passed"] is not None:
            assert row[f"claim_{k}"] == pytest.approx(i["measured"], rel=1e-12), k
            assert bool(row[f"claim_{k}_pass"]) == i["passed"], k
    # one EKF verdict: the same sensors and outcome in the report and the fleet table
    verdict = rep["ekf"]["verdict"]
    assert bs["ekf"]["verdict"] == verdict
    assert bool(row["ekf_consistent"]) == verdict["consistent"]
    for name, s in verdict["sensors"].items():
        assert _same(float(row[f"ekf_nis95_{name}"]),
                     float("nan") if s["inside_95"] is None else s["inside_95"]), name


@pytest.mark.slow
def test_commands_agree_on_a_sample_flight(tmp_path: Path) -> None:
    o = _outputs(SAMPLE, tmp_path)
    _check_agreement(o)
    # the TAQS profile has the EKF's position sensors: identified from the EKF's states
    assert o["idp"]["source"]["logs"][0]["state_source"]["kind"] == "ekf"
    assert o["idp"]["parameters"]["b_theta"]["value"] is not None
    assert o["summary"]["claims"]["judged"] >= 1


@pytest.mark.slow
def test_commands_agree_on_the_x500_imported(tmp_path: Path) -> None:
    log = tmp_path / "x500.mcap"  # an imported PX4 log saved as .mcap: rules by metadata
    _run(TAQS, "import-ulog", str(X500), "--out", str(log))
    # feedback only, with coloured residual torque: no b is identifiable (issue 12's rule)
    o = _outputs(log, tmp_path, identify_exit=6)
    _check_agreement(o)
    # no sonar or flow: the onboard (PX4) estimate, and the verdict judges every real
    # sensor the EKF fused with the PX4 defaults
    assert o["summary"]["generated_by"]["state_source"]["kind"] == "onboard"
    # (PX4 imports fuse the raw GNSS and the barometer since issue 14; no pseudo-measurement)
    sensors = set(o["summary"]["ekf"]["verdict"]["sensors"])
    assert {"gnss", "baro"} <= sensors and not sensors & {"fake_position", "zupt", "level"}

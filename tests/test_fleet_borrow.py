"""A batch replays a flight that does not identify its b_i on its vehicle's identification
flight's parameters, names that source, and re-runs it when those parameters change
(fleet.borrow, docs/fleet.md).

The fleet: vehicle ``veh9`` has a short excitation flight (identifies b_phi, b_theta, b_psi)
and, a day later, a short hard-world hover (identifies no b: no external excitation);
vehicle ``veh8`` has only such a hover. Nothing here depends on the bundled samples.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from taqs.fleet import BatchSettings, run_batch

_DAY_NS = 86_400 * 10**9
_SETTINGS = BatchSettings(report=True)


def _b(doc: dict) -> tuple:
    return tuple(doc["parameters"][n]["value"] for n in ("b_phi", "b_theta", "b_psi"))


@pytest.fixture(scope="module")
def batch(tmp_path_factory: pytest.TempPathFactory):
    import taqs.pipeline
    from taqs.flightlog import write_flight
    from taqs.sim import simulate

    root = tmp_path_factory.mktemp("fleet_borrow")
    for veh in ("veh9", "veh8"):
        (root / "flights" / veh).mkdir(parents=True)
    ident = simulate("excitation", 11, duration_s=40.0).flight
    write_flight(ident, root / "flights" / "veh9" / "ident.mcap")
    for veh, seed in (("veh9", 12), ("veh8", 13)):
        h = simulate("hover", seed, duration_s=15.0, world="hard").flight
        h.t0_ns = int(ident.t0_ns) + _DAY_NS
        write_flight(h, root / "flights" / veh / "hover.mcap")
    used: dict[str, tuple] = {}
    real = taqs.pipeline.replay_on

    def spy(flight, params, trajectory, **kw):  # jobs=1: the stages run in this process
        used[str(flight.source)] = params.b if params is not None else None
        return real(flight, params, trajectory, **kw)
    mp = pytest.MonkeyPatch()
    mp.setattr(taqs.pipeline, "replay_on", spy)
    try:
        res = run_batch([root / "flights"], root / "out", jobs=1, settings=_SETTINGS,
                        predict=False)
    finally:
        mp.undo()
    return root, res, used


def _folder(root: Path, res, veh: str, name: str) -> Path:
    st = next(s for s in res.logs if s.log.endswith(f"{veh}/{name}"))
    return root / "out" / "logs" / st.result


def test_the_hover_is_replayed_on_its_vehicles_identification_flight(batch) -> None:
    root, res, used = batch
    ident, hover = _folder(root, res, "veh9", "ident.mcap"), _folder(root, res, "veh9",
                                                                       "hover.mcap")
    ident_raw = (ident / "PARAMS.json").read_bytes()
    ident_doc, own = json.loads(ident_raw), json.loads((hover / "PARAMS.json").read_text())
    assert all(ident_doc["parameters"][n]["status"] == "identified"
               for n in ("b_phi", "b_theta", "b_psi"))
    # the hover's own identification is reported as it is: not every b identified
    assert any(own["parameters"][n]["status"] != "identified"
               for n in ("b_phi", "b_theta", "b_psi"))
    # the replay flew exactly the identification flight's b (same floats, not the nominal)
    hover_log = str(root / "flights" / "veh9" / "hover.mcap")
    assert used[hover_log] == pytest.approx(_b(ident_doc), rel=0, abs=0)
    m = json.loads((hover / "result.json").read_text())
    assert m["params_from"] == {"log": "ident.mcap", "result": ident.name,
                                "params_sha256": hashlib.sha256(ident_raw).hexdigest()}
    assert json.loads((hover / "replay.json").read_text())["params_from"] == "ident.mcap"
    assert json.loads((hover / "summary.json").read_text())["params_from"]["log"] == "ident.mcap"
    # the per-log report's replay section names the model it flew, too
    assert json.loads((hover / "summary.json").read_text())["replay"]["params_from"] == \
        "ident.mcap"
    assert "The replay flies the parameters identified on ident.mcap" in \
        (hover / "report.html").read_text()
    row = res.table.set_index("result").loc[hover.name]
    assert row["params_from"] == "ident.mcap"
    html = (root / "out" / "fleet.html").read_text()
    assert "replayed on their vehicle&#x27;s identification flight" in html or \
        "replayed on their vehicle's identification flight" in html
    # the identification flight itself borrows nothing
    assert "params_from" not in json.loads((ident / "result.json").read_text())


def test_a_vehicle_without_an_identified_flight_borrows_nothing(batch) -> None:
    root, res, used = batch
    hover = _folder(root, res, "veh8", "hover.mcap")
    m = json.loads((hover / "result.json").read_text())
    assert "params_from" not in m
    assert "params_from" not in json.loads((hover / "summary.json").read_text())
    # nothing identified (hard world, no excitation): no replay on a nominal model, the
    # sysid error says why, as before this rule
    assert m["status"] == "partial"
    assert str(root / "flights" / "veh8" / "hover.mcap") not in used
    assert not (hover / "replay.json").exists()
    assert any(e["stage"] == "sysid" for e in m["stage_errors"])
    assert res.table.set_index("result").isna().loc[hover.name, "params_from"]


def test_changed_source_parameters_rerun_the_borrower(batch) -> None:
    root, res, _ = batch
    again = run_batch([root / "flights"], root / "out", jobs=1, settings=_SETTINGS,
                      predict=False)
    assert all(s.action == "up-to-date" for s in again.logs)
    ident = _folder(root, res, "veh9", "ident.mcap")
    doc = json.loads((ident / "PARAMS.json").read_text())
    doc["parameters"]["b_phi"]["value"] *= 1.1  # the identification flight's result changed
    (ident / "PARAMS.json").write_text(json.dumps(doc, indent=1) + "\n")
    third = run_batch([root / "flights"], root / "out", jobs=1, settings=_SETTINGS,
                      predict=False)
    actions = {Path(s.log).parent.name + "/" + Path(s.log).name: s.action for s in third.logs}
    assert actions["veh9/ident.mcap"] == "up-to-date"
    assert actions["veh8/hover.mcap"] == "up-to-date"
    assert actions["veh9/hover.mcap"] != "up-to-date"
    hover = _folder(root, res, "veh9", "hover.mcap")
    m = json.loads((hover / "result.json").read_text())
    assert m["params_from"]["params_sha256"] == hashlib.sha256(
        (ident / "PARAMS.json").read_bytes()).hexdigest()


def test_the_command_names_the_borrowers(batch, capsys: pytest.CaptureFixture[str]) -> None:
    from taqs.cli.main import main

    root, _, _ = batch
    assert main(["batch", str(root / "flights"), "--out", str(root / "out"), "--no-predict"]) == 0
    out = capsys.readouterr().out
    assert "params_from: 1 flights without their own b_i replayed on their vehicle's " \
        "identification flight (hover.mcap <- ident.mcap)" in out

"""Issue 13: a batch predicts each flight of a vehicle from its previous flight (``taqs
predict``'s code) and puts the answer in ``predictions.json``, the fleet table and fleet.html.

The fleet: two short simulated hovers of one vehicle (folder ``veh7``), PD first, then PD +
compensator a day later. Nothing here depends on the bundled sample files.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest

from taqs.fleet import BatchSettings, run_batch
from taqs.fleet._predict import PREDICTIONS_JSON, predict_pair

DURATION_S = 15.0  # long enough to take off, hover and land; short keeps the module quick
_DAY_NS = 86_400 * 10**9


@pytest.fixture(scope="module")
def batch(tmp_path_factory: pytest.TempPathFactory):
    from taqs.flightlog import write_flight
    from taqs.sim import simulate

    root = tmp_path_factory.mktemp("fleet_predict")
    d = root / "flights" / "veh7"
    d.mkdir(parents=True)
    # written in the reverse of flight order: the pair must follow t0, not the file names
    for j, (seed, ctrl, name) in enumerate(((41, "pd", "b.mcap"), (42, "robust", "a.mcap"))):
        f = simulate("hover", seed, controller=ctrl, duration_s=DURATION_S).flight
        f.t0_ns = int(f.t0_ns) + j * _DAY_NS
        write_flight(f, d / name)
    out = root / "out"
    return out, run_batch([root / "flights"], out, jobs=1, settings=BatchSettings(report=False))


def test_the_second_flight_is_predicted_from_the_first(batch) -> None:
    out, res = batch
    assert len(res.predictions) == 1
    p = res.predictions[0]
    assert (p.vehicle, p.log_before, p.log_after) == ("veh7", "b.mcap", "a.mcap")
    assert p.status == "ok", p.message
    assert p.n == 5 and p.claims
    assert p.source["controller"].startswith("flight B (robust")
    table = res.table.set_index("result")
    row_b, row_a = table.loc[p.result_after], table.loc[p.result_before]
    for c in p.claims:
        assert c["lo"] <= c["median"] <= c["hi"]
        assert c["inside"] == (c["lo"] <= c["recorded"] <= c["hi"])
        # the recorded figure is the one the batch's claims stage measured on flight B
        assert c["recorded"] == pytest.approx(float(row_b[f"claim_{c['id']}"]), rel=1e-9)
    assert row_b["predicted_from"] == p.result_before and row_b["prediction_status"] == "ok"
    assert row_b["prediction_compared"] == len(p.claims)
    assert row_b["prediction_inside"] == p.n_inside
    assert pd.isna(row_a["predicted_from"]) and math.isnan(row_a["prediction_compared"])
    doc = json.loads((out / PREDICTIONS_JSON).read_text())
    assert doc["pairs"][0]["compared"] == len(p.claims)
    html = (out / "fleet.html").read_text()
    assert "predicted from the vehicle&#x27;s previous flight" in html or \
        "predicted from the vehicle's previous flight" in html
    assert f"{p.n_inside} of {len(p.claims)} recorded figures inside" in html


def test_a_rerun_reuses_the_predictions(batch, monkeypatch: pytest.MonkeyPatch) -> None:
    import taqs.replay

    out, res = batch

    def boom(*a, **k):
        raise AssertionError("predicted again although nothing changed")
    monkeypatch.setattr(taqs.replay, "predict_flight", boom)
    again = run_batch([out.parent / "flights"], out, jobs=1, settings=BatchSettings(report=False))
    assert [x.as_dict() for x in again.predictions] == [x.as_dict() for x in res.predictions]


def test_a_flight_without_identified_parameters_predicts_nothing(batch) -> None:
    out, res = batch
    p = res.predictions[0]
    # the compensated hover has no external excitation: its identification fails, so
    # nothing is predicted from it (the batch replays nothing on a nominal model)
    back = predict_pair(Path(out), "veh7", p.result_after, p.result_before)
    assert back.status == "skipped" and "no identified parameters" in back.message
    assert back.claims == ()

"""Issue 13: a batch predicts each flight of a vehicle from its previous flight (``taqs
predict``'s code) and puts the answer in ``predictions.json``, the fleet table and fleet.html.

The fleet: two short simulated hovers of one vehicle (folder ``veh7``), PD first, then PD +
compensator a day later. Nothing here depends on the bundled sample files.
"""

from __future__ import annotations

import dataclasses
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
    import taqs.fleet._batch as fb

    kits: dict = {}  # the workers' hand-offs as the batch kept them (fleet.handoff)
    keep = fb._keep_kit

    def kept(store: dict, outcome) -> None:
        keep(store, outcome)
        kits.update(store)
    fb._keep_kit = kept
    try:
        res = run_batch([root / "flights"], out, jobs=1, settings=BatchSettings(report=False))
    finally:
        fb._keep_kit = keep
    res.kits = kits
    return out, res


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


def _same(x: object, y: object, where: str = "") -> None:
    """Bit-identical, field by field (arrays by value, shape and dtype; NaN equal to NaN)."""
    import dataclasses

    import numpy as np

    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        assert type(x) is type(y), where
        for f in dataclasses.fields(x):
            _same(getattr(x, f.name), getattr(y, f.name), f"{where}.{f.name}")
    elif isinstance(x, np.ndarray):
        assert isinstance(y, np.ndarray) and x.dtype == y.dtype, where
        np.testing.assert_array_equal(x, y, err_msg=where, strict=True)
    elif isinstance(x, (tuple, list)):
        assert type(x) is type(y) and len(x) == len(y), where
        for i, (a, b) in enumerate(zip(x, y)):
            _same(a, b, f"{where}[{i}]")
    elif isinstance(x, dict):
        assert isinstance(y, dict) and x.keys() == y.keys(), where
        for k in x:
            _same(x[k], y[k], f"{where}[{k!r}]")
    elif isinstance(x, float) and math.isnan(x):
        assert isinstance(y, float) and math.isnan(y), where
    else:
        assert type(x) is type(y) and x == y, where


def test_flight_a_is_not_replayed_for_its_prediction(batch) -> None:
    """The prediction takes A's model, estimate error and air without flying A's closed and
    open loop (it uses neither): derived as replay_flight derives them, bit for bit, on the
    batch's own inputs (A's flight, estimate and PARAMS.json)."""
    from taqs.fleet._predict import _load_side
    from taqs.fleet._results import logs_dir, read_manifest
    from taqs.replay import replay_flight
    from taqs.replay._predict import prediction_source

    out, res = batch
    folder = logs_dir(Path(out)) / res.predictions[0].result_before
    flight, recorded = _load_side(folder, read_manifest(folder))
    params = json.loads((folder / "PARAMS.json").read_text(encoding="utf-8"))
    for p in (params, None):  # identified, and the nominal vehicle
        suite = replay_flight(flight, p, recorded=recorded, what_if="none", monte_carlo=False)
        src = prediction_source(flight, p, recorded)
        assert src.feedback is not None and src.process is not None
        _same(src.model, suite.model, "model")
        _same(src.feedback, suite.feedback, "feedback")
        _same(src.process, suite.process, "process")


def test_a_flight_shared_by_two_pairs_is_read_once(monkeypatch: pytest.MonkeyPatch) -> None:
    import taqs.fleet._predict as fp

    reads: list[str] = []
    monkeypatch.setattr(fp, "_load_side", lambda folder, m: reads.append(folder.name) or
                        (folder.name, m))
    loaded: dict = {}
    for a, b in (("r1", "r3"), ("r3", "r2"), ("r2", "r4")):  # one vehicle's pairs, by t0
        assert fp._loaded_side(Path("base"), a, {"x": a}, loaded) == (a, {"x": a})
        assert fp._loaded_side(Path("base"), b, {"x": b}, loaded) == (b, {"x": b})
        assert len(loaded) <= 2  # bounded: the pair in hand
    assert reads == ["r1", "r3", "r2", "r4"]
    assert fp._loaded_side(Path("base"), "r1", {}, None) == ("r1", {}) and reads[-1] == "r1"


def test_the_workers_hand_off_is_what_the_result_folder_gives(batch) -> None:
    """A worker hands the predictions its log's flight topics, trajectory and (as flight A)
    model, estimate error and air: bit for bit what they would read and derive from the
    result folder (estimate.parquet with its thrust columns, PARAMS.json)."""
    from taqs.fleet._handoff import KIT_TOPICS
    from taqs.fleet._predict import _load_side
    from taqs.fleet._results import logs_dir, read_manifest
    from taqs.replay._predict import prediction_source

    out, res = batch
    p = res.predictions[0]
    assert set(res.kits) == {p.result_before, p.result_after}
    for name in (p.result_before, p.result_after):
        kit, folder = res.kits[name], logs_dir(Path(out)) / name
        m = read_manifest(folder)
        assert (kit.sha256, kit.settings_sha256) == (m["log"]["sha256"], m["settings_sha256"])
        flight, recorded = _load_side(folder, m)
        assert recorded.thrust_n is not None  # the EKF's, as estimate.parquet holds them
        _same(kit.recorded, recorded, "recorded")
        assert set(kit.flight.topics) == set(KIT_TOPICS) and kit.flight.metadata == flight.metadata
        for t in KIT_TOPICS:
            pd.testing.assert_frame_equal(kit.flight.topics[t], flight.topics[t], check_exact=True)
    # flight A identified its parameters: its own replay's source stands for A
    folder = logs_dir(Path(out)) / p.result_before
    flight, recorded = _load_side(folder, read_manifest(folder))
    src = prediction_source(flight, json.loads((folder / "PARAMS.json").read_text()), recorded)
    kit_src = res.kits[p.result_before].source
    for f in ("model", "feedback", "process"):
        _same(getattr(kit_src, f), getattr(src, f), f)
    # flight B's identification failed: it hands over no source (nothing to predict from)
    assert res.kits[p.result_after].source is None


def test_a_prediction_from_the_hand_off_reads_nothing_again(batch, monkeypatch) -> None:
    import taqs.fleet._predict as fp

    out, res = batch
    p = res.predictions[0]
    from_disk = fp.predict_pair(Path(out), p.vehicle, p.result_before, p.result_after)
    assert from_disk.as_dict() == p.as_dict()   # the batch's, made from the hand-offs

    def no_read(*a, **k):
        raise AssertionError("read from the result folder although handed over")
    monkeypatch.setattr(fp, "_load_side", no_read)
    monkeypatch.setattr("taqs.replay._predict.prediction_source", no_read)
    handed = fp.predict_pair(Path(out), p.vehicle, p.result_before, p.result_after,
                             kits=res.kits)
    assert handed.as_dict() == from_disk.as_dict()
    # a kit of another run of the log (other content or settings) is not used
    other = {k: dataclasses.replace(v, sha256="0" * 64) for k, v in res.kits.items()}
    with pytest.raises(AssertionError, match="result folder"):
        fp.predict_pair(Path(out), p.vehicle, p.result_before, p.result_after, kits=other)


def test_pairs_predicted_on_forked_workers_equal_the_serial_ones(batch) -> None:
    import taqs.fleet._predict as fp

    out, res = batch
    p = res.predictions[0]
    pairs = [(p.vehicle, p.result_before, p.result_after)] * 2
    got = fp._predict_in_pool(Path(out), pairs, [0, 1], 2, {}, res.kits, fp.FLEET_REALISATIONS,
                              0)
    assert sorted(got) == [0, 1]
    assert got[0].as_dict() == got[1].as_dict() == p.as_dict()


def test_a_flight_b_without_a_figure_to_compare_flies_no_realisation(batch, monkeypatch) -> None:
    """The batch's predictions fly no Monte Carlo for a flight B none of the paper's claims
    applies to (its figures would be compared with nothing); ``taqs predict`` still flies it
    (``figures_only`` is the batch's)."""
    import dataclasses as dc

    import taqs.replay._predict as rp
    from taqs.replay import MonteCarloConfig

    out, res = batch
    p = res.predictions[0]
    a, b = res.kits[p.result_before], res.kits[p.result_after]
    params = json.loads((Path(out) / "logs" / p.result_before / "PARAMS.json").read_text())
    r = b.recorded
    keep = r.t_s <= r.t_s[0] + 2.0   # on the ground: no claim's window applies
    short = dc.replace(r, **{f: getattr(r, f)[keep] for f in (
        "t_s", "position_m_W", "velocity_m_s_W", "euler_rad", "body_rates_rad_s", "thrust_n")})
    mc = MonteCarloConfig(n_realisations=2, seed=0, workers=1)
    flown = rp.predict_flight(a.flight, params, a.recorded, b.flight, short, mc=mc,
                              source_a=a.source)
    assert flown.case.n == 2 and flown.claims == ()

    def boom(*args, **kw):
        raise AssertionError("a realisation was flown")
    monkeypatch.setattr(rp, "run_monte_carlo", boom)
    empty = rp.predict_flight(a.flight, params, a.recorded, b.flight, short, mc=mc,
                              source_a=a.source, figures_only=True)
    assert empty.case.n == empty.case.n_ok == 0 and empty.claims == ()
    assert empty.case.messages == (rp.NO_FIGURE,)
    assert empty.source == flown.source


def test_a_hand_offs_size_is_what_pandas_counts() -> None:
    """The kit's byte count (fleet.handoff._frame_bytes) equals pandas'
    ``memory_usage(index=True, deep=False).sum()`` exactly, numpy columns (from the dtypes)
    and extension ones (pandas' own count) alike."""
    import numpy as np

    from taqs.fleet._handoff import _frame_bytes

    frames = [
        pd.DataFrame({"x": np.arange(7.0), "n": np.arange(7, dtype=np.int32),
                      "ok": np.ones(7, bool)}, index=pd.Index(np.linspace(0, 1, 7), name="t_s")),
        pd.DataFrame({"a": np.arange(5.0)}),                      # a RangeIndex
        pd.DataFrame({"s": ["x", "y"], "v": [1.0, 2.0]}),       # an object column
        pd.DataFrame({"s": pd.array(["x", None], dtype="string"),
                      "b": pd.array([True, None], dtype="boolean")}),
        pd.DataFrame(),
    ]
    for df in frames:
        assert _frame_bytes(df) == int(df.memory_usage(index=True, deep=False).sum())


def test_only_pairs_that_fly_realisations_go_to_forked_processes(batch, tmp_path: Path,
                                                                 monkeypatch) -> None:
    """With ``jobs > 1`` the pairs whose flight B has one of the paper's figures measured
    (a check in its table row) are predicted in forks; the others replay nothing and are
    predicted in this process (a pool of forks cost about 0.1 s of CPU for pairs of 5 ms).
    The predictions are the same either way (compared as dicts, exactly)."""
    import shutil

    import taqs.fleet._predict as fp

    out, res = batch
    work = tmp_path / "out"
    shutil.copytree(out, work)
    (work / fp.PREDICTIONS_JSON).unlink(missing_ok=True)
    p = res.predictions[0]
    monkeypatch.setattr(fp, "consecutive_pairs", lambda table: [
        (p.vehicle, p.result_before, p.result_after)] * 2)
    pooled: list[list[int]] = []
    real_pool = fp._predict_in_pool

    def pool(out_, pairs, todo, *args):
        pooled.append(list(todo))
        return real_pool(out_, pairs, todo, *args)
    monkeypatch.setattr(fp, "_predict_in_pool", pool)
    table = res.table.copy()
    table["claim_x"], table["claim_x_pass"] = float("nan"), pd.array([None] * len(table),
                                                                      dtype="boolean")
    for col in [c for c in fp.check_names(table) if c != "claim_x"]:
        table[col] = float("nan")   # no figure measured on any flight
    quiet = fp.predict_consecutive(work, table, kits=res.kits, jobs=2)
    assert pooled == [] and fp._flies(table) == set()
    (work / fp.PREDICTIONS_JSON).unlink()
    table.loc[table["result"] == p.result_after, "claim_x"] = 0.1
    flying = fp.predict_consecutive(work, table, kits=res.kits, jobs=2)
    assert pooled == [[0, 1]] and fp._flies(table) == {p.result_after}
    assert [q.as_dict() for q in quiet] == [q.as_dict() for q in flying] == [p.as_dict()] * 2

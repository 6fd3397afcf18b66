"""Cross-flight prediction in a batch: each flight of a vehicle predicted from its previous one.

For every vehicle, its analysed flights are taken in order of t0 (the order of the jump test,
:mod:`fleet.trends`), and each flight B is predicted from the flight A before it with
:func:`replay.predict_flight` -- the code of ``taqs predict A --against B``: A's identified
model (PARAMS.json), estimate error and air; B's controller, gains, references and initial
state; a Monte Carlo of ``n`` realisations giving each of the paper's figures as a median and a
90 % interval, and whether B's recording falls inside.

The inputs come from the result folders the batch landed (no stage is re-run): each log's
flight (the log itself, or ``flight.mcap`` for an imported ULog), its state trajectory
(``estimate.parquet`` when the state source is the EKF, else the log's state topic) and A's
``PARAMS.json``. A pair is **skipped** (with the reason) when A has no identified parameters
(the batch replays nothing on a nominal model either), when a log is gone, or when the
flights cannot be replayed (commands in normalised units); a pair whose replay fails is
**failed**. Results are kept in ``RESULTS/predictions.json``, keyed by both logs' content and
settings hashes, the toolkit version and the Monte Carlo settings, so a rerun that changed
nothing predicts nothing again.

With a 90 % interval, about one figure in ten falls outside by chance when the model is right;
the fleet report says so next to the count.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from taqs.fleet._handoff import PredictionKit
from taqs.fleet._results import logs_dir, read_manifest
from taqs.fleet._table import check_names
from taqs.fleet._trends import _ordered, plain
from taqs.errors import TaqsError

__all__ = [
    "PREDICTIONS_JSON",
    "PairPrediction",
    "consecutive_pairs",
    "predict_consecutive",
    "prediction_cards",
    "prediction_columns",
    "prediction_section",
]

PREDICTIONS_JSON = "predictions.json"
#: Monte Carlo realisations per pair (the minimum the report's own choice uses)
FLEET_REALISATIONS = 5


@dataclass(frozen=True)
class PairPrediction:
    """Flight ``result_after`` of ``vehicle`` predicted from ``result_before``.

    ``status`` is ``"ok"``, ``"skipped"`` (not predictable; ``message`` says why) or
    ``"failed"`` (the replay failed). ``claims`` holds per figure: ``id``, ``claim``, ``band``,
    ``unit``, ``recorded``, ``median``, ``lo``, ``hi`` (the 90 % interval) and ``inside``.
    """

    vehicle: str
    result_before: str
    result_after: str
    log_before: str
    log_after: str
    status: str
    message: str = ""
    n: int = 0
    claims: tuple[dict[str, Any], ...] = ()
    source: dict[str, str] = field(default_factory=dict)
    key: str = ""

    @property
    def n_inside(self) -> int:
        return sum(1 for c in self.claims if c.get("inside"))

    @property
    def outside(self) -> list[str]:
        return [str(c["id"]) for c in self.claims if not c.get("inside")]

    def as_dict(self) -> dict[str, Any]:
        return {"vehicle": self.vehicle, "result_before": self.result_before,
                "result_after": self.result_after, "log_before": self.log_before,
                "log_after": self.log_after, "status": self.status, "message": self.message,
                "n": self.n, "claims": [dict(c) for c in self.claims],
                "source": dict(self.source), "key": self.key,
                "inside": self.n_inside, "compared": len(self.claims)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PairPrediction:
        return cls(str(d["vehicle"]), str(d["result_before"]), str(d["result_after"]),
                   str(d.get("log_before", "")), str(d.get("log_after", "")), str(d["status"]),
                   str(d.get("message", "")), int(d.get("n", 0)),
                   tuple(dict(c) for c in d.get("claims", [])), dict(d.get("source", {})),
                   str(d.get("key", "")))


def consecutive_pairs(table: pd.DataFrame) -> list[tuple[str, str, str]]:
    """(vehicle, result before, result after) for each consecutive pair of analysed flights
    of a vehicle (by t0, as :func:`fleet.parameter_jumps`)."""
    if table.empty or not {"vehicle", "result", "status"} <= set(table.columns):
        return []
    table = plain(table)
    ok = table[table["status"].isin(("ok", "partial")) & table["vehicle"].notna()]
    out: list[tuple[str, str, str]] = []
    for vehicle, group in ok.groupby(ok["vehicle"].astype(str), sort=True):
        results = _ordered(group)["result"].astype(str).to_list()
        out.extend((str(vehicle), a, b) for a, b in zip(results, results[1:]))
    return out


def _pair_key(m_a: dict[str, Any], m_b: dict[str, Any], n: int, seed: int) -> str:
    from taqs import __version__

    parts = [m_a.get("log", {}).get("sha256"), m_a.get("settings_sha256"),
             m_b.get("log", {}).get("sha256"), m_b.get("settings_sha256"), __version__, n, seed]
    return hashlib.sha256(json.dumps(parts, default=str).encode()).hexdigest()


def _identified(m: dict[str, Any]) -> bool:
    return bool(m.get("parameters")) and not any(
        (e or {}).get("stage") == "sysid" for e in m.get("stage_errors") or [])


def _load_side(folder: Path, m: dict[str, Any]) -> tuple[Any, Any]:
    """(flight, state trajectory) of a landed log, from its result folder."""
    from taqs.flightlog import read_flight
    from taqs.replay import Trajectory

    log = Path(m["log"]["path"])
    if m["log"].get("format") == "ulog":
        log = folder / "flight.mcap"
    if not log.is_file():
        raise FileNotFoundError(f"{log}: the log is gone")
    flight = read_flight(log)
    label = str((m.get("row") or {}).get("state_source") or "")
    if label.startswith("EKF"):
        df = pd.read_parquet(folder / "estimate.parquet")
        return flight, Trajectory.from_frame(df, label=label)
    return flight, Trajectory.from_flight(flight, label or "/state_estimate")


def _claims_of(pred: Any) -> tuple[dict[str, Any], ...]:
    def num(x: float) -> float | None:
        return float(x) if math.isfinite(x) else None
    return tuple({"id": c.claim_id, "claim": c.text, "band": num(c.band), "unit": c.unit,
                  "recorded": num(c.recorded), "median": num(c.interval.median),
                  "lo": num(c.interval.lo), "hi": num(c.interval.hi), "inside": bool(c.inside)}
                 for c in pred.claims)


def _loaded_side(base: Path, result: str, m: dict[str, Any],
                 loaded: dict[str, tuple[Any, Any]] | None) -> tuple[Any, Any]:
    """:func:`_load_side`, through ``loaded`` (result -> (flight, trajectory)) when given:
    flight B of one pair is flight A of the next, read once. Only the latest two are kept."""
    if loaded is None:
        return _load_side(base / result, m)
    if result not in loaded:
        side = _load_side(base / result, m)
        for old in list(loaded)[:-1]:
            del loaded[old]
        loaded[result] = side
    return loaded[result]


def _kit_of(kits: Mapping[str, PredictionKit] | None, result: str, m: dict[str, Any]
            ) -> PredictionKit | None:
    """The hand-off of ``result`` when it is from the landed run (same log content and
    settings as its manifest), else None."""
    kit = (kits or {}).get(result)
    if kit is None or kit.sha256 != m.get("log", {}).get("sha256") \
            or kit.settings_sha256 != m.get("settings_sha256"):
        return None
    return kit


def _sides(base: Path, before: str, after: str, m_a: dict[str, Any], m_b: dict[str, Any],
           kits: Mapping[str, PredictionKit] | None,
           loaded: dict[str, tuple[Any, Any]] | None) -> tuple[Any, Any, Any, Any, Any]:
    """(flight A, trajectory A, flight B, trajectory B, A's FlightSource or None): from the
    workers' hand-offs (:mod:`fleet.handoff`) when both logs have one and A's carries its
    source, else read from the result folders."""
    kit_a, kit_b = _kit_of(kits, before, m_a), _kit_of(kits, after, m_b)
    if kit_a is not None and kit_b is not None and kit_a.source is not None:
        return kit_a.flight, kit_a.recorded, kit_b.flight, kit_b.recorded, kit_a.source
    fa, ra = _loaded_side(base, before, m_a, loaded)
    fb, rb = _loaded_side(base, after, m_b, loaded)
    return fa, ra, fb, rb, None


def predict_pair(results: Path, vehicle: str, before: str, after: str, *,
                 n: int = FLEET_REALISATIONS, seed: int = 0,
                 cached: dict[str, PairPrediction] | None = None,
                 loaded: dict[str, tuple[Any, Any]] | None = None,
                 kits: Mapping[str, PredictionKit] | None = None) -> PairPrediction:
    """One pair's prediction (``cached`` entries with the same key are reused; ``loaded``:
    flights and trajectories already read, see :func:`_loaded_side`; ``kits``: the workers'
    hand-offs by result name, :mod:`fleet.handoff`)."""
    from taqs.replay import MonteCarloConfig, predict_flight

    base = logs_dir(results)
    m_a, m_b = read_manifest(base / before) or {}, read_manifest(base / after) or {}
    la, lb = str(m_a.get("log", {}).get("name", before)), str(m_b.get("log", {}).get("name", after))
    key = _pair_key(m_a, m_b, n, seed)
    old = (cached or {}).get(f"{before}\n{after}")
    if old is not None and old.key == key:
        return old

    def done(status: str, message: str = "", **kw: Any) -> PairPrediction:
        return PairPrediction(vehicle, before, after, la, lb, status, message, key=key, **kw)
    if not _identified(m_a):
        return done("skipped", f"{la} has no identified parameters (nothing to predict from)")
    try:
        fa, ra, fb, rb, source_a = _sides(base, before, after, m_a, m_b, kits, loaded)
        params = json.loads((base / before / "PARAMS.json").read_text(encoding="utf-8"))
    except (OSError, TaqsError, ValueError, KeyError) as exc:
        return done("skipped", f"cannot load the pair: {exc}")
    try:
        pred = predict_flight(fa, params, ra, fb, rb, source_a=source_a,
                              # in this process: a pool forked per pair for 5 replays cost
                              # more than it saved (the figures do not depend on it: one
                              # seed per realisation); the pairs share the cores instead
                              mc=MonteCarloConfig(n_realisations=n, seed=seed, workers=1),
                              # a flight B without a figure to compare flies nothing
                              figures_only=True)
    except TaqsError as exc:
        status = "skipped" if type(exc).__name__ == "ProfileError" else "failed"
        return done(status, str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    return done("ok", "; ".join(pred.case.messages) if not pred.case.n else "",
                n=pred.case.n_ok, claims=_claims_of(pred), source=dict(pred.source))


def _read_cache(path: Path) -> dict[str, PairPrediction]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        return {f"{d['result_before']}\n{d['result_after']}": PairPrediction.from_dict(d)
                for d in doc.get("pairs", [])}
    except (OSError, ValueError, KeyError, TypeError):
        return {}


#: what the forked prediction workers inherit (:func:`_predict_in_pool`): results folder,
#: pairs, cache, hand-offs, n, seed
_POOL_WORK: tuple[Any, ...] | None = None


def _pool_predict(i: int) -> PairPrediction:
    """Pair ``i`` of :data:`_POOL_WORK`, in a forked prediction worker."""
    assert _POOL_WORK is not None
    out, pairs, cached, kits, n, seed = _POOL_WORK
    v, a, b = pairs[i]
    return predict_pair(out, v, a, b, n=n, seed=seed, cached=cached, kits=kits, loaded=None)


def _predict_in_pool(out: Path, pairs: list[tuple[str, str, str]], todo: list[int],
                     jobs: int, cached: dict[str, PairPrediction],
                     kits: Mapping[str, PredictionKit] | None, n: int, seed: int
                     ) -> dict[int, PairPrediction]:
    """The pairs ``todo`` on ``jobs`` forked processes (the hand-offs are inherited, not
    sent); the most expensive first. Pairs a broken pool lost are left to the caller."""
    global _POOL_WORK
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    from taqs.fleet._executors import _die_with_parent

    # longest first: the replayed span grows with flight B's estimate (its length in samples)
    order = sorted(todo, key=lambda i: -_span_of(kits, pairs[i][2]))
    got: dict[int, PairPrediction] = {}
    _POOL_WORK = (out, pairs, cached, kits, n, seed)
    try:
        with ProcessPoolExecutor(max_workers=min(jobs, len(order)),
                                 mp_context=multiprocessing.get_context("fork"),
                                 initializer=_die_with_parent) as pool:
            futures = {i: pool.submit(_pool_predict, i) for i in order}
            for i, fut in futures.items():
                try:
                    got[i] = fut.result()
                except BrokenProcessPool:
                    continue
    finally:
        _POOL_WORK = None
    return got


def _span_of(kits: Mapping[str, PredictionKit] | None, result: str) -> int:
    kit = (kits or {}).get(result)
    return int(kit.recorded.t_s.size) if kit is not None else 0


def _can_fork() -> bool:
    import multiprocessing
    import os

    return "fork" in multiprocessing.get_all_start_methods() and os.uname().sysname == "Linux"


def predict_consecutive(results: str | Path, table: pd.DataFrame, *,
                        n: int = FLEET_REALISATIONS, seed: int = 0,
                        kits: Mapping[str, PredictionKit] | None = None,
                        jobs: int = 1) -> list[PairPrediction]:
    """Predict each analysed flight of a vehicle from the one before it; write
    ``RESULTS/predictions.json`` (atomically) and return the pairs.

    ``kits``: the workers' hand-offs by result name (:mod:`fleet.handoff`: nothing read or
    derived again); ``jobs``: pairs predicted at once in forked processes (the same numbers:
    each pair is its own seeded computation).
    """
    from taqs.flightlog import write_text_atomic

    out = Path(results)
    path = out / PREDICTIONS_JSON
    cached = _read_cache(path)
    pairs = consecutive_pairs(table)
    done: dict[int, PairPrediction] = {}
    if jobs > 1 and _can_fork():
        # forked processes only for the pairs that fly realisations: a pair whose flight B
        # has no figure to compare replays nothing (about 5 ms here, against about 0.1 s of
        # CPU for a pool of forks), and is predicted in this process
        flies = _flies(table)
        todo = [i for i, p in enumerate(pairs)
                if p[2] in flies and not _is_cached(out, p, cached, n, seed)]
        if len(todo) > 1:
            done = _predict_in_pool(out, pairs, todo, jobs, cached, kits, n, seed)
    loaded: dict[str, tuple[Any, Any]] = {}  # a vehicle's pairs share a flight: read once
    preds = [done[i] if i in done else
             predict_pair(out, v, a, b, n=n, seed=seed, cached=cached, loaded=loaded, kits=kits)
             for i, (v, a, b) in enumerate(pairs)]
    doc = {"format": "taqs.fleet.predictions", "realisations": n, "interval": 0.90,
           "pairs": [p.as_dict() for p in preds]}
    text = json.dumps(doc, indent=1, sort_keys=True, allow_nan=False) + "\n"
    try:
        same = path.read_text(encoding="utf-8") == text
    except OSError:
        same = False
    if not same:
        write_text_atomic(path, text)
    return preds


def _flies(table: pd.DataFrame) -> set[str]:
    """The results whose prediction as a flight B flies its Monte Carlo, as far as the table
    tells: those with one of the paper's figures measured (a check in their row; a claim
    that does not apply to a flight is no check). It decides only where a pair is predicted
    (the numbers are the same in this process and in a fork)."""
    if table.empty or "result" not in table.columns:
        return set()
    names = check_names(table)
    if not names:
        return set()
    measured = plain(table)[names].notna().any(axis=1)
    return set(table.loc[measured.to_numpy(), "result"].astype(str))


def _is_cached(out: Path, pair: tuple[str, str, str], cached: dict[str, PairPrediction],
               n: int, seed: int) -> bool:
    """True when ``cached`` holds this pair's prediction for the landed runs of its logs."""
    _, a, b = pair
    old = cached.get(f"{a}\n{b}")
    if old is None:
        return False
    base = logs_dir(out)
    return old.key == _pair_key(read_manifest(base / a) or {}, read_manifest(base / b) or {},
                                n, seed)


def prediction_columns(table: pd.DataFrame, preds: Sequence[PairPrediction]) -> pd.DataFrame:
    """``table`` with, on each predicted flight's row, ``predicted_from`` (the previous
    flight's result), ``prediction_status``, ``prediction_inside`` / ``prediction_compared``
    (figures inside the 90 % interval / compared) and ``prediction_outside`` (their ids)."""
    if table.empty or not preds:
        return table
    by_after = {p.result_after: p for p in preds}
    t = table.copy()
    res = t["result"].astype(str)
    t["predicted_from"] = [by_after[r].result_before if r in by_after else None for r in res]
    t["prediction_status"] = [by_after[r].status if r in by_after else None for r in res]
    t["prediction_inside"] = [float(by_after[r].n_inside) if r in by_after
                              and by_after[r].status == "ok" else math.nan for r in res]
    t["prediction_compared"] = [float(len(by_after[r].claims)) if r in by_after
                                and by_after[r].status == "ok" else math.nan for r in res]
    t["prediction_outside"] = [";".join(by_after[r].outside) or None if r in by_after
                               and by_after[r].status == "ok" else None for r in res]
    t.attrs = dict(table.attrs)
    return t


def prediction_cards(preds: Sequence[PairPrediction] | None) -> list[tuple[object, str, str]]:
    """The fleet report's headline cards (value, label, css class) of the predictions: the
    figures outside their 90 % interval are "bad" when more than one in ten (the chance rate)
    fall outside, and the pairs that could not be predicted are counted."""
    if preds is None:
        return []
    ok = [p for p in preds if p.status == "ok"]
    compared = sum(len(p.claims) for p in ok)
    outside = compared - sum(p.n_inside for p in ok)
    not_run = len(preds) - len(ok)
    return [(f"{outside}/{compared}", "predicted figures outside the 90 % interval",
             "bad" if outside > 0.1 * compared else "ok"),
            (not_run, "flight pairs not predicted", "bad" if not_run else "ok")]


def _f(x: Any) -> str:
    return "-" if x is None or not math.isfinite(float(x)) else f"{float(x):.3g}"


def prediction_section(preds: Sequence[PairPrediction] | None) -> str:
    """The fleet report's section on the consecutive-flight predictions (HTML; "" for None:
    the batch did not predict)."""
    import html

    if preds is None:
        return ""
    e = html.escape
    ok = [p for p in preds if p.status == "ok"]
    compared = sum(len(p.claims) for p in ok)
    inside = sum(p.n_inside for p in ok)
    parts = ["<h2>Each flight predicted from the vehicle's previous flight</h2>",
             '<p class="muted">From flight A (the previous analysed flight of the vehicle, by '
             "t0): its identified model, estimate error and air; from flight B: its "
             f"controller, references and initial state (<code>taqs predict A --against "
             f"B</code>, {FLEET_REALISATIONS} Monte Carlo realisations per pair). With a 90 % "
             "interval about one figure in ten falls outside by chance when the model is "
             "right; more than that says the vehicle changed between the flights, or the "
             "model does not carry over.</p>"]
    if not preds:
        parts.append('<p class="muted">No vehicle has two analysed flights.</p>')
        return "".join(parts)
    cls = "ok" if compared and inside >= 0.9 * compared else "bad"
    parts.append(f'<p class="{cls if compared else "muted"}">{inside} of {compared} recorded '
                 f"figures inside their 90 % interval, over {len(ok)} predicted pairs "
                 f"({len(preds) - len(ok)} not predicted).</p>")
    rows = []
    for p in preds:
        if p.status != "ok" or not p.claims:
            rows.append(f"<tr><td class=l>{e(p.vehicle)}</td><td class=l>{e(p.log_before)}</td>"
                        f"<td class=l>{e(p.log_after)}</td><td class=l colspan=4>{e(p.status)}"
                        f": {e(p.message or 'no figure to compare')}</td></tr>")
            continue
        for c in p.claims:
            good = bool(c.get("inside"))
            rows.append(
                f"<tr><td class=l>{e(p.vehicle)}</td><td class=l>{e(p.log_before)}</td>"
                f"<td class=l>{e(p.log_after)}</td><td class=l>{e(str(c.get('claim')))}</td>"
                f"<td>{_f(c.get('recorded'))} {e(str(c.get('unit', '')))}</td>"
                f"<td>{_f(c.get('median'))} [{_f(c.get('lo'))}, {_f(c.get('hi'))}]</td>"
                f'<td class="{"ok" if good else "bad"}">{"yes" if good else "NO"}</td></tr>')
    parts.append('<div class="scroll"><table><tr><th class=l>vehicle</th><th class=l>from</th>'
                 "<th class=l>to</th><th class=l>figure</th><th>recorded</th>"
                 "<th>predicted median [90 %]</th><th>inside</th></tr>" + "".join(rows)
                 + "</table></div>")
    return "".join(parts)

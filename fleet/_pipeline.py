"""The toolkit's stages for a batch: one function per stage, each calling that stage's library.

=========  ======================================  ========================================
stage      library call                            output in the log's result folder
=========  ======================================  ========================================
import     ``flightlog.import_ulog`` (ULogs)  ``flight.mcap`` (the imported flight)
read       ``flightlog.read_flight`` (MCAP)        ``findings.json`` (data-quality findings)
ekf        ``pipeline.run_estimation``             ``estimate.parquet`` (the states)
sysid      ``pipeline.identify_flight``            ``PARAMS.json`` (docs/params-schema.md)
replay     ``pipeline.replay_on``                  ``replay.json`` (closed/open loop, what-if)
claims     ``pipeline.judge_claims``               ``claims.json`` (the paper's figures)
report     ``report.build_report``                 ``summary.json``, ``report.html``
=========  ======================================  ========================================

Each stage hands its in-memory result to the next through ``ctx.artifacts`` and adds what the
fleet table needs to ``ctx.row`` / ``ctx.parameters`` / ``ctx.checks``. The rules (EKF
configuration by metadata, state source, EKF verdict, claims, PARAMS.json) are the single-flight
pipeline's (:mod:`pipeline`): a batch gives the numbers ``taqs report`` and ``identify-params``
give for the same log.
"""

from __future__ import annotations

import json
import math
import sys
from typing import TYPE_CHECKING, Any

from taqs.fleet._settings import BatchSettings
from taqs.fleet._stage import Check, Parameter, Stage, StageContext
from taqs.errors import NotIdentifiableError
from taqs.userfiles import parse_toml

if TYPE_CHECKING:  # the stages import their libraries when they run (warm_up before forking)
    from taqs.estimation import EkfConfig
    from taqs.flightlog import Flight

__all__ = [
    "check_settings",
    "default_stages",
    "stage_claims",
    "stage_ekf",
    "stage_import",
    "stage_read",
    "stage_replay",
    "stage_report",
    "stage_sysid",
    "warm_up",
]


def _is_ulog(ctx: StageContext) -> bool:
    return ctx.log_format == "ulog"


def _json(ctx: StageContext, name: str, doc: Any) -> None:
    ctx.output(name).write_text(json.dumps(doc, indent=1, sort_keys=True, allow_nan=False,
                                           default=str) + "\n", encoding="utf-8")


def stage_import(ctx: StageContext) -> None:
    """ULog -> Flight (``flightlog.import_ulog``), written as ``flight.mcap``."""
    from taqs.flightlog import write_flight
    from taqs.flightlog import import_ulog

    flight = import_ulog(ctx.log_path)
    write_flight(flight, ctx.output("flight.mcap"))
    ctx.artifacts["flight"] = flight




def _finite(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return float("nan")
    return v if math.isfinite(v) else float("nan")


def stage_read(ctx: StageContext) -> None:
    """Read the MCAP log (or take the imported flight); identity and data quality to the row."""
    from taqs.flightlog import read_flight
    from taqs.flightlog import flight_record, vehicle_record

    flight = ctx.artifacts.get("flight")
    if flight is None:
        flight = read_flight(ctx.log_path, strict=ctx.settings.strict)
        ctx.artifacts["flight"] = flight
    _json(ctx, "findings.json", [f.to_dict() for f in flight.findings])
    vehicle = vehicle_record(flight)
    record = flight_record(flight)
    if vehicle.vehicle_id:
        ctx.row["vehicle"] = vehicle.vehicle_id
    ctx.row["t0_ns"] = int(flight.t0_ns)
    ctx.row["case"] = record.raw.get("case") or None
    ctx.row["controller"] = record.raw.get("controller") or None
    ends = [float(df.index[-1]) for df in flight.topics.values() if len(df)]
    ctx.row["duration_s"] = max(ends) if ends else float("nan")
    for sev in ("error", "warning"):
        ctx.row[f"findings_{sev}"] = sum(1 for f in flight.findings if f.severity == sev)


def _ekf_values(settings: BatchSettings) -> dict[str, Any] | None:
    """The EKF values of the settings' TOML (top level or ``[ekf]``), None without one."""
    text = settings.ekf_config_toml
    if text is None:
        return None
    doc = parse_toml(text, "EKF config")  # depth and integer limits
    return doc["ekf"] if isinstance(doc.get("ekf"), dict) else doc


def _ekf_config(ctx: StageContext, flight: Flight) -> EkfConfig:
    """The EKF config as ``taqs ekf-replay`` builds it: the defaults by the flight's metadata
    (``pipeline.ekf_config_for``: PX4's for an imported PX4 log, whatever its suffix), then
    the TOML."""
    from taqs.pipeline import ekf_config_for

    return ekf_config_for(flight, _ekf_values(ctx.settings))


def check_settings(settings: BatchSettings) -> None:
    """Fail fast on settings every log would fail on (a bad EKF config: ConfigError, exit 4)."""
    from taqs.estimation import EkfConfig

    values = _ekf_values(settings)
    if values is not None:
        for base in (EkfConfig(), EkfConfig.for_imported_px4()):
            EkfConfig.from_mapping(values, base, source="EKF config")


def stage_ekf(ctx: StageContext) -> None:
    """EKF and RTS smoother (``pipeline.run_estimation``); states, the state source and the
    EKF verdict (``pipeline.ekf_verdict``: every real sensor the filter fused)."""
    from taqs.pipeline import choose_state_source, ekf_verdict, run_estimation, state_trajectory

    flight = ctx.artifacts["flight"]
    result = run_estimation(flight, _ekf_config(ctx, flight), smooth=ctx.settings.smooth,
                            keep_filtered=False)  # one trajectory: the smoothed one is used
    if not result.success:
        raise NotIdentifiableError(f"EKF diverged: {result.message}")
    from taqs.report import ekf_view

    source = choose_state_source(flight, estimation=result, ekf_ran=True)
    ctx.artifacts["estimate"] = result
    ctx.artifacts["state_source"] = source
    traj = ctx.artifacts["trajectory"] = state_trajectory(flight, source, result)
    # the EKF as the report takes it (its states: the trajectory above when they are the source)
    ctx.artifacts["ekf_view"] = ekf_view(result, estimate=traj if source.kind == "ekf" else None)
    ctx.row["state_source"] = source.label
    frame = result.states.to_frame()
    frame.to_parquet(ctx.output("estimate.parquet"))
    if ctx.artifacts.get("handoff") and source.label.startswith("EKF"):
        from taqs.fleet._handoff import estimate_kit_trajectory

        # the trajectory the predictions read back from estimate.parquet, from the same table
        ctx.artifacts["kit_recorded"] = estimate_kit_trajectory(frame, source.label)
    del frame
    verdict = ekf_verdict(result)
    ctx.artifacts["ekf_verdict"] = verdict
    for name, inside in verdict.inside_95.items():
        ctx.row[f"ekf_nis95_{name}"] = _finite(inside)
        ctx.row[f"ekf_rejected_{name}"] = int(verdict.rejected[name])
    ctx.row["ekf_consistent"] = bool(verdict.consistent)
    ctx.row["ekf_health"] = result.health.verdict  # ok | degraded | diverged
    acc = result.accuracy.get("smoothed" if ctx.settings.smooth else "filtered")
    if acc is not None:  # only logs with /ground_truth (simulated)
        for key in ("roll_deg", "pitch_deg", "yaw_deg", "velocity_h_m_s", "height_m"):
            ctx.row[f"ekf_rms_{key}"] = _finite(getattr(acc, key))


def stage_sysid(ctx: StageContext) -> None:
    """Identification (``pipeline.identify_flight``) on the state source's states.

    PARAMS.json is written even when nothing could be identified (its warnings say why);
    the stage then raises :class:`NotIdentifiableError` (exit class 6) and the log is partial.
    """
    from taqs.pipeline import LogRef, identify_flight

    flight = ctx.artifacts["flight"]
    source = ctx.artifacts["state_source"]
    ident = identify_flight(flight, source, ctx.artifacts.get("estimate"),
                            log=LogRef(str(ctx.log_path), ctx.log_sha256, source))
    result = ident.result
    doc = dict(ident.document)
    _json(ctx, "PARAMS.json", doc)
    codes = sorted({w.get("code", "") for w in doc.get("warnings", [])})
    ctx.row["sysid_warnings"] = ";".join(c for c in codes if c) or None
    if not result.success:
        raise NotIdentifiableError(f"{ctx.log_path.name}: {result.message or 'nothing identified'}")
    ctx.artifacts["params"] = doc
    ctx.artifacts["identified_params"] = ident.params
    ctx.artifacts["sysid_result"] = result
    for name, entry in doc.get("parameters", {}).items():
        if entry.get("value") is None:  # not identified: no number (the table shows NaN)
            continue
        std = entry.get("std")
        ctx.parameters[name] = Parameter(float(entry["value"]),
                                         float(std) if std is not None else float("nan"),
                                         str(entry.get("unit", "")))
    for ch, fit in doc.get("fit", {}).items():
        val = (fit.get("validation") or {}).get("output") or {}
        if val.get("vaf_pct") is not None:
            ctx.row[f"fit_vaf_{ch}_pct"] = _finite(val["vaf_pct"])
        if val.get("theil_u") is not None:
            ctx.row[f"fit_theil_u_{ch}"] = _finite(val["theil_u"])


def _has_params(ctx: StageContext) -> bool:
    """The replay needs identified parameters (a nominal-model replay would mislead). An
    imported PX4 log (normalised commands) is replayed in rotor-command units
    (``replay.normalised``)."""
    return "params" in ctx.artifacts or "borrowed" in ctx.artifacts


def _replay_params(ctx: StageContext) -> tuple[Any, str | None]:
    """(parameters the replay flies, the log they were borrowed from or None).

    A flight the batch gave its vehicle's identification flight's PARAMS.json
    (:mod:`fleet.borrow`: it does not identify its b_i itself) is replayed on that one.
    """
    from taqs.pipeline import as_params

    from taqs.fleet._borrow import borrowed_document

    borrowed = ctx.artifacts.get("borrowed")
    if borrowed is None:
        return ctx.artifacts.get("identified_params"), None
    return as_params(borrowed_document(borrowed)), str(borrowed["log"])


def stage_replay(ctx: StageContext) -> None:
    """Closed- and open-loop replay on the identified model (``pipeline.replay_on``), from
    the state source's trajectory; on the vehicle's identification flight's model when the
    batch lent it one (``params_from`` in replay.json and the row)."""
    from taqs.pipeline import replay_on

    flight = ctx.artifacts["flight"]
    params, params_from = _replay_params(ctx)
    suite = replay_on(flight, params, ctx.artifacts["trajectory"], what_if="basic",
                      monte_carlo=False)  # the fleet table keeps no intervals
    ctx.artifacts["replay"] = suite
    doc: dict[str, Any] = {"controller": suite.controller, "gains_source": suite.gains_source,
                           "errors": dict(suite.errors), "params_from": params_from}
    if params_from is not None:
        ctx.row["params_from"] = params_from
    cl = suite.closed_loop
    if cl is not None:
        doc["closed_loop"] = {"success": bool(cl.success), "message": cl.message,
                              "realtime_factor": _finite(cl.realtime_factor),
                              "comparison": _clean(cl.comparison.as_dict())}
        for ch in cl.comparison.channels:
            if ch.name in REPLAY_CHANNELS:
                ctx.row[f"replay_rms_{ch.name}"] = _finite(ch.rms)
    ol = suite.open_loop
    if ol is not None:
        doc["open_loop"] = {"success": bool(ol.success), "message": ol.message,
                            "vaf_percent": _clean(dict(ol.vaf_percent)),
                            "comparison": _clean(ol.comparison.as_dict())}
        for channel, v in ol.vaf_percent.items():
            ctx.row[f"replay_open_loop_vaf_{channel}_pct"] = _finite(v)
    doc["what_if"] = [{"name": c.name, "description": c.description, "message": c.message,
                       "claims": [_clean(x.as_dict()) for x in c.result.claims]
                       if c.result is not None else []} for c in suite.what_if]
    _json(ctx, "replay.json", doc)


#: closed-loop replay channels summarised in the fleet table
REPLAY_CHANNELS = ("x_m", "y_m", "z_m", "phi_rad", "theta_rad", "psi_rad")


def _clean(x: Any) -> Any:
    """JSON-safe (NaN/inf to None, numpy to Python), via the report's own helper."""
    from taqs.report import json_safe

    return json_safe(x)


def stage_claims(ctx: StageContext) -> None:
    """The paper's figures on the flight (``pipeline.judge_claims``): the same
    :class:`pipeline.Claims` the report shows, on the state source's trajectory.

    A claim that does not apply to the flight (empty window, other controller) is not a
    check. A flight without ``/setpoint`` has no figures (``claims.json`` says so).
    """
    from taqs.pipeline import judge_claims

    flight = ctx.artifacts["flight"]
    claims = judge_claims(flight, ctx.artifacts.get("trajectory"), ctx.artifacts.get("replay"))
    ctx.artifacts["claims"] = claims
    doc = claims.as_dict()
    if claims.status != "ok":
        _json(ctx, "claims.json", {"status": claims.status, "reason": claims.reason,
                                   "items": []})
        return
    for c in claims.recorded:
        if c.passed is None:
            continue
        name = f"claim_{c.claim.id}"
        ctx.checks.append(Check(name, _finite(c.measured), _finite(c.claim.band), c.claim.unit,
                                bool(c.passed), c.claim.text))
        p = claims.predicted.get(c.claim.id)
        if p is not None and p.applicable:
            ctx.row[f"{name}_replay"] = _finite(p.measured)
    _json(ctx, "claims.json", {"status": "ok", "statistic": "p95_abs",
                               "trajectory_source": claims.trajectory_source,
                               "items": _clean(doc["items"])})


def _wants_report(ctx: StageContext) -> bool:
    return bool(ctx.settings.report)


def stage_report(ctx: StageContext) -> None:
    """The log's report (``report.build_report``): ``report.html`` and ``summary.json``."""
    from taqs.report import build_report
    from taqs.report import EkfView, LogInfo, ReportInputs
    from taqs.report import dumps

    flight = ctx.artifacts["flight"]
    view = ctx.artifacts.get("ekf_view")
    if view is not None:
        view = EkfView(view.estimate, view.sensors, view.smoothed, view.filtered,
                       ctx.timings_s.get("ekf"))
    inp = ReportInputs(
        flight=flight, log=LogInfo(path=str(ctx.log_path), sha256=ctx.log_sha256 or None,
                                   size_bytes=ctx.log_path.stat().st_size),
        ekf=view, params=ctx.artifacts.get("params"),
        params_source="identified" if "params" in ctx.artifacts else None,
        sysid_result=ctx.artifacts.get("sysid_result"), replay=ctx.artifacts.get("replay"),
        stage_errors=dict(ctx.errors), timings_s={k: float(v) for k, v in ctx.timings_s.items()},
        state_source=ctx.artifacts.get("state_source"), trajectory=ctx.artifacts.get("trajectory"),
        claims=ctx.artifacts.get("claims"), ekf_verdict=ctx.artifacts.get("ekf_verdict"))
    borrowed = ctx.artifacts.get("borrowed") if "replay" in ctx.artifacts else None
    if borrowed is not None:
        inp.replay_params_from = str(borrowed["log"])
    if "params" not in ctx.artifacts:
        inp.stage_errors.setdefault("identification", ctx.errors.get("sysid", "not run"))
    rep = build_report(inp)
    if borrowed is not None:  # never silently (fleet.borrow)
        rep.summary["params_from"] = {
            "log": borrowed["log"], "params_sha256": borrowed["params_sha256"],
            "note": "replay and predicted figures on this vehicle's identification flight's "
                    "parameters; this flight's own identification is reported as it is"}
    ctx.output("summary.json").write_text(dumps(rep.summary), encoding="utf-8")
    ctx.output("report.html").write_text(rep.html, encoding="utf-8")


def _kernels_called_from_python(modules: dict[str, Any], dispatcher: type) -> list[Any]:
    """The numba kernels of the toolkit's ``modules`` that Python code calls: every kernel but
    those only other kernels call (referenced by a kernel and not exported by a package).

    A kernel only other kernels call is compiled into their cache entries: loading it on
    its own gives the batch nothing (the EKF's building blocks, the JSON scanner's helpers,
    the plant's parts).
    """
    kernels: dict[int, Any] = {}
    exported: set[int] = set()
    for name, mod in modules.items():
        for obj in list(vars(mod).values()):
            if isinstance(obj, dispatcher):
                kernels.setdefault(id(obj), obj)
                if getattr(mod, "__file__", "").endswith("__init__.py"):
                    exported.add(id(obj))
    called: set[int] = set()

    def walk(code: Any, names: dict[str, Any]) -> None:
        for n in code.co_names:
            if isinstance(names.get(n), dispatcher):
                called.add(id(names[n]))
        for c in code.co_consts:
            if hasattr(c, "co_names"):
                walk(c, names)
    for k in kernels.values():
        walk(k.py_func.__code__, k.py_func.__globals__)
    return [k for i, k in kernels.items() if i not in called or i in exported]


def _load_cached_kernels() -> int:
    """Load, from numba's on-disk cache, every compiled kernel of the imported toolkit modules
    that Python calls (:func:`_kernels_called_from_python`) whose cache entry is up to date
    (same code, same machine); returns how many.

    Called before workers fork, each worker then inherits the machine code instead of loading
    it on its first log (about 0.3 s of CPU per worker). A kernel with no such entry is left
    alone (never compiled here: that is the first log's business, as without the warm-up).
    It uses numba's cache index (not public API): anything unexpected skips the kernel.
    """
    try:
        from numba.core.dispatcher import Dispatcher
    except ImportError:  # pragma: no cover - numba is a dependency
        return 0
    loaded = 0
    modules = {name: mod for name, mod in list(sys.modules.items())
               if mod is not None and (name == "taqs" or name.startswith("taqs."))}
    for disp in _kernels_called_from_python(modules, Dispatcher):
        try:  # numba's private cache attributes
            cache = disp._cache
            index = cache._cache_file._load_index()  # {} when the source changed
            codegen = disp.targetctx.codegen()
            for key in list(index):
                if key == cache._index_key(key[0], codegen):
                    disp.compile(key[0])  # found in the cache: loaded, not compiled
                    loaded += 1
        except Exception:  # noqa: BLE001 - no cache, another numba: the worker loads it
            continue
    return loaded


def warm_up() -> None:
    """Import the stages' libraries once, before workers fork (the per-log report draws its
    own SVG: matplotlib is only the fleet page's, in the batch client), and load their numba
    kernels from the on-disk cache (:func:`_load_cached_kernels`).

    SciPy's modules are imported without its docstring rewriting
    (:func:`fleet._imports.import_without_doc_notes`: about 0.3 s of CPU less per batch)."""
    from taqs.fleet._imports import import_without_doc_notes

    import_without_doc_notes((
        "taqs.flightlog", "taqs.flightlog._ulog", "taqs.estimation._api", "taqs.sysid",
        "taqs.replay", "taqs.pipeline", "taqs.report._build", "taqs.report._pipeline",
        # loaded lazily by sysid and replay, the estimate's parquet writer (and its pandas
        # conversion), the MCAP chunks' decompressor, the report's step responses and the
        # JSON-encoded logs' scanner (with its kernel): once, not per worker
        "scipy.signal", "pyarrow.parquet", "pyarrow.pandas_compat", "zstandard",
        "taqs.controller._loops", "taqs.flightlog._jsonfast"))
    _load_cached_kernels()
    from taqs.fleet._runner import blas_controller

    blas_controller()  # the BLAS libraries found once, here, for every worker


def default_stages(settings: BatchSettings | None = None) -> tuple[Stage, ...]:
    """The toolkit's per-log pipeline.

    import, read, EKF and the paper's figures are required (a failure ends the log:
    ``failed``); identification, replay and the per-log report are optional (a failure leaves
    the log ``partial`` with its EKF consistency and figures; the replay runs only on
    identified parameters; the report only when ``settings.report``).
    ``settings`` is read by the stages themselves (through ``ctx.settings``).
    """
    settings = settings or BatchSettings()
    stages = [
        Stage("import", stage_import, ("flight.mcap",), applies=_is_ulog, warm=warm_up),
        Stage("read", stage_read, ("findings.json",)),
        # versions 2/3: the single-flight pipeline's rules (state source, verdict, claims)
        Stage("ekf", stage_ekf, ("estimate.parquet",), version="2"),
        Stage("sysid", stage_sysid, ("PARAMS.json",), required=False, version="2"),
        Stage("replay", stage_replay, ("replay.json",), applies=_has_params, required=False,
              version="3"),  # 2: not applied to normalised (PX4) commands
        Stage("claims", stage_claims, ("claims.json",), version="2"),
        Stage("report", stage_report, ("summary.json", "report.html"), applies=_wants_report,
              required=False),
    ]
    return tuple(stages)

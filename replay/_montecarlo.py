"""Monte Carlo replays: the paper's figures predicted as intervals, not points.

One replay is one realisation: of the air (:class:`replay.DisturbanceProcess`), of
the flight computer's estimate error where the replay goes beyond the recording
(:class:`replay.FeedbackError`), and of the identified ``b_i`` (each drawn from
``N(value, std)`` of PARAMS.json: the parameter uncertainty propagated). A case (the flight as
flown, PD alone, PD + compensator, another flight's references) runs ``n`` realisations and
reports each claim's figure (the p95 of :mod:`replay.claims`) as

* the **median** over the realisations, and
* a **90 % prediction interval** for one more realisation (one flight): log-normal, ``exp(m +/-
  t_{0.95, n-1} s sqrt(1 + 1/n))`` with ``m``, ``s`` the mean and standard deviation of the
  log figures. A p95 is positive and skewed; with the few realisations a report can afford
  (5 to 20), empirical 5 % / 95 % quantiles would be the sample's extremes and too narrow.

The interval is judged against the paper's band: ``pass`` when it lies inside, ``fail`` when
it lies outside, ``straddles`` when the band edge is inside it (the prediction cannot decide).

``n`` defaults to what fits a compute budget (:class:`MonteCarloConfig`: seconds of flight
replayed, so the choice depends on the flight, not on the machine's load). The realisations
fly together, one batch (:func:`replay.replay_closed_loop_batch`: the controller stepped for
all at once), each with its own random generator seeded from ``seed``: the figures are those
of each realisation flown alone (``tests/test_replay_batch.py``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from taqs.replay._claims import ClaimResult, segment_figures
from taqs.replay._batch_loop import replay_closed_loop_batch
from taqs.replay._closed_loop import ClosedLoopResult, ReplayConfig, control_grid, replay_closed_loop
from taqs.replay._disturbance import Disturbance, DisturbanceProcess
from taqs.replay._feedback import FeedbackError
from taqs.replay._model import identified_model
from taqs.replay._trajectory import References, Trajectory
from taqs.errors import ConfigError

__all__ = [
    "ClaimInterval",
    "ControllerSpec",
    "McCaseSpec",
    "MonteCarloCase",
    "MonteCarloConfig",
    "auto_realisations",
    "claim_interval",
    "mc_window",
    "run_monte_carlo",
]


@dataclass(frozen=True)
class MonteCarloConfig:
    """Settings of the Monte Carlo replays.

    Attributes
    ----------
    n_realisations : int or None
        Realisations per case; None chooses them from ``flight_s_budget``
        (:func:`auto_realisations`).
    flight_s_budget : float
        Seconds of flight all the Monte Carlo replays of one flight may replay together (s).
        The closed-loop replay runs at about 250x real time on one idle core of this class of
        machine, so the default 1000 s is about 2 s of wall time on 2 cores: a 100 s flight
        gets 5 realisations per case (2 cases) and its report stays within the 10 s budget.
        The choice depends on the flight only (not on the machine's load): the same log gives
        the same report everywhere.
    min_realisations, max_realisations : int
        Bounds of the automatic choice.
    seed : int
        Seeds the realisations (same seed, same figures).
    workers : int or None
        Processes the realisations are shared among, each flying its share as one batch
        (:func:`replay.replay_closed_loop_batch`); None: 1. One batch of all the realisations
        costs about half the CPU of two forked batches (the Python cost of a step is paid
        once per batch: 3.2 s against 5.8 s CPU for the bundled 92 s flight's 10
        realisations, ``benchmarks/bench_replay.py``) for a wall time within about 15 % of
        theirs on an idle 2-core machine, and less on a loaded one; a fleet runs one log
        per core anyway.
    interval : float
        Coverage of the prediction interval (0.9).
    sample_b : bool
        Draw each b_i from its identified std.
    model_form_segments : int
        Segments of the flight on which the case that follows the recording (feedback
        ``"recorded"``) is compared with the recording to measure the model-form error
        (:func:`model_form_log_sd`); its variance widens every case's interval. 0: none.
    max_replay_s : float
        Seconds of flight each realisation replays at most (s): the realisations fly the
        armed span of the flight (:func:`mc_window`: from ``ARM_MARGIN_S`` before the first
        arming to ``ARM_MARGIN_S`` after the last disarming; the ground before and after has
        nothing to predict), and of a longer span only its first ``max_replay_s`` seconds (the
        cases then say so: their intervals are those of that span). The default 600 s keeps
        the Monte Carlo of an hour-long flight to that of a 10-minute one.
    """

    n_realisations: int | None = None
    flight_s_budget: float = 1000.0
    min_realisations: int = 5
    max_realisations: int = 20
    seed: int = 0
    workers: int | None = None
    interval: float = 0.90
    sample_b: bool = True
    model_form_segments: int = 4
    max_replay_s: float = 600.0

    def __post_init__(self) -> None:
        if self.n_realisations is not None and not (isinstance(self.n_realisations, int)
                                                    and self.n_realisations >= 2):
            raise ConfigError("MonteCarloConfig.n_realisations must be an integer >= 2, not "
                              f"{self.n_realisations!r}")
        if not (0.0 < self.interval < 1.0):
            raise ConfigError(f"MonteCarloConfig.interval must lie in (0, 1), not "
                              f"{self.interval!r}")
        if not (math.isfinite(self.flight_s_budget) and self.flight_s_budget > 0):
            raise ConfigError("MonteCarloConfig.flight_s_budget must be positive, not "
                              f"{self.flight_s_budget!r}")
        if not (isinstance(self.model_form_segments, int) and self.model_form_segments >= 0
                and self.model_form_segments != 1):
            raise ConfigError("MonteCarloConfig.model_form_segments must be 0 or an integer "
                              f">= 2, not {self.model_form_segments!r}")
        if not (math.isfinite(self.max_replay_s) and self.max_replay_s > 0):
            raise ConfigError("MonteCarloConfig.max_replay_s must be positive, not "
                              f"{self.max_replay_s!r}")
        if not 2 <= self.min_realisations <= self.max_realisations:
            raise ConfigError("MonteCarloConfig: need 2 <= min_realisations <= max_realisations")


@dataclass(frozen=True)
class ControllerSpec:
    """What a worker needs to build a fresh :class:`controller.RobustController`."""

    gains: Any
    vehicle: Any
    geometry: Any
    use_compensator: bool
    position_law: str = "simplified"
    attitude_rate_hz: float = 100.0

    def make(self) -> Any:
        from taqs.controller import RobustController

        return RobustController(self.gains, self.vehicle, self.geometry,
                                use_compensator=self.use_compensator,
                                position_law=self.position_law,
                                attitude_rate_hz=self.attitude_rate_hz)


@dataclass(frozen=True)
class McCaseSpec:
    """One Monte Carlo case.

    ``feedback`` is ``"recorded"`` (the replay follows the recording: the recorded estimate
    error), ``"realised"`` (a realisation of its fitted spectrum) or ``"none"``.
    ``b_scale`` multiplies the identified b_i before the draw (the robustness sweep).
    """

    name: str
    description: str
    controller: ControllerSpec
    claims_controller: str
    feedback: str = "realised"
    b_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class ClaimInterval:
    """One claim's figure over the realisations of a case.

    ``verdict`` is ``"pass"`` / ``"fail"`` / ``"straddles"`` (the interval against the band),
    or None when the claim is not judged (not applicable, or for the other controller);
    ``passed`` is the median's verdict (a point prediction).
    """

    claim_id: str
    band: float
    unit: str
    median: float
    lo: float
    hi: float
    n: int
    values: tuple[float, ...] = field(repr=False)
    judged: bool
    verdict: str | None
    passed: bool | None
    model_form_log_sd: float = 0.0

    def contains(self, x: float) -> bool:
        """Whether ``x`` lies inside the interval."""
        return bool(math.isfinite(x) and self.lo <= x <= self.hi)

    def as_dict(self) -> dict[str, Any]:
        return {"id": self.claim_id, "band": self.band, "unit": self.unit,
                "median": self.median, "lo": self.lo, "hi": self.hi, "n": self.n,
                "verdict": self.verdict, "passed": self.passed,
                "model_form_log_sd": self.model_form_log_sd,
                "values": [float(v) for v in self.values]}


@dataclass(frozen=True)
class MonteCarloCase:
    """The realisations of one case: per claim an interval, and what was drawn."""

    name: str
    description: str
    n: int
    n_ok: int
    intervals: dict[str, ClaimInterval]
    elapsed_s: float
    feedback: str
    b_sampled: bool
    messages: tuple[str, ...] = ()
    window_s: tuple[float, float] = (math.nan, math.nan)
    window_note: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "description": self.description, "n": self.n,
                "n_ok": self.n_ok, "elapsed_s": self.elapsed_s, "feedback": self.feedback,
                "b_sampled": self.b_sampled, "messages": list(self.messages),
                "window_s": list(self.window_s), "window_note": self.window_note,
                "claims": {k: v.as_dict() for k, v in self.intervals.items()}}


def claim_interval(values: Sequence[float], coverage: float = 0.90,
                   extra_log_sd: float = 0.0) -> tuple[float, float, float]:
    """(median, lo, hi) of positive figures: the log-normal prediction interval, its log
    variance ``s^2 (1 + 1/n) + extra_log_sd^2`` (``extra_log_sd``: the model-form error,
    :func:`model_form_log_sd`)."""
    from scipy.stats import t as student_t

    v = np.asarray([x for x in values if math.isfinite(x)], float)
    if v.size == 0:
        nan = float("nan")
        return nan, nan, nan
    med = float(np.median(v))
    if v.size == 1:
        return med, med, med
    lv = np.log(np.maximum(v, 1e-12))
    m, s = float(lv.mean()), float(lv.std(ddof=1))
    sd = math.sqrt(s * s * (1.0 + 1.0 / v.size) + max(extra_log_sd, 0.0) ** 2)
    k = float(student_t.ppf(0.5 + coverage / 2.0, v.size - 1)) * sd
    return med, float(math.exp(m - k)), float(math.exp(m + k))


def model_form_log_sd(recorded: Mapping[str, Sequence[float]],
                      replayed: Sequence[Mapping[str, Sequence[float]]]) -> dict[str, float]:
    """The model-form error of each claim's figure, as a standard deviation of its log.

    The replay that follows the recording (its estimate error, its references, realisations
    of the air and of b_i) is compared with the recording on held-out segments of the flight:
    on segment k the recording's figure ``r_k`` and the realisations' ``y_kj``. If the model
    were right, ``log r_k`` would be one more draw of ``log y_k.``; what the mismatch has
    beyond the realisations' own spread is the model's form error:

        sd^2 = max(mean_k (log r_k - mean_j log y_kj)^2 - mean_k var_j(log y_kj) (1 + 1/n), 0)

    (taken as common to the whole flight: not divided by the number of segments). A claim
    measured on fewer than 2 segments gets no model-form term.

    Parameters
    ----------
    recorded : mapping claim id -> per-segment figures of the recording (NaN: not measured)
    replayed : one such mapping per realisation
    """
    out: dict[str, float] = {}
    for cid, rec in recorded.items():
        r = np.asarray(rec, float)
        ys = np.array([np.asarray(y.get(cid, [np.nan] * r.size), float) for y in replayed])
        if ys.ndim != 2 or ys.shape[0] < 2 or ys.shape[1] != r.size:
            continue
        d2, v = [], []
        for k in range(r.size):
            y = ys[:, k]
            y = y[np.isfinite(y) & (y > 0)]
            if not (math.isfinite(r[k]) and r[k] > 0) or y.size < 2:
                continue
            ly = np.log(y)
            d2.append((math.log(r[k]) - float(ly.mean())) ** 2)
            v.append(float(ly.var(ddof=1)) * (1.0 + 1.0 / y.size))
        if len(d2) >= 2:
            out[cid] = math.sqrt(max(float(np.mean(d2)) - float(np.mean(v)), 0.0))
    return out


def segments_of(t0_s: float, t1_s: float, k: int) -> tuple[tuple[float, float], ...]:
    """``k`` equal segments of ``[t0_s, t1_s]`` (none for k < 2)."""
    if k < 2 or not t1_s > t0_s:
        return ()
    e = np.linspace(t0_s, t1_s + 1e-9, k + 1)
    return tuple((float(e[i]), float(e[i + 1])) for i in range(k))


#: seconds of the ground kept before the first arming and after the last disarming (s)
ARM_MARGIN_S = 3.0


def mc_window(recorded: Trajectory, refs: References, cfg: MonteCarloConfig
              ) -> tuple[float, float, str]:
    """(t_start_s, t_end_s, note) the realisations replay: the replay's window (/setpoint
    within the recording) cut to the armed span +/- :data:`ARM_MARGIN_S`, then to its first
    ``cfg.max_replay_s`` seconds; ``note`` is "" unless that last cut was made."""
    t_a = max(float(recorded.t_s[0]), float(refs.t_s[0]))
    t_b = min(float(recorded.t_s[-1]), float(refs.t_s[-1]) + 1.0)
    if t_b > t_a:
        grid = np.arange(t_a, t_b, 0.1)
        armed = refs.armed_on(grid)
        if armed.any():
            idx = np.flatnonzero(armed)
            t_a = max(t_a, float(grid[idx[0]]) - ARM_MARGIN_S)
            t_b = min(t_b, float(grid[idx[-1]]) + ARM_MARGIN_S)
    note = ""
    if t_b - t_a > cfg.max_replay_s:
        note = (f"the realisations replay the first {cfg.max_replay_s:g} s of the "
                f"{t_b - t_a:.0f} s armed flight (MonteCarloConfig.max_replay_s): their "
                "intervals are those of that span")
        t_b = t_a + cfg.max_replay_s
    return t_a, t_b, note


def auto_realisations(duration_s: float, n_cases: int, cfg: MonteCarloConfig) -> int:
    """Realisations per case that fit ``cfg.flight_s_budget`` for a flight of ``duration_s``."""
    if cfg.n_realisations is not None:
        return cfg.n_realisations
    if not (math.isfinite(duration_s) and duration_s > 0) or n_cases < 1:
        return cfg.min_realisations
    n = math.floor(cfg.flight_s_budget / (duration_s * n_cases))
    return int(min(max(n, cfg.min_realisations), cfg.max_realisations))


def default_workers(cfg: MonteCarloConfig) -> int:
    """Processes of the Monte Carlo: ``cfg.workers``, by default 1 (one batch, see
    :class:`MonteCarloConfig`), never more than the machine's cores."""
    if cfg.workers is None:
        return 1
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        n = os.cpu_count() or 1
    return max(1, min(int(cfg.workers), n))


@dataclass(frozen=True)
class _Context:
    recorded: Trajectory
    refs: References
    params: Mapping[str, Any] | None
    metadata: Mapping[str, Any]
    geometry: Any
    config: ReplayConfig
    feedback: FeedbackError | None
    process: DisturbanceProcess | None
    like: Disturbance | None
    b_std: tuple[float, float, float] | None
    b_value: tuple[float, float, float] | None
    segments: tuple[tuple[float, float], ...] = ()


#: the context of the running batch (read by forked workers; set only around a pool)
_CTX: _Context | None = None


def _b_draw(ctx: _Context, rng: np.random.Generator) -> tuple[float, float, float]:
    if ctx.b_std is None or ctx.b_value is None:
        return (1.0, 1.0, 1.0)
    out = []
    for v, s in zip(ctx.b_value, ctx.b_std):
        f = 1.0 + (rng.standard_normal() * s / v if (math.isfinite(s) and s > 0 and v > 0)
                   else 0.0)
        out.append(min(max(f, 0.5), 1.5))
    return (out[0], out[1], out[2])


_Outcome = tuple[list[ClaimResult], dict[str, list[float]] | None]


@dataclass(frozen=True)
class _Member:
    """One realisation ready to fly: its plant, controller, air and feedback error."""

    spec: McCaseSpec
    model: Any
    controller: Any
    disturbance: Disturbance | None
    feedback: np.ndarray | None     # (n, 12) on the control grid, or None


def _prepare(args: tuple[McCaseSpec, int]) -> _Member | str:
    """One realisation's draws, in the order they were always made from its own generator
    (b_i, then the air, then the estimate error): the same seed, the same realisation."""
    spec, seed = args
    ctx = _CTX
    assert ctx is not None
    rng = np.random.default_rng(seed)
    bs = _b_draw(ctx, rng)
    scale = (bs[0] * spec.b_scale[0], bs[1] * spec.b_scale[1], bs[2] * spec.b_scale[2])
    try:
        model = identified_model(ctx.params, ctx.metadata, geometry=ctx.geometry,
                                 b_scale=scale)
        dist = ctx.process.realise(ctx.like, rng) if (ctx.process is not None
                                                      and ctx.like is not None) else None
        fe = ctx.feedback
        mode = spec.feedback if fe is not None else "none"
        fb = None
        if fe is not None and mode in ("recorded", "realised"):
            t = control_grid(ctx.recorded, ctx.refs, ctx.config)
            fb = fe.recorded_on(t, rng) if mode == "recorded" else fe.realise(t, rng)
        return _Member(spec, model, spec.controller.make(), dist, fb)
    except ConfigError as exc:
        return str(exc)


def _outcome(spec: McCaseSpec, res: ClosedLoopResult | str) -> _Outcome | str:
    """A flown realisation's claims and, for the case that follows the recording, each
    claim's figure on the model-form segments (a message when it failed)."""
    if isinstance(res, str):
        return res
    if not res.success:
        return res.message
    ctx = _CTX
    assert ctx is not None
    segs = None
    if spec.feedback == "recorded" and ctx.segments:
        segs = segment_figures(res.trajectory, res.references, ctx.segments)
    return res.claims, segs


def _one(args: tuple[McCaseSpec, int]) -> _Outcome | str:
    """One realisation of one case flown alone (the reference the batch is tested against)."""
    m = _prepare(args)
    if isinstance(m, str):
        return m
    ctx = _CTX
    assert ctx is not None
    fb = m.feedback
    try:
        res = replay_closed_loop(ctx.recorded, ctx.refs, m.model, m.controller,
                                 config=ctx.config, controller_name=m.spec.claims_controller,
                                 label=m.spec.name, disturbance=m.disturbance,
                                 feedback_error=_given(fb))
    except ConfigError as exc:
        return str(exc)
    return _outcome(m.spec, res)


def _given(fb: np.ndarray | None) -> Callable[[np.ndarray], np.ndarray] | None:
    """The feedback error already drawn on the control grid, as the replay's callable."""
    if fb is None:
        return None
    return lambda t: fb


def _batch(tasks: Sequence[tuple[McCaseSpec, int]]) -> list[_Outcome | str]:
    """The realisations ``tasks`` flown together (:func:`replay_closed_loop_batch`): the
    figures of :func:`_one` for each, at the Python cost of one replay per step."""
    from taqs.controller import BatchController

    ctx = _CTX
    assert ctx is not None
    prepared = [_prepare(a) for a in tasks]
    out: list[_Outcome | str] = [p if isinstance(p, str) else "" for p in prepared]
    ms = [(i, p) for i, p in enumerate(prepared) if not isinstance(p, str)]
    if not ms:
        return out
    try:
        ctrl = BatchController([p.controller for _, p in ms])
        flown = replay_closed_loop_batch(
            ctx.recorded, ctx.refs, [p.model for _, p in ms], ctrl, config=ctx.config,
            controller_names=[p.spec.claims_controller for _, p in ms],
            labels=[p.spec.name for _, p in ms],
            disturbances=[p.disturbance for _, p in ms],
            feedback_errors=[_given(p.feedback) for _, p in ms])
    except ConfigError as exc:
        flown = [str(exc)] * len(ms)
    for (i, p), res in zip(ms, flown):
        out[i] = _outcome(p.spec, res)
    return out


def _b_of(params: Mapping[str, Any] | None) -> tuple[tuple[float, float, float] | None,
                                                        tuple[float, float, float] | None]:
    if not params:
        return None, None
    table = params.get("parameters", params)
    vals, stds = [], []
    for k in ("b_phi", "b_theta", "b_psi"):
        e = table.get(k) if isinstance(table, Mapping) else None
        if not isinstance(e, Mapping):
            return None, None
        try:
            v, s = float(e.get("value", "nan")), float(e.get("std", "nan"))
        except (TypeError, ValueError):
            return None, None
        if not (math.isfinite(v) and math.isfinite(s) and v > 0 and s >= 0):
            return None, None
        vals.append(v)
        stds.append(s)
    return (vals[0], vals[1], vals[2]), (stds[0], stds[1], stds[2])


def run_monte_carlo(cases: Sequence[McCaseSpec], recorded: Trajectory, refs: References,
                    params: Mapping[str, Any] | None, metadata: Mapping[str, Any], *,
                    geometry: Any = None, config: ReplayConfig | None = None,
                    feedback: FeedbackError | None = None,
                    process: DisturbanceProcess | None = None,
                    like: Disturbance | None = None,
                    mc: MonteCarloConfig | None = None) -> list[MonteCarloCase]:
    """Run every case's realisations and summarise each claim as an interval.

    Parameters
    ----------
    cases : sequence of McCaseSpec
    recorded, refs : Trajectory, References
        The flight replayed (start state, references, arming).
    params, metadata : mapping
        PARAMS.json content (``b_i`` ``std`` drawn when ``mc.sample_b``) and the log metadata.
    feedback : FeedbackError, optional
        The flight computer's estimate error (None: perfect feedback).
    process, like : DisturbanceProcess, Disturbance, optional
        The air: realisations of ``process`` on ``like``'s time base and airborne mask.
    mc : MonteCarloConfig
        ``n`` per case (default from the replayed span of ``refs``, :func:`auto_realisations`).
    """
    global _CTX
    mc = mc or MonteCarloConfig()
    config = config or ReplayConfig()
    b_value, b_std = _b_of(params) if mc.sample_b else (None, None)
    workers = default_workers(mc)
    # n from the flight's replay window (the same log, the same n); the realisations fly
    # only its armed part, at most mc.max_replay_s (mc_window)
    t_full = (min(float(recorded.t_s[-1]), float(refs.t_s[-1]) + 1.0)
              - max(float(recorded.t_s[0]), float(refs.t_s[0])))
    n = auto_realisations(min(t_full, mc.max_replay_s), len(cases), mc)
    t_a, t_b, note = mc_window(recorded, refs, mc)
    config = dataclasses.replace(
        config, t_start_s=t_a if config.t_start_s is None else max(config.t_start_s, t_a),
        t_end_s=t_b if config.t_end_s is None else min(config.t_end_s, t_b))
    follows = any(c.feedback == "recorded" for c in cases)
    segments = segments_of(t_a, t_b, mc.model_form_segments) if follows else ()
    ctx = _Context(recorded, refs, params, metadata, geometry, config, feedback, process,
                   like, b_std, b_value, segments)
    seeds = np.random.SeedSequence(mc.seed).generate_state(len(cases) * n)
    tasks = [(c, int(seeds[i * n + j])) for i, c in enumerate(cases) for j in range(n)]
    t0 = time.perf_counter()
    _CTX = ctx
    try:
        results = _map(tasks, workers)
    finally:
        _CTX = None
    wall = time.perf_counter() - t0
    per_case = [results[i * n:(i + 1) * n] for i in range(len(cases))]
    mf: dict[str, float] = {}
    if segments:
        seg_rep = [g[1] for c, got in zip(cases, per_case) if c.feedback == "recorded"
                   for g in got if not isinstance(g, str) and g[1] is not None]
        mf = model_form_log_sd(segment_figures(recorded, refs, segments), seg_rep)
    return [dataclasses.replace(
        _summarise(c, got, n, mc, mf, wall * n / max(len(tasks), 1), b_std is not None),
        window_s=(t_a, t_b), window_note=note) for c, got in zip(cases, per_case)]


def _summarise(case: McCaseSpec, got: Sequence[_Outcome | str], n: int, mc: MonteCarloConfig,
               model_form: Mapping[str, float], elapsed_s: float, b_sampled: bool
               ) -> MonteCarloCase:
    """One case's realisations as an interval per claim (widened by ``model_form``)."""
    ok = [g[0] for g in got if not isinstance(g, str)]
    msgs = tuple(sorted({g for g in got if isinstance(g, str)}))
    intervals: dict[str, ClaimInterval] = {}
    for j, cr in enumerate(ok[0] if ok else ()):
        cid = cr.claim.id
        vals = [r[j].measured for r in ok if r[j].applicable]
        extra = float(model_form.get(cid, 0.0))
        med, lo, hi = claim_interval(vals, mc.interval, extra)
        judged = cr.applicable and cr.passed is not None
        band = cr.claim.band
        verdict: str | None = None
        passed: bool | None = None
        if judged and math.isfinite(med):
            verdict = "pass" if hi <= band else ("fail" if lo > band else "straddles")
            passed = bool(med <= band)
        intervals[cid] = ClaimInterval(cid, band, cr.claim.unit, med, lo, hi, len(vals),
                                       tuple(vals), judged, verdict, passed, extra)
    return MonteCarloCase(case.name, case.description, n, len(ok), intervals, elapsed_s,
                          case.feedback, b_sampled, msgs)


def _map(tasks: list[tuple[McCaseSpec, int]], workers: int) -> list[Any]:
    """Every task's outcome: the tasks split into ``workers`` contiguous batches, each flown
    together (:func:`_batch`), in forked processes when ``workers`` > 1 (the compiled plant is
    loaded before the fork: a worker compiles nothing)."""
    k = max(1, min(workers, len(tasks)))
    chunks = [list(c) for c in np.array_split(np.arange(len(tasks)), k)]
    parts = [[tasks[i] for i in c] for c in chunks if len(c)]
    if len(parts) <= 1:
        return _batch(tasks)
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    try:
        ctx = mp.get_context("fork")
    except ValueError:           # no fork on this platform: run in process
        return _batch(tasks)
    _load_plant()
    with ProcessPoolExecutor(max_workers=len(parts), mp_context=ctx) as ex:
        return [o for got in ex.map(_batch, parts) for o in got]


def _load_plant() -> None:
    """Load (or compile, once) the compiled plant in this process before forking: the
    workers inherit it instead of each loading it (zero steps on a dummy state)."""
    from taqs.sim import compiled_advance

    x = np.zeros((1, 17))
    x[0, 6] = 1.0
    model = identified_model(None, {})
    compiled_advance(x, model.packed.reshape(1, -1).copy(), np.zeros((1, 4)), np.zeros((1, 3)),
                     np.zeros((1, 2, 4)), np.full(1, 2, dtype=np.int64),
                     np.zeros(0, dtype=np.int64), 0, 0, 1e-3)


def with_cases(base: McCaseSpec, **changes: Any) -> McCaseSpec:
    """``base`` with ``changes`` (a convenience for sweeps)."""
    return dataclasses.replace(base, **changes)

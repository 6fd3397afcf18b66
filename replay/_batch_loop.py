"""Closed-loop replays of one flight flown together: many members, one Python loop.

The members share the recording, the references and the replay window (a Monte Carlo's
realisations); each has its own plant (model, air) and its own feedback error and controller
(:class:`controller.BatchController` steps them together). Per step the controller runs once
for the batch and so does the compiled plant (``sim.compiled_advance``: one call advances
every member, each with the operations of a flight flown alone; the same kernel and argument
types as :func:`replay.replay_closed_loop`, a batch of one: no new compile). Each
member's :class:`ClosedLoopResult` is the one :func:`replay.replay_closed_loop` gives for it
(``tests/test_replay_batch.py``: the same trajectories and claims, to rounding).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from taqs.replay._batch_kernel import estimates, move_arms
from taqs.replay._closed_loop import (
    ClosedLoopResult, ReplayConfig, _air, _result, _Run, _window, initial_plant_state,
)
from taqs.replay._model import IdentifiedModel
from taqs.replay._trajectory import References, Trajectory
from taqs.sim import PARAM_INDEX as P
from taqs.sim import S_POS, S_THRUST
from taqs.errors import ConfigError

if TYPE_CHECKING:
    from taqs.replay._disturbance import Disturbance

__all__ = ["replay_closed_loop_batch"]

_IX = slice(P["r1x"], P["r1x"] + 12, 3)     # the rotor arms' x and y in the packed vector
_IY = slice(P["r1y"], P["r1y"] + 12, 3)
_CANT = P["yaw_cant"]
_NO_FB = np.zeros((1, 1, 12))               # the feedback error's place when there is none


@dataclass(frozen=True)
class _Flown:
    """What the members flew, (B, n, ...): the fields of ``_Run`` stacked."""

    xs: np.ndarray
    eul: np.ndarray
    thrust: np.ndarray
    u: np.ndarray
    att_sp: np.ndarray
    armed: np.ndarray


@dataclass
class _Members:
    """The batch's per-member inputs and what they flew (leading axis: member)."""

    x: np.ndarray          # (B, 17) plant states now
    p: np.ndarray          # (B, N_PARAMS) packed parameters (the torque moves the arms)
    rings: np.ndarray           # (B, n_max, 4) delay lines; member i uses n_ring[i] rows
    n_ring: np.ndarray          # (B,) int64
    wind: np.ndarray | None     # (n, B, 3) m/s W (step by member), or None
    tau: np.ndarray | None      # (B, n, 3) N m B, or None
    has_tau: np.ndarray         # (B,) bool
    fb: np.ndarray | None       # (B, n, 12), or None
    flown: _Flown
    runs: list[_Run]            # per member, views of ``flown``
    failed: dict[int, str]


def replay_closed_loop_batch(recorded: Trajectory, refs: References,
                             models: Sequence[IdentifiedModel], controller: Any, *,
                             config: ReplayConfig | None = None,
                             controller_names: Sequence[str] | None = None,
                             labels: Sequence[str] | None = None,
                             disturbances: Sequence[Disturbance | None] | None = None,
                             feedback_errors: Sequence[Callable[[np.ndarray], np.ndarray]
                                                       | None] | None = None,
                             ) -> list[ClosedLoopResult | str]:
    """:func:`replay.replay_closed_loop` of each member, flown together.

    Parameters
    ----------
    recorded, refs, config
        As for :func:`replay.replay_closed_loop` (common to the members).
    models : sequence of IdentifiedModel
        One plant per member.
    controller : controller.BatchController
        Its members in the order of ``models`` (it is reset here).
    controller_names, labels, disturbances, feedback_errors : sequences, one per member
        As the single replay's ``controller_name``, ``label``, ``disturbance`` and
        ``feedback_error`` (each ``feedback_error`` is called once, with the control grid).

    Returns
    -------
    list
        Per member its ClosedLoopResult, or the message of the ConfigError its single replay
        would have raised (a non-finite state reaching the controller).
    """
    config = config or ReplayConfig()
    b = len(models)
    if getattr(controller, "n_members", None) != b:
        raise ConfigError(f"replay batch: {b} models for a controller of "
                          f"{getattr(controller, 'n_members', '?')} members")
    t = _window(recorded, refs, config)
    names = list(controller_names) if controller_names is not None else [
        "robust" if m.use_compensator else "pd" for m in controller.members]
    wall0 = time.perf_counter()
    armed_rec = refs.armed_on(t)
    mem = _members(recorded, t, bool(armed_rec[0]), models, config, disturbances,
                   feedback_errors)
    rec_pos = np.column_stack([np.interp(t, recorded.t_s, recorded.position_m_W[:, j])
                               for j in range(3)])
    _fly_batch(t, refs, armed_rec, controller, config, mem, rec_pos)
    elapsed = (time.perf_counter() - wall0) / max(b, 1)
    out: list[ClosedLoopResult | str] = []
    for i in range(b):
        if i in mem.failed:
            out.append(mem.failed[i])
            continue
        out.append(_result(recorded, refs, t, mem.runs[i], names[i],
                           labels[i] if labels is not None else "", elapsed))
    return out


def _members(recorded: Trajectory, t: np.ndarray, armed0: bool,
             models: Sequence[IdentifiedModel], config: ReplayConfig,
             disturbances: Sequence[Disturbance | None] | None,
             feedback_errors: Sequence[Callable[[np.ndarray], np.ndarray] | None] | None
             ) -> _Members:
    """Start states, parameters, delay lines, air and feedback errors of the members."""
    n, b = t.size, len(models)
    i0 = min(int(np.searchsorted(recorded.t_s, t[0])), recorded.t_s.size - 1)
    dt_plant = 1.0 / config.plant_rate_hz
    xs, rings, fbs = [], [], []
    wind = np.zeros((n, b, 3)) if disturbances is not None else None
    tau = np.zeros((b, n, 3)) if disturbances is not None else None
    has_tau = np.zeros(b, dtype=bool)
    has_wind = False
    for i, model in enumerate(models):
        thrust0 = (recorded.thrust_n[i0] if recorded.thrust_n is not None
                   and np.all(np.isfinite(recorded.thrust_n[i0])) else
                   np.full(4, model.vehicle.hover_thrust_n / 4 if armed0 else 0.0))
        x0 = initial_plant_state(recorded, i0, thrust0)
        xs.append(x0)
        rings.append(np.tile(x0[S_THRUST], (round(model.delay_s / dt_plant) + 1, 1)))
        fe = feedback_errors[i] if feedback_errors is not None else None
        if fe is not None:
            f = np.nan_to_num(np.asarray(fe(t), float), nan=0.0)
            if f.shape != (n, 12):
                raise ConfigError(f"replay: feedback_error gave shape {f.shape}, expected "
                                  f"({n}, 12)")
            fbs.append(f)
        elif feedback_errors is not None:
            fbs.append(np.zeros((n, 12)))
        air = _air(disturbances[i] if disturbances is not None else None, model, t)
        if air.tau_n_m is not None and tau is not None:
            tau[i], has_tau[i] = air.tau_n_m, True
        if air.wind_m_s is not None and wind is not None:
            wind[:, i], has_wind = air.wind_m_s, True
    fb = (np.stack(fbs) if feedback_errors is not None
          and any(f is not None for f in feedback_errors) else None)
    flown = _Flown(np.empty((b, n, 17)), np.empty((b, n, 3)), np.zeros((b, n, 4)),
                   np.zeros((b, n, 4)), np.zeros((b, n, 3)), np.zeros((b, n), dtype=bool))
    runs = [_Run(flown.xs[i], flown.eul[i], flown.thrust[i], flown.u[i], flown.att_sp[i],
                 flown.armed[i], n) for i in range(b)]
    n_ring = np.array([r.shape[0] for r in rings], dtype=np.int64)
    ring_all = np.zeros((b, int(n_ring.max()), 4))
    for i, r in enumerate(rings):
        ring_all[i, :r.shape[0]] = r
    return _Members(np.array(xs), np.array([m.packed for m in models], float), ring_all,
                    n_ring, wind if has_wind else None, tau if has_tau.any() else None, has_tau, fb,
                    flown, runs, {})


def _estimates(mem: _Members, rows: np.ndarray, k: int) -> np.ndarray:
    """What the controller sees at step ``k`` as (12, A) rows (position, velocity, Euler
    angles, body rates plus the feedback error) of the members ``rows`` (A,), their state and
    Euler angles recorded as flown (:func:`replay._batch_kernel.estimates`: the arithmetic of
    ``rotation.euler_zyx_from_unit_quaternion``, member by member)."""
    est = np.empty((12, rows.shape[0]))
    fl = mem.flown
    estimates(mem.x, rows, _NO_FB if mem.fb is None else mem.fb, mem.fb is not None, k,
              fl.xs, fl.eul, est)
    return est


def _move_arms(mem: _Members, rows: np.ndarray, k: int, base: np.ndarray) -> None:
    """The injected torque of step ``k`` as moved rotor arms (as the single replay does) for
    the members ``rows``; ``base`` (B, 9) the unmoved arms' x, y and the cant."""
    if mem.tau is None:
        return
    move_arms(mem.p, mem.tau, mem.has_tau, mem.x, rows, k, base, P["r1x"], P["r1y"], _CANT)


def _record(mem: _Members, act: np.ndarray | None, k: int, out: Any) -> None:
    """Step ``k``'s commands of the active members (None: all) into what they flew (the
    states: :func:`_estimates`)."""
    fl = mem.flown
    rows = slice(None) if act is None else act
    fl.thrust[rows, k] = out.thrust_n
    fl.u[rows, k] = out.u_n
    fl.att_sp[rows, k] = out.attitude_setpoint_rad
    fl.armed[rows, k] = out.armed


def _fly_batch(t: np.ndarray, refs: References, armed_rec: np.ndarray, ctrl: Any,
               config: ReplayConfig, mem: _Members, rec_pos: np.ndarray) -> None:
    """Step the batch controller and every member's plant over the grid ``t``."""
    from taqs.controller import Setpoint
    from taqs.sim import compiled_advance as advance

    n_sub = round(config.plant_rate_hz / config.control_rate_hz)
    dt_plant = 1.0 / config.plant_rate_hz
    sp = refs.setpoint_on(t)
    sp_cols = [np.nan_to_num(sp[c], nan=0.0) for c in ("position", "velocity", "acceleration")]
    sp_yaw = np.nan_to_num(np.column_stack([sp["yaw"], sp["yaw_rate"], sp["yaw_acc"]]), nan=0.0)
    sp_index = np.searchsorted(refs.t_s, t, side="right") - 1
    base = np.ascontiguousarray(np.column_stack([mem.p[:, _IX], mem.p[:, _IY], mem.p[:, _CANT]]))
    still = np.zeros((mem.x.shape[0], 3))
    act: np.ndarray | None = None           # the active members (None: all)
    every = np.arange(mem.x.shape[0], dtype=np.int64)
    ctrl.reset(float(t[0]), armed=False)
    was_armed, setp, last_index = False, None, -2
    for k in range(t.size):
        if armed_rec[k] and not was_armed:
            ctrl.reset(float(t[k]), armed=True)
            was_armed = True
        if sp_index[k] != last_index:
            last_index = sp_index[k]
            setp = Setpoint(sp_cols[0][k], sp_cols[1][k], sp_cols[2][k], sp_yaw[k, 0],
                            sp_yaw[k, 1], sp_yaw[k, 2])
        out, act = _control(ctrl, t[k], mem, act, every, k, setp)
        if out is None:       # no member left
            break
        _move_arms(mem, every if act is None else act, k, base)
        _record(mem, act, k, out)
        advance(mem.x, mem.p, np.ascontiguousarray(out.thrust_n),
                mem.wind[k] if mem.wind is not None else still, mem.rings, mem.n_ring,
                every if act is None else act, k * n_sub, n_sub, dt_plant)
        if k % 10 == 9:
            act = _diverged(mem, act, k, t, rec_pos, config, ctrl)
            if act is not None and act.size == 0:
                break


def _control(ctrl: Any, t_k: float, mem: _Members, act: np.ndarray | None,
             every: np.ndarray, k: int, setp: Any) -> tuple[Any, np.ndarray | None]:
    """The batch controller's step for the active members (None: all); members whose state
    is not finite fail (the single replay's ConfigError) and leave the batch. Returns
    (output, active members); output None when none is left (``every``: all members)."""
    while act is None or act.size:
        est = _estimates(mem, every if act is None else act, k)
        try:
            return ctrl.step_columns(float(t_k), est, setp), act
        except ConfigError as exc:
            bad = getattr(exc, "members", None)     # BatchController: whose state it was
            if bad is None:
                raise
            idx = np.arange(mem.x.shape[0]) if act is None else act
            for j in bad:
                mem.failed[int(idx[j])] = str(exc)
            keep = [j for j in range(idx.size) if j not in bad]
            ctrl.select(keep)
            act = idx[keep]
    return None, act


def _diverged(mem: _Members, act: np.ndarray | None, k: int, t: np.ndarray,
              rec_pos: np.ndarray, config: ReplayConfig, ctrl: Any) -> np.ndarray | None:
    """Every 0.1 s: members that lost the vehicle (or whose numbers went bad) stop there."""
    xa = mem.x if act is None else mem.x[act]
    d = xa[:, S_POS] - rec_pos[k]
    with np.errstate(over="ignore", invalid="ignore"):
        bad = ~((d * d).sum(axis=1) <= config.divergence_m ** 2) | ~np.isfinite(xa.sum(axis=1))
    if not bad.any():
        return act
    idx = np.arange(mem.x.shape[0]) if act is None else act
    for i in idx[bad].tolist():
        run = mem.runs[i]
        run.success = False
        run.message = (f"replay diverged at t = {t[k]:.2f} s (more than "
                       f"{config.divergence_m:g} m from the recording, or not finite)")
        run.last = k + 1
    keep = np.flatnonzero(~bad)
    ctrl.select(keep.tolist())
    return idx[keep]

"""Closed-loop replay: the paper's controller flies the identified model on the recorded references.

From the recorded initial state (the EKF estimate at the start), the controller
(:class:`controller.RobustController`) runs at the attitude-loop rate on the replayed plant's
state, plus -- when given -- the flight computer's estimate error (``feedback_error``,
:mod:`replay.feedback`): without it the feedback is perfect and a compensated hover is predicted
far too good. The recorded ``/setpoint`` is held between its samples. It arms
when the recording armed (``/control`` ``armed``), and its own landing cut-off stops it as on
the vehicle. The plant is the simulator's compiled 6-DOF plant (``sim.plant``) configured from
the identification (:mod:`replay.model`), at 1 kHz RK4; the air is the injected disturbance
(:mod:`replay.disturbance`, torque and force) or still. The replayed trajectory is
compared with the recorded one channel by channel (:mod:`replay.metrics`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from taqs.replay._batch_kernel import estimates, move_arms
from taqs.replay._claims import ClaimResult, evaluate_claims
from taqs.replay._metrics import Comparison, compare_trajectories
from taqs.replay._model import IdentifiedModel
from taqs.replay._trajectory import STATE_COLUMNS, References, Trajectory
from taqs.sim import S_POS, S_QUAT, S_RATE, S_THRUST, S_VEL
from taqs.sim import PARAM_INDEX as P
from taqs.errors import ConfigError
from taqs.progress import ProgressCallback
from taqs.rotation import euler_zyx_from_unit_quaternion

if TYPE_CHECKING:
    from taqs.replay._disturbance import Disturbance

__all__ = [
    "ClosedLoopResult",
    "ReplayConfig",
    "control_grid",
    "euler_from_quat",
    "initial_plant_state",
    "replay_closed_loop",
]

_UNITS = ("m", "m", "m", "m/s", "m/s", "m/s", "rad", "rad", "rad", "rad/s", "rad/s", "rad/s")
_ANGLES = ("phi_rad", "theta_rad", "psi_rad")


@dataclass(frozen=True)
class ReplayConfig:
    """Settings of a replay.

    Attributes
    ----------
    control_rate_hz : float
        Attitude-loop rate the controller is stepped at, Hz (100 in the paper).
    plant_rate_hz : float
        RK4 rate of the plant, Hz; must be a multiple of ``control_rate_hz``.
    t_start_s, t_end_s : float or None
        Replay window (s); default the span of /setpoint within the recorded trajectory.
    divergence_m : float
        Stop (``success=False``) when the replayed position leaves the recorded one by this
        much, m: a model or a controller that loses the vehicle.
    """

    control_rate_hz: float = 100.0
    plant_rate_hz: float = 1000.0
    t_start_s: float | None = None
    t_end_s: float | None = None
    divergence_m: float = 20.0

    def __post_init__(self) -> None:
        for name in ("control_rate_hz", "plant_rate_hz", "divergence_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"ReplayConfig.{name} must be positive, not {v!r}")
        ratio = self.plant_rate_hz / self.control_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError("ReplayConfig.plant_rate_hz must be a whole multiple of "
                              "control_rate_hz")


@dataclass(frozen=True)
class ClosedLoopResult:
    """A closed-loop replay.

    Attributes
    ----------
    trajectory : Trajectory
        The replayed state at each controller step (``thrust_n``: the actual rotor thrusts,
        the plant's motor states, without ground effect).
    thrust_cmd_n : ndarray, shape (n, 4)
        Commanded rotor thrusts, N.
    u_n : ndarray, shape (n, 4)
        Applied u1..u4, N.
    attitude_setpoint_rad : ndarray, shape (n, 3)
        The replayed position loop's attitude setpoint, rad.
    armed : ndarray of bool, shape (n,)
    comparison : Comparison
        Replayed minus recorded, per state channel (recorded time base).
    claims : list of ClaimResult
        The paper's figures measured on the replay.
    elapsed_s : float
        Wall-clock time of the simulation, s.
    realtime_factor : float
        Simulated seconds per wall-clock second.
    success : bool
    message : str
    references : References
        The recorded /setpoint with the replay's own attitude setpoint and arming.
    label : str
        What was replayed ("PD + compensator", ...).
    """

    trajectory: Trajectory
    thrust_cmd_n: np.ndarray = field(repr=False)
    u_n: np.ndarray = field(repr=False)
    attitude_setpoint_rad: np.ndarray = field(repr=False)
    armed: np.ndarray = field(repr=False)
    comparison: Comparison
    claims: list[ClaimResult]
    elapsed_s: float
    realtime_factor: float
    success: bool
    message: str
    references: References = field(repr=False)
    label: str = ""


#: ZYX Euler angles (phi, theta, psi) of a unit quaternion q_WB = (w, x, y, z)
euler_from_quat = euler_zyx_from_unit_quaternion


def initial_plant_state(traj: Trajectory, i: int, thrust_n: np.ndarray) -> np.ndarray:
    """The 17-state of the plant at sample ``i`` of ``traj`` with motor thrusts ``thrust_n``."""
    from taqs.rotation import quaternion_from_euler_zyx

    x = np.zeros(17)
    x[S_POS] = traj.position_m_W[i]
    x[S_VEL] = traj.velocity_m_s_W[i]
    phi, theta, psi = traj.euler_rad[i]
    x[S_QUAT] = quaternion_from_euler_zyx([float(phi), float(theta), float(psi)])
    x[S_RATE] = traj.body_rates_rad_s[i]
    x[S_THRUST] = np.clip(np.nan_to_num(thrust_n, nan=0.0), 0.0, None)
    return x


def replay_closed_loop(recorded: Trajectory, refs: References, model: IdentifiedModel,
                       controller: object, *, config: ReplayConfig | None = None,
                       controller_name: str | None = None, label: str = "",
                       disturbance: Disturbance | None = None,
                       feedback_error: Callable[[np.ndarray], np.ndarray] | None = None,
                       progress: ProgressCallback | None = None) -> ClosedLoopResult:
    """Fly ``controller`` on ``model`` along the recorded references.

    Parameters
    ----------
    recorded : Trajectory
        The recorded trajectory (the EKF estimate): the initial state and the comparison.
    refs : References
        The recording's references (``/setpoint``) and arming (``/control``).
    model : IdentifiedModel
        The plant (:func:`replay.identified_model`).
    controller : controller.RobustController
        A fresh controller (it is reset here).
    config : ReplayConfig
    controller_name : {"pd", "robust"}, optional
        Which of the paper's claims apply (default: from ``controller.use_compensator``).
    label : str
        Name of this replay in reports.
    disturbance : Disturbance, optional
        An angular-acceleration disturbance to inject (the recorded equivalent disturbance,
        :func:`replay.equivalent_disturbance`): applied as the torque ``J d(t)`` of a
        centre-of-mass offset and motor cant that follow it at the rotors' thrust; its
        force part (``accel_m_s2_W``, when set) as the wind whose drag gives that force.
    feedback_error : callable, optional
        ``feedback_error(t_s) -> (n, 12)``: what the controller sees beyond the state (the
        flight computer's estimate error, :mod:`replay.feedback`), added to the plant's state
        (position W, velocity W, ZYX Euler, body rates B) before each controller step.
    progress : callable, optional
        ``progress(done_steps, total_steps)``.

    Returns
    -------
    ClosedLoopResult
    """
    config = config or ReplayConfig()
    t = _window(recorded, refs, config)
    n = t.size
    i0 = min(int(np.searchsorted(recorded.t_s, t[0])), recorded.t_s.size - 1)
    armed_rec = refs.armed_on(t)
    thrust0 = (recorded.thrust_n[i0] if recorded.thrust_n is not None
               and np.all(np.isfinite(recorded.thrust_n[i0])) else
               np.full(4, model.vehicle.hover_thrust_n / 4 if armed_rec[0] else 0.0))
    x0 = initial_plant_state(recorded, i0, thrust0)
    fb = None
    if feedback_error is not None:
        fb = np.nan_to_num(np.asarray(feedback_error(t), float), nan=0.0)
        if fb.shape != (n, 12):
            raise ConfigError(f"replay: feedback_error gave shape {fb.shape}, expected ({n}, 12)")
    # the recording's position at each step, for the divergence check
    rec_pos = np.column_stack([np.interp(t, recorded.t_s, recorded.position_m_W[:, j])
                               for j in range(3)])
    wall0 = time.perf_counter()
    run = _fly(t, x0, refs, armed_rec, model, controller, config,
               _air(disturbance, model, t), fb, rec_pos, progress)
    elapsed = time.perf_counter() - wall0
    if progress is not None:
        progress(n, n)
    if controller_name is None:
        controller_name = "robust" if getattr(controller, "use_compensator", True) else "pd"
    return _result(recorded, refs, t, run, controller_name, label, elapsed)


@dataclass
class _Run:
    """What the loop flew: plant states, commands, setpoints, up to ``last`` steps."""

    xs: np.ndarray
    eul: np.ndarray
    thrust: np.ndarray
    u: np.ndarray
    att_sp: np.ndarray
    armed: np.ndarray
    last: int
    success: bool = True
    message: str = "replayed the whole window"


@dataclass(frozen=True)
class _Air:
    """The injected disturbance on the control grid: the torque (moved rotor arms) and the
    wind whose drag makes the force part."""

    tau_n_m: np.ndarray | None      # (n, 3) N m, B
    wind_m_s: np.ndarray | None     # (n, 3) m/s, W


def _window(recorded: Trajectory, refs: References, config: ReplayConfig) -> np.ndarray:
    """The control grid of the replay (s): /setpoint's span inside the recording."""
    if recorded.t_s.size < 2:
        raise ConfigError("replay: the recorded trajectory has fewer than 2 samples")
    if refs.t_s.size == 0:
        raise ConfigError("replay: /setpoint is empty")
    dt = 1.0 / config.control_rate_hz
    t0 = max(float(recorded.t_s[0]), float(refs.t_s[0]))
    t1 = min(float(recorded.t_s[-1]), float(refs.t_s[-1]) + 1.0)
    if config.t_start_s is not None:
        t0 = max(t0, config.t_start_s)
    if config.t_end_s is not None:
        t1 = min(t1, config.t_end_s)
    if t1 <= t0 + dt:
        raise ConfigError(f"replay: empty window [{t0:.3f}, {t1:.3f}] s")
    return t0 + dt * np.arange(math.floor((t1 - t0) / dt) + 1)


def control_grid(recorded: Trajectory, refs: References, config: ReplayConfig) -> np.ndarray:
    """The times (s) :func:`replay_closed_loop` steps the controller at."""
    return _window(recorded, refs, config)


def _air(disturbance: Disturbance | None, model: IdentifiedModel, t: np.ndarray) -> _Air:
    if disturbance is None:
        return _Air(None, None)
    tau_d = disturbance.on(t) @ model.vehicle.inertia_kg_m2.T
    wind = None
    if disturbance.accel_m_s2_W is not None:
        # a force disturbance as the wind whose drag makes it (level flight: B ~ W up to yaw,
        # and the drag is the same about x and y)
        v = model.vehicle
        drag = np.array([v.drag_xy_n_s_m, v.drag_xy_n_s_m, v.drag_z_n_s_m])
        if np.all(drag > 0):
            wind = disturbance.force_on(t) * v.mass_kg / drag
    return _Air(tau_d, wind)


def _state_estimate(est: np.ndarray) -> object:
    """The :class:`controller.StateEstimate` of the (12, 1) rows of what the controller sees
    (for a controller without :meth:`controller.RobustController.step_values`)."""
    from taqs.controller import StateEstimate

    e = est[:, 0].copy()          # its own numbers: ``est`` is the next step's buffer
    return StateEstimate(e[0:3], e[3:6], e[6:9], e[9:12])


_NO_FB = np.zeros((1, 1, 12))      # the feedback error's place when there is none


def _fly(t: np.ndarray, x: np.ndarray, refs: References, armed_rec: np.ndarray,
         model: IdentifiedModel, ctrl: object, config: ReplayConfig, air: _Air,
         fb: np.ndarray | None, rec_pos: np.ndarray,
         progress: ProgressCallback | None) -> _Run:
    """Step the controller and the plant over the grid ``t`` from the plant state ``x``.

    A batch of one for the compiled pieces: the plant (``sim.compiled_advance``), what the
    controller sees with the flown state recorded and the injected torque's moved rotor arms
    (:mod:`replay._batch_kernel`), the same kernels as :func:`replay_closed_loop_batch`."""
    from taqs.controller import Setpoint
    from taqs.sim import compiled_advance as advance, plant_batch_of_one

    n = t.size
    n_sub = round(config.plant_rate_hz / config.control_rate_hz)
    dt_plant = 1.0 / config.plant_rate_hz
    p = model.packed.copy()           # the disturbance moves the rotor arms: a private copy
    # the plant kernel steps a batch, here of one: x (a view of its row) advances in place
    xb, pb, ring, n_ring, row = plant_batch_of_one(x, p, round(model.delay_s / dt_plant) + 1)
    x = xb[0]
    wind = np.zeros((1, 3))
    winds = (np.ascontiguousarray(air.wind_m_s[:, None, :]) if air.wind_m_s is not None
             else None)               # (n, 1, 3)
    sp_pos, sp_vel, sp_acc, sp_yaw = _setpoints(refs, t)
    xs, eul, est = np.empty((1, n, 17)), np.empty((1, n, 3)), np.empty((12, 1))
    run = _Run(xs[0], eul[0], np.zeros((n, 4)), np.zeros((n, 4)), np.zeros((n, 3)),
               np.zeros(n, dtype=bool), n)
    ctrl.reset(float(t[0]), None, armed=False)  # type: ignore[attr-defined]
    was_armed = False
    tick = max(n // 50, 1)
    # the setpoint changes at its own rate (25 Hz): one Setpoint object per recorded sample
    sp_index = np.searchsorted(refs.t_s, t, side="right") - 1
    setp = None
    last_index = -2
    div2 = config.divergence_m ** 2
    fb3 = np.ascontiguousarray(fb)[None] if fb is not None else _NO_FB
    tau = np.ascontiguousarray(air.tau_n_m)[None] if air.tau_n_m is not None else None
    base = _arms(p)
    has_tau = np.ones(1, dtype=bool)
    step_values = getattr(ctrl, "step_values", None)
    for k in range(n):
        estimates(xb, row, fb3, fb is not None, k, xs, eul, est)
        if armed_rec[k] and not was_armed:
            ctrl.reset(float(t[k]), None, armed=True)  # type: ignore[attr-defined]
            was_armed = True
        if winds is not None:
            wind = winds[k]
        if sp_index[k] != last_index:
            last_index = sp_index[k]
            setp = Setpoint(sp_pos[k], sp_vel[k], sp_acc[k], sp_yaw[k, 0], sp_yaw[k, 1],
                            sp_yaw[k, 2])
        out = (step_values(float(t[k]), est[:, 0].tolist(), setp) if step_values is not None
               else ctrl.step(float(t[k]), _state_estimate(est), setp))  # type: ignore[attr-defined]
        if tau is not None:          # a torque tau = r x T needs thrust to act through
            move_arms(pb, tau, has_tau, xb, row, k, base, P["r1x"], P["r1y"], P["yaw_cant"])
        run.thrust[k] = out.thrust_n
        run.u[k] = out.u_n
        run.att_sp[k] = out.attitude_setpoint_rad
        run.armed[k] = out.armed
        advance(xb, pb, out.thrust_n.reshape(1, 4), wind, ring, n_ring, row, k * n_sub, n_sub,
                dt_plant)
        if k % 10 == 9:  # every 0.1 s: lost the vehicle, or numbers went bad
            d = x[S_POS] - rec_pos[k]
            if not float(d @ d) <= div2 or not math.isfinite(float(x.sum())):
                run.success = False
                run.message = (f"replay diverged at t = {t[k]:.2f} s (more than "
                               f"{config.divergence_m:g} m from the recording, or not finite)")
                run.last = k + 1
                break
        if progress is not None and k % tick == 0:
            progress(k, n)
    return run


def _setpoints(refs: References, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """The recorded /setpoint held on the grid ``t``, NaN as 0: position (n, 3) m, velocity
    (n, 3) m/s, acceleration (n, 3) m/s^2 (W) and (yaw, its rate, its acceleration) (n, 3)."""
    sp = refs.setpoint_on(t)
    return (np.nan_to_num(sp["position"], nan=0.0), np.nan_to_num(sp["velocity"], nan=0.0),
            np.nan_to_num(sp["acceleration"], nan=0.0),
            np.nan_to_num(np.column_stack([sp["yaw"], sp["yaw_rate"], sp["yaw_acc"]]),
                          nan=0.0))


def _arms(p: np.ndarray) -> np.ndarray:
    """The unmoved rotor arms of the packed parameters ``p``: (1, 9), the four arms' x, their
    y, then the yaw cant (:func:`replay._batch_kernel.move_arms`' ``base``)."""
    ix = [P["r1x"] + 3 * i for i in range(4)]
    iy = [P["r1y"] + 3 * i for i in range(4)]
    return np.concatenate([p[ix], p[iy], p[[P["yaw_cant"]]]]).reshape(1, 9)


def _result(recorded: Trajectory, refs: References, t: np.ndarray, run: _Run,
            controller_name: str, label: str, elapsed: float) -> ClosedLoopResult:
    """The flown steps as a trajectory, compared with the recording and judged."""
    last = run.last
    sl = slice(0, last)
    states = np.full((last, 12), np.nan)
    states[:, 0:6] = run.xs[sl, 0:6]
    states[:, 6:9] = run.eul[sl]
    states[:, 9:12] = run.xs[sl, 10:13]
    traj = Trajectory.from_states(t[sl], states, thrust_n=run.xs[sl, 13:17].copy(),
                                  label=label or "replay")
    comp = compare_trajectories(recorded.t_s, recorded.states, traj.t_s, traj.states,
                                STATE_COLUMNS, _UNITS, angle_channels=_ANGLES)
    replay_refs = References(refs.t_s, refs.position_m_W, refs.velocity_m_s_W,
                             refs.acceleration_m_s2_W, refs.yaw_rad, refs.yaw_rate_rad_s,
                             refs.yaw_acc_rad_s2, t[sl], run.att_sp[sl], run.armed[sl])
    claims = evaluate_claims(traj, replay_refs, controller=controller_name)
    sim_s = float(t[last - 1] - t[0]) if last > 1 else 0.0
    return ClosedLoopResult(trajectory=traj, thrust_cmd_n=run.thrust[sl], u_n=run.u[sl],
                            attitude_setpoint_rad=run.att_sp[sl], armed=run.armed[sl],
                            comparison=comp, claims=claims, elapsed_s=elapsed,
                            realtime_factor=sim_s / elapsed if elapsed > 0 else float("inf"),
                            success=run.success, message=run.message,
                            references=replay_refs, label=label)

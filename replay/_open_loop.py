"""Open-loop replay: the recorded ``/control`` thrusts through the identified model.

The model check of identification, on the whole flight: the plant (the simulator's, configured
from PARAMS.json, :mod:`replay.model`) is driven by the recorded commanded thrusts and its body
rates are compared with the recorded ones. An attitude model driven open loop drifts without
bound (the angles are integrators), so the flight is cut into windows of ``horizon_s``, each
started from the recorded state at its start; within a window nothing recorded is fed back.
The motor states at a window's start are the commanded thrusts passed through the model's own
lag and delay (the actual thrust is not measured). Only airborne windows count (armed, height
above the resting height by ``airborne_margin_m``): on the ground the gear, not the model, holds
the attitude.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from taqs.replay._closed_loop import euler_from_quat, initial_plant_state
from taqs.replay._metrics import Comparison, compare_trajectories
from taqs.replay._model import IdentifiedModel
from taqs.replay._trajectory import Trajectory, zoh
from taqs.sim import S_QUAT, S_RATE
from taqs.errors import ConfigError, MissingTopicError
from taqs.progress import ProgressCallback

__all__ = ["OpenLoopResult", "motor_history", "replay_open_loop", "vaf_percent"]

_RATES = ("p_rad_s", "q_rad_s", "r_rad_s")


def vaf_percent(measured: np.ndarray, predicted: np.ndarray) -> float:
    """Variance accounted for, % (100 is a perfect fit): ``100 (1 - var(y - yhat) / var(y))``."""
    y = np.asarray(measured, float)
    e = y - np.asarray(predicted, float)
    k = np.isfinite(y) & np.isfinite(e)
    if k.sum() < 3 or np.var(y[k]) == 0:
        return float("nan")
    return float(100.0 * (1.0 - np.var(e[k]) / np.var(y[k])))


@dataclass(frozen=True)
class OpenLoopResult:
    """Windowed open-loop prediction of the body rates.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Control-rate time base (s).
    predicted_rad_s, recorded_rad_s : ndarray, shape (n, 3)
        Body rates (p, q, r) in B, rad/s: predicted (NaN outside airborne windows) and recorded.
    euler_rad : ndarray, shape (n, 3)
        Predicted ZYX Euler angles, rad.
    comparison : Comparison
        Predicted minus recorded rates over the airborne windows.
    vaf_percent : dict
        Channel -> VAF, %.
    horizon_s : float
    n_windows : int
    elapsed_s : float
    success : bool
    message : str
    """

    t_s: np.ndarray = field(repr=False)
    predicted_rad_s: np.ndarray = field(repr=False)
    recorded_rad_s: np.ndarray = field(repr=False)
    euler_rad: np.ndarray = field(repr=False)
    comparison: Comparison
    vaf_percent: dict[str, float]
    horizon_s: float
    n_windows: int
    elapsed_s: float
    success: bool
    message: str


def _lagged(cmd: np.ndarray, dt: float, tau: float, init: np.ndarray) -> np.ndarray:
    """First-order lag of each column of ``cmd`` (n, 4) from ``init`` (4,), exact for a held
    input."""
    a = math.exp(-dt / tau) if tau > 0 else 0.0
    b = 1.0 - a
    # in plain floats, column by column: the operations of ``a * acc + (1 - a) * cmd[k]`` on
    # rows of 4, without a numpy call per element
    acc = np.asarray(init, float).tolist()
    cols = np.asarray(cmd, float).T.tolist()
    out_cols = []
    for j, col in enumerate(cols):
        y = acc[j]
        ys = []
        for c in col:
            y = a * y + b * c
            ys.append(y)
        out_cols.append(ys)
    return np.ascontiguousarray(np.array(out_cols, float).reshape(len(cols), -1).T)


def motor_history(recorded: Trajectory, t_s: np.ndarray, cmd: np.ndarray,
                  model: IdentifiedModel) -> tuple[np.ndarray, np.ndarray]:
    """The motor states (actual free-air thrusts, N) at ``t_s`` under the commands ``cmd``.

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        A uniform control-rate time base, s.
    cmd : ndarray, shape (n, 4)
        Commanded thrusts held over each step, N.

    Returns
    -------
    motors : ndarray, shape (n, 4)
        The commands through the model's delay and first-order lag.
    before : ndarray, shape (4,)
        The thrust assumed before the first command: the recorded actual thrust when the log
        has it, else the first command.
    """
    n = t_s.size
    if n == 0:
        return cmd.copy(), np.zeros(4)
    dt = float(t_s[1] - t_s[0]) if n > 1 else 0.01
    delay_ctrl = round(model.delay_s / dt)
    i_first = min(int(np.searchsorted(recorded.t_s, t_s[0])), recorded.t_s.size - 1)
    before = cmd[0].copy()
    if recorded.thrust_n is not None and np.all(np.isfinite(recorded.thrust_n[i_first])):
        before = np.asarray(recorded.thrust_n[i_first], float)
    delayed = np.vstack([np.repeat(before[None, :], delay_ctrl, axis=0), cmd])[:n]
    motors = np.vstack([before[None, :], _lagged(delayed, dt, model.vehicle.motor_tau_s,
                                                 before)])[:n]
    return motors, before


def replay_open_loop(recorded: Trajectory, t_control_s: np.ndarray, thrust_cmd_n: np.ndarray,
                     armed: np.ndarray, model: IdentifiedModel, *, horizon_s: float = 1.0,
                     control_rate_hz: float = 100.0, plant_rate_hz: float = 1000.0,
                     airborne_margin_m: float = 0.05,
                     progress: ProgressCallback | None = None) -> OpenLoopResult:
    """Predict the body rates from the recorded commands, window by window.

    Parameters
    ----------
    recorded : Trajectory
        The recorded trajectory (EKF estimate): initial states and the comparison.
    t_control_s : ndarray, shape (k,)
        ``/control`` stamps, s.
    thrust_cmd_n : ndarray, shape (k, 4)
        Recorded commanded rotor thrusts, N.
    armed : ndarray of bool, shape (k,)
    model : IdentifiedModel
    horizon_s : float
        Length of each open-loop window, s.
    """
    from taqs.sim import compiled_advance as advance, plant_batch_of_one

    if not (math.isfinite(horizon_s) and horizon_s > 0):
        raise ConfigError(f"replay_open_loop: horizon_s must be positive, not {horizon_s!r}")
    if np.size(t_control_s) < 2:
        raise MissingTopicError("replay_open_loop: /control is missing or empty (needed for the "
                                "open-loop model check)", topic="/control")
    thr = np.asarray(thrust_cmd_n, float)
    if thr.ndim != 2 or thr.shape[1] != 4:
        raise ConfigError(f"replay_open_loop: thrust_cmd_n has shape {thr.shape}, expected (k, 4)")
    dt = 1.0 / control_rate_hz
    n_sub = round(plant_rate_hz / control_rate_hz)
    dtp = 1.0 / plant_rate_hz
    t0 = max(float(recorded.t_s[0]), float(t_control_s[0]))
    t1 = min(float(recorded.t_s[-1]), float(t_control_s[-1]))
    n = max(math.floor((t1 - t0) / dt) + 1, 0)
    t = t0 + dt * np.arange(n)
    cmd = np.nan_to_num(zoh(t, np.asarray(t_control_s, float), thr), nan=0.0)
    arm = np.nan_to_num(zoh(t, np.asarray(t_control_s, float), np.asarray(armed, float)),
                        nan=0.0) > 0.5
    cmd[~arm] = 0.0
    n_delay = round(model.delay_s / dtp)
    motors, before = motor_history(recorded, t, cmd, model)
    rec_z = np.interp(t, recorded.t_s, recorded.position_m_W[:, 2])
    rec_rates = np.column_stack([np.interp(t, recorded.t_s, recorded.body_rates_rad_s[:, j])
                                 for j in range(3)])
    air = arm & (rec_z > model.vehicle.sonar_height_m + airborne_margin_m)
    pred = np.full((n, 3), np.nan)
    eul = np.full((n, 3), np.nan)
    steps = max(round(horizon_s / dt), 1)
    wind = np.zeros((1, 3))
    n_win = 0
    wall0 = time.perf_counter()
    starts = list(range(0, n, steps))
    for w, k0 in enumerate(starts):
        k1 = min(k0 + steps, n)
        if not air[k0:k1].all():
            continue
        i = min(int(np.searchsorted(recorded.t_s, t[k0])), recorded.t_s.size - 1)
        # the plant kernel steps a batch, here of one: x (a view of its row) advances in place
        xb, pb, ring, n_ring, row = plant_batch_of_one(
            initial_plant_state(recorded, i, motors[k0]), model.packed, n_delay + 1)
        x = xb[0]
        for r in range(n_delay + 1):  # the commands already on their way to the motors
            back = math.floor(k0 - (n_delay - r) / n_sub)
            ring[0, (k0 * n_sub - n_delay + r) % (n_delay + 1)] = (cmd[back] if back >= 0
                                                                    else before)
        for k in range(k0, k1):
            pred[k] = x[S_RATE]
            eul[k] = euler_from_quat(x[S_QUAT])
            advance(xb, pb, cmd[k:k + 1], wind, ring, n_ring, row, k * n_sub, n_sub, dtp)
        n_win += 1
        if progress is not None:
            progress(w + 1, len(starts))
    elapsed = time.perf_counter() - wall0
    keep = np.isfinite(pred[:, 0])
    comp = compare_trajectories(t[keep], rec_rates[keep], t[keep], pred[keep], _RATES,
                                ("rad/s",) * 3)
    vaf = {name: vaf_percent(rec_rates[keep, j], pred[keep, j]) for j, name in enumerate(_RATES)}
    ok = n_win > 0
    msg = (f"{n_win} airborne windows of {horizon_s:g} s" if ok else
           "no airborne window of the flight: nothing to predict")
    return OpenLoopResult(t, pred, rec_rates, eul, comp, vaf, float(horizon_s), n_win, elapsed,
                          ok, msg)

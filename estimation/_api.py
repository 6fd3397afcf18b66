"""``run_ekf``: the EKF replay of a flight (forward filter, optional RTS smoother)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import pandas as pd

from taqs.estimation import _kernels as kn
from taqs.estimation._config import EkfConfig, chi2_ppf
from taqs.estimation._consistency import (
    TruthInterpolant, accuracy_against_truth, sensor_consistency,
)
from taqs.estimation._events import build_events, imu_from_table, initial_state
from taqs.estimation._health import assess_health
from taqs.estimation._models import QUAT, VEL
from taqs.estimation._result import EstimationResult, InnovationTrace, StateTrajectory
from taqs.estimation._smoother import (
    EventStates, ForwardResult, TrajectoryBuffer, forward_stream, smooth_stream, storage_dtype,
)
from taqs.flightlog import Flight
from taqs.errors import ConfigError, MissingTopicError
from taqs.progress import ProgressCallback

__all__ = ["BACKENDS", "run_ekf"]

BACKENDS = ("numba", "filterpy")
_CHUNK = 4096


def _topics(flight: Flight) -> Mapping[str, pd.DataFrame]:
    topics = getattr(flight, "topics", flight)
    if not isinstance(topics, Mapping):
        raise TypeError("flight must be a flightlog.Flight or a mapping of topic -> DataFrame")
    return topics


def _forward(backend: str, init, params: np.ndarray, imu, ev, report, *,
             output: TrajectoryBuffer | None = None, checkpoints: bool = False,
             retain_bytes: int = 0) -> tuple[ForwardResult, tuple[np.ndarray, ...] | None]:
    """One forward pass: its :class:`~estimation._smoother.ForwardResult` and, for the
    filterpy reference only, the full histories ``(x_hist, P_hist, inflation)`` its NumPy RTS
    pass needs (the compiled path keeps checkpoints instead: bounded memory)."""
    if backend == "filterpy":
        from taqs.estimation import _reference as ref  # filterpy (and scipy.stats): only when asked

        x_hist, P_hist, infl, innov, nis, status = ref.forward_reference(
            init.x0, init.P0, imu.t_s, imu.gyro_rad_s, imu.accel_m_s2, imu.q_shock, ev.k,
            ev.kind, ev.z, ev.aux, params)
        states = EventStates.empty(ev.kind)
        states.write(0, ev.k, x_hist, P_hist)
        if output is not None:
            output.write(0, x_hist, P_hist)
        report(imu.t_s.size)
        finite = bool(np.isfinite(x_hist).all() and np.isfinite(P_hist).all())
        fwd = ForwardResult(innov=innov, nis=nis, status=status, states=states, finite=finite,
                            checkpoints=[], x_last=x_hist[-1].copy(), P_last=P_hist[-1].copy())
        return fwd, (x_hist, P_hist, infl)
    return forward_stream(init.x0, init.P0, imu, ev, params, output=output,
                          checkpoints=checkpoints, segment=_CHUNK, retain_bytes=retain_bytes,
                          report=report), None


#: sensor code -> index of its sigma in the packed parameters (the adapted noises)
_SIGMA_INDEX = {kn.SONAR: kn._SON, kn.FLOW: kn._FLOW, kn.MAG: kn._MAG, kn.POSITION: kn._POS,
                kn.POSITION_Z: kn._POSZ, kn.DRAG: kn._DRAG, kn.MAG_VECTOR: kn._MAG}


def _correlation_factor(series: np.ndarray, max_lag: int = 200) -> float:
    """``1 + 2 sum_{lag >= 1} rho(lag)`` of the columns of ``series`` (M, d; NaN = gap),
    the autocorrelation summed up to its first non-positive value (at least 1)."""
    total = 0.0
    for lag in range(1, min(max_lag, series.shape[0] - 2)):
        a, b = series[:-lag].ravel(), series[lag:].ravel()
        ok = np.isfinite(a) & np.isfinite(b)
        if ok.sum() < 10:
            break
        rho = float(np.corrcoef(a[ok], b[ok])[0, 1])
        if not rho > 0.0:
            break
        total += rho
    return 1.0 + 2.0 * total


def refine_mag_field(params: np.ndarray, ev, states: EventStates,
                     status: np.ndarray) -> np.ndarray:
    """The field vector in W re-learned from a whole forward pass: the mean of ``R_k m_B,k``
    over the magnetometer samples the pass used where its roll and pitch were best known (the
    half with the smaller tilt sigma: aided by fixes; the first seconds alone hold a few noisy
    samples).
    ``R_k`` is the pass's attitude; the field keeps its direction on average (yaw comes from
    the magnetometer itself), its inclination and strength are averaged over the flight.
    ``states`` holds the pass's state and tilt variance at the magnetometer events."""
    from taqs.estimation._rotation import quat_to_R

    out = params.copy()
    tilt_sig = np.sqrt(states.tilt_var)
    used = ((ev.kind == kn.MAG_VECTOR) | (ev.kind == kn.MAG)) & (status == kn.USED)
    if used.sum() < 40:
        return out
    sel = np.flatnonzero(used & (tilt_sig <= np.median(tilt_sig[used])))
    if sel.size < 20:
        return out
    q = states.state(sel)[:, QUAT]
    mW = np.mean([quat_to_R(qq) @ m for qq, m in zip(q, ev.z[sel])], axis=0)
    out[kn._MW0], out[kn._MW1], out[kn._MW2] = mW
    return out


def learn_drag(params: np.ndarray, ev, states: EventStates,
               max_velocity_sigma_m_s: float = 1.0,
               min_events: int = 50) -> tuple[np.ndarray, str]:
    """Fit the rotor-drag coefficient ``k`` (1/s) and its noise from a forward pass.

    Least squares of ``f_xy - b_a,xy = -k v_B,xy + c`` over the drag events near position
    fixes (the ones not fused, ``z[2] < 0``; all are in flight) where the pass's state is
    above ``drag_min_height_m`` and its horizontal velocity one-sigma below
    ``max_velocity_sigma_m_s``; the noise is
    the residuals' robust scatter (1.4826 MAD). Returns the parameters with ``k`` and the
    sigma set, and a message; ``k`` stays 0 (drag not fused) when there are fewer than
    ``min_events`` such events or the fit is not positive.
    """
    out = params.copy()
    sel = np.flatnonzero(ev.kind == kn.DRAG)
    if sel.size == 0:
        return out, "no drag events"
    x = states.state(sel)
    sig_v = np.sqrt(states.vel_var[sel])
    use = ((ev.z[sel, 2] < 0.0) & (x[:, 2] >= params[kn._DRAGH])
           & (sig_v < max_velocity_sigma_m_s))
    if use.sum() < min_events:
        return out, f"drag not learned: {int(use.sum())} aided events in flight (< {min_events})"
    from taqs.estimation._rotation import quat_to_R

    x = x[use]
    vB = np.array([quat_to_R(q).T @ v for q, v in zip(x[:, QUAT], x[:, VEL])])[:, :2]
    y = ev.z[sel[use], :2] - x[:, 13:15]
    # y_i = -k vB_i + c_i: one slope, an intercept per axis (the hover specific force: the
    # thrust axis is not exactly the IMU's z axis)
    vc = vB - vB.mean(axis=0)
    kd = -float(np.sum((y - y.mean(axis=0)) * vc)) / max(float(np.sum(vc * vc)), 1e-12)
    if not kd > 0.0:
        return out, f"drag not learned: fitted coefficient {kd:.3g} 1/s is not positive"
    c = (y + kd * vB).mean(axis=0)
    r = (y + kd * vB - c).ravel()
    sigma = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), 1e-3)
    # the residuals (gusts, wind, rotor dynamics) are correlated over seconds, the events are
    # 10 Hz: as independent samples they would be believed far too much. The sigma is raised
    # by sqrt(1 + 2 sum rho), the integral time scale of the residuals over the window
    # (rho summed to its first zero), the variance of a mean of correlated samples.
    series = np.full((sel.size, 2), np.nan)
    series[use] = y + kd * vB - c
    sigma *= math.sqrt(_correlation_factor(series))
    out[kn._DRAGK] = kd
    out[kn._DRAG] = sigma
    out[kn._DRAGCX], out[kn._DRAGCY] = float(c[0]), float(c[1])
    return out, (f"drag learned from {int(use.sum())} events: k {kd:.3f} 1/s, hover offset "
                 f"({c[0]:.3f}, {c[1]:.3f}) m/s^2, sigma {sigma:.3f} m/s^2")


def _adapt_noise(params: np.ndarray, ev, status: np.ndarray, nis: np.ndarray) -> np.ndarray:
    """Scale each sensor's sigma so that its median NIS matches the chi-square median.

    Offline the whole flight is available: the noise a sensor actually has is read off its
    own innovations (robustly: the median ignores spikes), and the pass is run again. The
    factor is clipped to [1/10, 10] per iteration (a camera's 2 cm default against a GNSS
    receiver's metres is corrected in one pass); sensors with fewer than 20 used events keep
    their sigma.
    """
    out = params.copy()
    for idx in sorted(set(_SIGMA_INDEX.values())):
        # sensors sharing a sigma (the magnetometer as heading and as 3-axis vector) pool
        # their NIS, each divided by its chi-square median
        scaled = []
        for code in (c for c, i in _SIGMA_INDEX.items() if i == idx):
            used = (ev.kind == code) & ((status == kn.USED) | (status == kn.FORCED))
            scaled.append(nis[used] / float(chi2_ppf(0.5, kn.SENSOR_DOF[code])))
        pooled = np.concatenate(scaled)
        if pooled.size < 20:
            continue
        ratio = float(np.median(pooled))
        out[idx] = params[idx] * float(np.clip(np.sqrt(ratio), 0.1, 10.0))
    return out


def _w_heading(flight: Flight, init: Any) -> float:
    """NED yaw (rad) of W's x axis, to rotate the GNSS tangent plane into W: the PX4 heading at
    the start when the flight is a PX4 import (``taqs.flight`` ``px4_yaw0_rad``), else the
    magnetometer's (W's x from magnetic north: off by the local declination)."""
    md = getattr(flight, "metadata", None) or {}
    v = md.get("taqs.flight", {}).get("px4_yaw0_rad")
    try:
        if v is not None and math.isfinite(float(v)):
            return float(v)
    except ValueError:
        pass
    return float(init.declination_rad)


def _smooth_into(buf: TrajectoryBuffer, fwd: ForwardResult,
                 full: tuple[np.ndarray, ...] | None, imu, ev, params: np.ndarray,
                 report) -> None:
    """The RTS pass into ``buf``: compiled, segments re-filtered from the checkpoints of
    ``fwd``; or (``full``: the filterpy reference's histories) a NumPy pass over them."""
    if full is None:
        smooth_stream(fwd, imu, ev, params, buf, segment=_CHUNK, report=report)
        return
    xs, Ps, infl = full
    from taqs.estimation import _reference as ref

    ref.backward_reference(imu.t_s, imu.gyro_rad_s, imu.accel_m_s2, imu.q_shock, params, xs,
                           Ps, infl)
    buf.write(0, xs, Ps)


def _no_rows(traj: StateTrajectory) -> StateTrajectory:
    """``traj`` with no samples (the same fields, zero rows)."""
    return dataclasses.replace(traj, **{f.name: getattr(traj, f.name)[:0].copy()
                                        for f in dataclasses.fields(traj)
                                        if f.name != "smoothed"})


def run_ekf(flight: Flight, config: EkfConfig | None = None, *, smooth: bool = True,
            backend: str = "numba", progress: ProgressCallback | None = None,
            airborne_height_m: float = 0.15, storage: str = "auto",
            keep_filtered: bool = True, retain_bytes: int = 0) -> EstimationResult:
    """Replay the navigation EKF on a flight; smooth it with a fixed-interval RTS pass.

    Parameters
    ----------
    flight : flightlog.Flight or Mapping[str, pandas.DataFrame]
        The flight's tables (``docs/architecture.md`` columns, index ``t_s``). Needs ``/imu``;
        uses ``/sonar``, ``/flow``, ``/mag``, ``/position`` when present and
        ``/ground_truth`` for NEES and accuracy. Nothing is read from disk.
    config : EkfConfig, optional
        Noise, gating and start parameters (default ``EkfConfig.default_for(flight)``:
        the PX4 defaults for an imported PX4 log, else ``EkfConfig()``).
    smooth : bool
        Run the RTS backward pass; ``result.states`` is then the smoothed trajectory.
    backend : {"numba", "filterpy"}
        The compiled kernels (fast) or the filterpy reference (slow, same numbers to 1e-9).
    progress : callable(done, total), optional
        Called with IMU samples processed (forward and backward passes count separately).
    airborne_height_m : float
        True height above which accuracy is measured (ground truth only).
    storage : {"auto", "float64", "float32"}
        dtype of the stored trajectories (states and sigmas); the filter computes in float64
        either way. ``"auto"``: float32 above 2^19 IMU samples (8.7 min at 1 kHz), where the
        outputs are most of the memory (``docs/estimation.md``).
    keep_filtered : bool
        Keep the filtered trajectory in ``result.filtered``. False (with ``smooth``): its
        health, NEES and accuracy are computed, then its rows are released before the
        smoother fills its own, and ``result.filtered`` has no rows (``ekf-replay``, which
        writes only the smoothed states: the hour at 1 kHz holds one trajectory, not two).
    retain_bytes : int
        With ``smooth``: memory (bytes, 1,936 per IMU sample) the last forward pass may spend
        keeping its rows, so the smoother need not re-filter them (the same rows, the same
        results; a 10-minute 100 Hz flight needs 116 MB for all of them, which saves an
        eighth of the EKF's time). 0 (default): the bounded-memory smoother re-filters every
        segment from its checkpoint.

    Returns
    -------
    EstimationResult
        States on the IMU time base (time on axis 0), innovations and NIS per sensor,
        counts of rejected measurements, NEES/accuracy when ``/ground_truth`` exists.
    """
    cfg = config or EkfConfig.default_for(flight)
    if backend not in BACKENDS:
        raise ConfigError(f"backend must be one of {BACKENDS}, not {backend!r}")
    topics = _topics(flight)
    if hasattr(flight, "require"):
        flight.require("/imu", needed_by="ekf-replay")
    if "/imu" not in topics:
        raise MissingTopicError("topic missing (needed by ekf-replay)", topic="/imu")
    imu = imu_from_table(topics["/imu"], cfg)
    init = initial_state(imu, topics.get("/mag"), topics.get("/sonar"), cfg)
    ev = build_events(dict(topics), imu, cfg, gnss_heading_rad=_w_heading(flight, init),
                      z0_m=float(init.x0[2]))
    params = kn.pack_params(cfg, init.declination_rad, init.mag_field_W_t)
    params[kn._GNSD] = init.gyro_nsd_rad_s_rt_hz
    params[kn._ANSD] = init.accel_nsd_m_s2_rt_hz
    t, gyro = imu.t_s, imu.gyro_rad_s
    n = t.size
    learn = cfg.drag_aiding and cfg.drag_learn and bool((ev.kind == kn.DRAG).any())
    # the drag is learned from a pass with the calibrated noises (its own extra pass)
    passes = cfg.noise_adaptation_iterations + 1 + (1 if learn else 0)
    drag_msg = ""
    total = passes * n + (n if smooth else 0)
    report = progress or (lambda done, tot: None)
    report(0, total)
    truth = topics.get("/ground_truth")
    has_truth = truth is not None and len(truth) > 1
    # ground truth on the IMU time base: the per-sample NEES is evaluated segment by segment
    truth_at = TruthInterpolant(truth) if has_truth else None
    dtype = storage_dtype(storage, n)
    filt_buf = TrajectoryBuffer(n, truth_at, t, dtype, cfg.nis_probability)
    for it in range(passes):
        last = it == passes - 1
        fwd, full = _forward(backend, init, params, imu, ev,
                             lambda d, it=it: report(it * n + d, total),
                             output=filt_buf if last else None, checkpoints=last and smooth,
                             retain_bytes=retain_bytes if last and smooth else 0)
        if it < cfg.noise_adaptation_iterations:
            params = _adapt_noise(params, ev, fwd.status, fwd.nis)
            if it == 0 and cfg.mag_vector and cfg.mag_refine_field:
                params = refine_mag_field(params, ev, fwd.states, fwd.status)
        elif learn and it == passes - 2:
            params, drag_msg = learn_drag(params, ev, fwd.states)
    innov, nis, status = fwd.innov, fwd.nis, fwd.status
    finite = fwd.finite
    filtered = filt_buf.trajectory(t, gyro, smoothed=False)
    nees: dict = {}
    acc: dict = {}
    if has_truth and finite:
        assert filt_buf.nees is not None
        nees["filtered"] = filt_buf.nees.summary()
        acc["filtered"] = accuracy_against_truth(filtered, truth, airborne_height_m, truth_at)
    health = assess_health(finite, t, filtered.velocity_m_s_W, filtered.sigma[:, 0:3], ev.kind,
                           ev.t_s, status, cfg)
    states = filtered
    if smooth and finite and not keep_filtered:  # its verdicts are in: release its rows
        states = filtered = _no_rows(filtered)
        del filt_buf
    if smooth and finite:
        states = _smooth(fwd, full, imu, ev, params, truth_at, nees, acc, cfg,
                         airborne_height_m, truth, dtype,
                         lambda d: report(passes * n + d, total))
        del full
        report(total, total)
    innovations, consistency = _innovation_traces(ev, innov, nis, status, params, cfg)
    msg = init.message if finite else "filter diverged: non-finite state or covariance"
    if drag_msg and finite:
        msg = f"{msg}; {drag_msg}"
    return EstimationResult(states=states, filtered=filtered, innovations=innovations,
                            consistency=consistency, nees=nees, accuracy=acc,
                            declination_rad=init.declination_rad, start=init.message,
                            noise=_noise_used(params),
                            success=finite, message=msg, config=cfg, health=health)


def _smooth(fwd: Any, full: Any, imu: Any, ev: Any, params: np.ndarray, truth_at: Any,
            nees: dict, acc: dict, cfg: EkfConfig, airborne_height_m: float,
            truth: Any, dtype: Any, report: Callable[[int], None]) -> StateTrajectory:
    """The RTS backward pass into a buffer of ``dtype`` (:func:`_smooth_into`); fills
    ``nees``/``acc`` ``"smoothed"`` against the truth."""
    t = imu.t_s
    smooth_buf = TrajectoryBuffer(t.size, truth_at, t, dtype, cfg.nis_probability)
    _smooth_into(smooth_buf, fwd, full, imu, ev, params, report)
    states = smooth_buf.trajectory(t, imu.gyro_rad_s, smoothed=True)
    if smooth_buf.nees is not None and smooth_buf.finite:
        nees["smoothed"] = smooth_buf.nees.summary()
        acc["smoothed"] = accuracy_against_truth(states, truth, airborne_height_m, truth_at)
    return states


def _innovation_traces(ev: Any, innov: np.ndarray, nis: np.ndarray, status: np.ndarray,
                       params: np.ndarray, cfg: EkfConfig) -> tuple[dict, dict]:
    """Per sensor: the innovation trace and its consistency summary."""
    innovations = {}
    consistency = {}
    for code, name in enumerate(kn.SENSOR_NAMES):
        sel = ev.kind == code
        # a sensor without events is listed only for its skip counts (a topic whose every
        # sample was refused); the drag model without events (never in flight) is not
        if not sel.any() and (name not in ev.skipped or name == "drag"):
            continue
        dof = kn.SENSOR_DOF[code]
        tr = InnovationTrace(sensor=name, dof=dof, t_s=ev.t_s[sel], innovation=innov[sel, :dof],
                             nis=nis[sel], status=status[sel], gate=float(params[kn.gate_index(dof)]),
                             bounds=cfg.nis_bounds(dof))
        innovations[name] = tr
        consistency[name] = sensor_consistency(tr, ev.skipped.get(name, {}))
    return innovations, consistency


def _noise_used(params: np.ndarray) -> dict[str, float]:
    """The noise parameters the last pass ran with (``EstimationResult.noise``)."""
    return {"gyro_nsd_rad_s_rt_hz": float(params[kn._GNSD]),
            "accel_nsd_m_s2_rt_hz": float(params[kn._ANSD]),
            "sonar_sigma_m": float(params[kn._SON]),
            "flow_sigma_rad_s": float(params[kn._FLOW]),
            "mag_sigma_t": float(params[kn._MAG]),
            "position_sigma_m": float(params[kn._POS]),
            "position_z_sigma_m": float(params[kn._POSZ]),
            "drag_coefficient_1_s": float(params[kn._DRAGK]),
            "drag_sigma_m_s2": float(params[kn._DRAG])}

"""Instrumental-variable fits of the attitude channels (equation error, docs/identification.md).

- With lagged commands as instruments (``design.mode == "lagged"``, the method before issue
  12): one ``(tau_m, delay)`` for all channels, chosen on the low-passed equation, then
  two-stage least squares.
- With external instruments (the logged excitation or the setpoints): per channel, its own
  ``(tau_m, delay)`` and theta by one criterion, the instrument-projected equation error
  (nonlinear two-stage least squares), *refined* (Young's refined IV; Soderstrom and Stoica's
  IV4): the residual's colour is estimated by a long autoregression, and the equation, the
  regressors and the instruments are all passed through the inverse of that noise model
  before the projection is fitted again. The instruments stay external (a causal filter of
  an external signal is still one), so the fit stays consistent; the filter only changes
  which frequencies carry the weight -- those where the disturbance is small -- and that is
  where the efficiency is: the turbulence puts most of its power below 2 Hz, the forward-
  differenced gyro noise above 10 Hz.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from ._attitude import (
    AttitudeDesign, AttitudeFit, _attach_instruments, _fit, _FlightPiece, _flight_slices,
    _pack, _projected_cost, _solve_linear, _thinned, instrument_strength, param_names,
)
from ._segments import runs

__all__ = ["fit_at_channels", "fit_equation_error"]

#: rows of data the (tau_m, delay) search runs on (200 s at 100 Hz: two parameters)
_SEARCH_ROWS = 20000


def fit_equation_error(design: AttitudeDesign) -> AttitudeFit:
    """Equation error with the design's instruments (module docstring).

    External instruments: refined IV per channel (:func:`_fit_iv`). Lagged commands:

    1. (tau_m, delay): a grid, then variable projection, on the low-passed equation
       (``selection_cutoff_hz``, the same filter on both sides).
    2. theta at that (tau_m, delay): two-stage least squares on the unfiltered forward
       difference, instruments the lagged commands (``instrument_lags``); Newey-West
       covariance of everything, the actuator columns included.
    """
    if design.consistent:
        return _fit_iv(design)
    return _fit_lagged(design)


def _selection_grid(design: AttitudeDesign, yss: dict[int, float]) -> np.ndarray:
    """Cost (all channels) of the low-passed equation over the (tau_m, delay) grid."""
    cfg = design.config
    taus, delays = cfg.tau_m_grid_s, cfg.delay_grid_s
    cost = np.zeros((len(taus), len(delays)))
    for i, tau in enumerate(taus):
        for j, dl in enumerate(delays):
            Y, Z = design.reduced(tau, dl, "sel")
            G, ZY = Z.T @ Z, Z.T @ Y
            c = 0.0
            for k in design.channels:
                cc = design.cols(k)
                AtA, Aty = G[np.ix_(cc, cc)], ZY[cc, k]
                th = np.linalg.lstsq(AtA, Aty, rcond=None)[0]
                rss = float(Y[:, k] @ Y[:, k] - 2 * th @ Aty + th @ AtA @ th)
                c += rss / yss[k]
            cost[i, j] = c
            design._sys_cache.clear()
    return cost


def _fit_lagged(design: AttitudeDesign) -> AttitudeFit:
    """Lagged-command two-stage least squares at one selected (tau_m, delay)."""
    cfg = design.config
    full = design
    design = _thinned(design, _SEARCH_ROWS)
    Y0, _ = design.reduced(0.0, 0.0, "sel")
    yss = {k: max(float(Y0[:, k] @ Y0[:, k]), 1e-30) for k in design.channels}
    cost = _selection_grid(design, yss)
    # the cost has a long, kinked valley along tau_m + delay (linear interpolation of the
    # delay kinks it at whole samples): refine from the three best grid points, keep the best
    best: AttitudeFit | None = None
    best_cost = np.inf
    for flat in np.argsort(cost, axis=None)[:3]:
        gi, gj = np.unravel_index(int(flat), cost.shape)
        tau, dl = float(cfg.tau_m_grid_s[int(gi)]), float(cfg.delay_grid_s[int(gj)])
        cand = _fit(design, "sel", _pack(design, tau, dl, _solve_linear(design, tau, dl, "sel")),
                    "linear", 15, "selection", covariance=False)
        c = _projected_cost(design, cand.tau_m_s, cand.delay_s, yss, "sel")
        if c < best_cost:
            best, best_cost = cand, c
    assert best is not None
    sel = best
    x0 = _pack(full, sel.tau_m_s, sel.delay_s,
               _solve_linear(full, sel.tau_m_s, sel.delay_s, "ee"))
    fit = _fit(full, "ee", x0, "linear", 0, "equation_error", optimize_actuator=False)
    return replace(fit, grid_cost=cost, success=sel.success, message=sel.message,
                   mode=full.mode,
                   strength=instrument_strength(full, sel.tau_m_s, sel.delay_s))


def _iv_grids(design: AttitudeDesign) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(tau_m, delay) grids of the IV search: finer than the lagged fit's (tau_m and a short
    delay trade along a narrow valley; a start on the wrong side of it ends at delay 0)."""
    cfg = design.config
    taus = tuple(sorted(set(cfg.tau_m_grid_s) | {0.02, 0.03, 0.05, 0.07}))
    delays = tuple(sorted(set(cfg.delay_grid_s) | {0.004, 0.007, 0.014}))
    return taus, delays


def _iv_grid_cost(design: AttitudeDesign, taus: tuple[float, ...], delays: tuple[float, ...]
                  ) -> np.ndarray:
    """Per channel, the instrument-projected cost over the grid: (channels, taus, delays)."""
    Y0, _ = design.reduced(0.0, 0.0, "ee")
    chans = design.channels
    cost = np.zeros((len(chans), len(taus), len(delays)))
    for i, tau in enumerate(taus):
        for j, dl in enumerate(delays):
            Y, Z = design.reduced(tau, dl, "ee")
            for c_i, k in enumerate(chans):
                A = Z[:, design.cols(k)]
                r = Y[:, k] - A @ np.linalg.lstsq(A, Y[:, k], rcond=None)[0]
                cost[c_i, i, j] = float(r @ r) / max(float(Y0[:, k] @ Y0[:, k]), 1e-30)
            design._sys_cache.clear()
    return cost


def _refine_actuator(dk: AttitudeDesign, tau: float, dl: float) -> AttitudeFit:
    """Variable projection of channel ``dk.channels[0]``'s IV criterion from (tau, dl)."""
    return _fit(dk, "ee", _pack(dk, tau, dl, _solve_linear(dk, tau, dl, "ee")), "linear", 15,
                "iv_selection", covariance=False)


def _fit_iv(design: AttitudeDesign) -> AttitudeFit:
    """Refined instrumental variables with external instruments (``design.mode`` excitation
    or setpoint), per channel (its own rotor pair's lag):

    1. basic IV: roll's and pitch's ``(tau_m, delay)`` on a grid of the instrument-projected
       equation error, then variable projection from the best point;
    2. refined: each channel's equation, regressors and instruments prefiltered by the
       whitening filter of step 1's residual (:func:`_whitened`); roll's and pitch's lags and
       their *one* delay (the transport delay is the flight computer's and the ESCs', the
       same for every rotor; the lags are each pair's own) refined jointly on the sum of
       their prefiltered criteria (:func:`_refine_whitened`); theta there, with the
       Newey-West sandwich on the projected Jacobian of the prefiltered equation.

    Yaw's torque is the reaction torque of all four rotors: its lag is the mean of the roll
    pair's and the pitch pair's, its delay theirs (searched on its own, the weakly excited
    yaw channel strayed along the (tau_m, delay) valley -- kind world 24 / 16 ms for 30 /
    11 -- and took b_psi with it).
    """
    full = design
    design = _thinned(design, _SEARCH_ROWS)
    taus, delays = _iv_grids(design)
    cost = _iv_grid_cost(design, taus, delays)
    pair = 0 in design.channels and 1 in design.channels
    act: dict[int, tuple[float, float]] = {}
    msgs: list[str] = []
    ok = True
    for c_i, k in enumerate(design.channels):
        if k == 2 and pair:
            continue
        gi, gj = np.unravel_index(int(np.argmin(cost[c_i])), cost[c_i].shape)
        best = _refine_actuator(replace(design, channels=(k,)), float(taus[int(gi)]),
                                float(delays[int(gj)]))
        ok, msgs = ok and best.success, msgs + [best.message]
        act[k] = (best.tau_m_s, best.delay_s)
    order = full.config.whiten_order
    white: dict[int, AttitudeDesign | None] = {}
    for k in design.channels:
        # the noise model from the search's stretch (a few minutes are plenty for it)
        a = _channel_whitener(design, k, _rounded(_actuator_of(act, k)), order)
        white[k] = _whitened(full, k, a, order) if a is not None else None
    act, ok2, msg2 = _refine_whitened(white, act)
    fits: dict[int, AttitudeFit] = {}
    strength: dict[int, tuple[float, float]] = {}
    for k in design.channels:
        tau, dl = _rounded(_actuator_of(act, k))
        wk = white[k]
        fk = _fit_channel_at(wk or full, k, tau, dl, "instrumental_variable")
        fits[k] = _with_structural_rms(full, k, fk) if wk is not None else fk
        strength[k] = instrument_strength(wk or replace(full, channels=(k,)), tau, dl)[k]
    out = _combine(full, fits, "instrumental_variable", strength)
    return replace(out, grid_cost=cost.sum(axis=0), success=ok and ok2,
                   message="; ".join(msgs + ([msg2] if msg2 else [])))


def _rounded(act: tuple[float, float]) -> tuple[float, float]:
    """(tau_m, delay) rounded to 0.1 us: the search's last bits depend on the BLAS threads
    (a dask worker thread vs a process gave different 8th digits downstream); theta is then
    computed at the same (tau_m, delay) whatever ran the search."""
    return round(float(act[0]), 7), round(float(act[1]), 7)


def _actuator_of(act: dict[int, tuple[float, float]], k: int) -> tuple[float, float]:
    """Channel k's (tau_m, delay): its own, or (yaw) the mean of roll's and pitch's."""
    if k in act:
        return act[k]
    ks: list[int] = [m for m in (0, 1) if m in act] or list(act)
    return (float(np.mean([act[m][0] for m in ks])), float(np.mean([act[m][1] for m in ks])))


def _projected_residual(design: AttitudeDesign, k: int, tau: float, dl: float) -> np.ndarray:
    """Channel k's instrument-projected residual at (tau, dl), theta eliminated."""
    Y, Z = design.reduced(max(tau, 0.0), max(dl, 0.0), "ee")
    A = Z[:, design.cols(k)]
    return Y[:, k] - A @ np.linalg.lstsq(A, Y[:, k], rcond=None)[0]


def _refine_whitened(white: dict[int, AttitudeDesign | None],
                     act: dict[int, tuple[float, float]]
                     ) -> tuple[dict[int, tuple[float, float]], bool, str]:
    """(tau_m, delay) refined on the prefiltered criteria from ``act``: roll's and pitch's
    lags with one shared delay when both are there (each channel's residual scaled by its
    own RMS: the sum is their joint likelihood), else each channel's own."""
    out = dict(act)
    thin = {k: _thinned(w, _SEARCH_ROWS) for k, w in white.items() if w is not None}
    if 0 in thin and 1 in thin and 0 in act and 1 in act:
        scale = {k: max(float(np.sqrt(np.mean(_projected_residual(thin[k], k, *act[k]) ** 2))),
                        1e-12) for k in (0, 1)}

        def resid(z: np.ndarray) -> np.ndarray:
            return np.concatenate([_projected_residual(thin[0], 0, z[0], z[2]) / scale[0],
                                   _projected_residual(thin[1], 1, z[1], z[2]) / scale[1]])

        from scipy.optimize import least_squares  # loaded on first use (0.4 s at import)

        z0 = np.clip([act[0][0], act[1][0], 0.5 * (act[0][1] + act[1][1])], 0.0, 0.5)
        try:
            res = least_squares(resid, z0, bounds=([0.0] * 3, [0.5] * 3), x_scale=[0.01] * 3,
                                diff_step=1e-3, max_nfev=30, method="trf")
        except (ValueError, np.linalg.LinAlgError) as exc:  # pragma: no cover - defensive
            return out, False, f"joint (tau_m, delay) refinement failed: {exc}"
        out[0], out[1] = (float(res.x[0]), float(res.x[2])), (float(res.x[1]), float(res.x[2]))
        return out, bool(res.status > 0), ""
    ok, msgs = True, list[str]()
    for k, w in thin.items():
        if k in act:
            best = _refine_actuator(w, *act[k])
            out[k] = (best.tau_m_s, best.delay_s)
            ok, msgs = ok and best.success, msgs + [best.message]
    return out, ok, "; ".join(msgs)


def _with_structural_rms(design: AttitudeDesign, k: int, fit: AttitudeFit) -> AttitudeFit:
    """``fit`` with channel k's residual RMS on the unfiltered equation (rad/s^2): what the
    model leaves of the angular acceleration, not of its whitened innovations."""
    y, A = design.system(k, *fit.actuator_of(k), "ee")
    rms = float(np.sqrt(np.mean((y - A @ fit.theta[k]) ** 2)))
    return replace(fit, residual_rms={k: rms})


def _ar_whitener(e: np.ndarray, slices: list[slice], order: int) -> np.ndarray | None:
    """FIR whitening filter ``[1, a_1 .. a_p]`` of an AR(p) fitted by least squares to the
    residual ``e`` within its contiguous ``slices`` (lags never cross a gap); None when the
    runs are too short for it."""
    Xs, ys = [], []
    for s in slices:
        x = e[s]
        if x.size < 4 * order:
            continue
        win = sliding_window_view(x, order + 1)      # rows: e[t - p .. t]
        Xs.append(win[:, :-1][:, ::-1])              # e[t-1], .., e[t-p]
        ys.append(win[:, -1])
    if not Xs or sum(y.size for y in ys) < 20 * order:
        return None
    X, y = np.vstack(Xs), np.concatenate(ys)
    phi = np.linalg.lstsq(X, y, rcond=None)[0]
    return np.concatenate([[1.0], -phi])


def _channel_whitener(design: AttitudeDesign, k: int, act: tuple[float, float], order: int
                      ) -> np.ndarray | None:
    """The AR(``order``) whitening filter of channel k's basic-IV residual at ``act``
    (None: no whitening asked for, or too little data)."""
    if order <= 0:
        return None
    dk = replace(design, channels=(k,))
    th = _solve_linear(dk, *act, "ee")[k]
    y, A = dk.system(k, *act, "ee")
    return _ar_whitener(y - A @ th, _flight_slices(dk), order)


def _whitened(design: AttitudeDesign, k: int, a: np.ndarray, order: int
              ) -> AttitudeDesign | None:
    """Channel k's design with every signal passed through the whitening filter ``a`` of
    its residual (refined IV, module docstring), or None when the data are too short.

    The filter ``A(q)`` is FIR and linear, so filtering the commands before the actuator
    model is filtering its output (both are linear and time-invariant); the forward-
    differenced rates, the coupling regressors and the external signals go through it too,
    and the trim column becomes ``A(1)``. Rows whose ``order`` predecessors are not all used
    samples are dropped (the filter would reach outside the segments).
    """
    from ._signal import lfilter_fir   # scipy.signal's, without its import

    def filt(x: np.ndarray) -> np.ndarray:
        return lfilter_fir(a, x, axis=0)

    pieces: list[_FlightPiece] = []
    for p in design.pieces:
        used = np.zeros(p.data.n, bool)
        used[p.rows] = True
        keep = np.concatenate([np.arange(s + order, t) for s, t in runs(used) if t > s + order]
                              or [np.zeros(0, np.int64)])
        u = p.data.u_cmd.copy()
        u[:, :3] = filt(u[:, :3])
        exc = None if p.data.excitation_n is None else filt(p.data.excitation_n)
        ref = None if p.data.reference is None else filt(p.data.reference)
        data = replace(p.data, u_cmd=u, excitation_n=exc, reference=ref)
        pieces.append(replace(p, data=data, rows=keep.astype(np.int64), accel=filt(p.accel),
                              coupling=filt(p.coupling)))
    if sum(p.rows.size for p in pieces) < 10 * order:
        return None
    out = AttitudeDesign(pieces=pieces, config=design.config, channels=(k,), mode=design.mode,
                         trim_gain=float(np.sum(a)))
    _attach_instruments(out)
    return out


def _fit_channel_at(design: AttitudeDesign, k: int, tau: float, dl: float, method: str
                    ) -> AttitudeFit:
    """Channel k alone at a given (tau_m, delay), with its covariance (tau, delay included)."""
    dk = replace(design, channels=(k,))
    kind = "ee" if method in ("equation_error", "instrumental_variable") else "oe"
    x0 = _pack(dk, tau, dl, _solve_linear(dk, tau, dl, kind))
    loss = "linear" if kind == "ee" else design.config.loss
    return _fit(dk, kind, x0, loss, 0, method, optimize_actuator=False)


def _combine(design: AttitudeDesign, fits: dict[int, AttitudeFit], method: str,
             strength: dict[int, tuple[float, float]] | None = None) -> AttitudeFit:
    """One AttitudeFit from per-channel fits (each with its own tau_m, delay).

    The shared ``tau_m``/``delay`` are the mean of roll's and pitch's (between them all four
    rotors; yaw's alone when they are not fitted), their covariance that of the mean with the
    channels' estimates taken as independent. ``strength``: each channel's first stage (by
    default computed on ``design`` at the channel's own actuator).
    """
    chans = tuple(k for k in design.channels if k in fits)
    m = design.n_theta
    pair = [k for k in chans if k < 2] or list(chans)
    tau = float(np.mean([fits[k].tau_m_s for k in pair]))
    dl = float(np.mean([fits[k].delay_s for k in pair]))
    names = ["tau_m", "delay"] + [nm for k in chans for nm in param_names(k, design.n_flights)]
    full = np.zeros((len(names), len(names)))
    w = 1.0 / len(pair)
    for i, k in enumerate(chans):
        fc = fits[k].full_cov            # [tau_k, delay_k, theta_k]
        sl = slice(2 + i * m, 2 + (i + 1) * m)
        full[sl, sl] = fc[2:, 2:]
        if k in pair:
            full[:2, :2] += w * w * fc[:2, :2]
            full[:2, sl] = w * fc[:2, 2:]
            full[sl, :2] = w * fc[2:, :2]
    f0 = fits[chans[0]]
    if strength is None:
        strength = {k: instrument_strength(replace(design, channels=(k,)),
                                           *fits[k].actuator_of(k))[k]
                    for k in chans if design.Q is not None}
    return AttitudeFit(
        method=method, tau_m_s=tau, delay_s=dl,
        theta={k: fits[k].theta[k] for k in chans}, cov={k: fits[k].cov[k] for k in chans},
        cov_naive={k: fits[k].cov_naive[k] for k in chans}, full_cov=full, full_names=names,
        hac_bandwidth=max(fits[k].hac_bandwidth for k in chans),
        residual_rms={k: fits[k].residual_rms[k] for k in chans},
        success=all(fits[k].success for k in chans), message=f0.message,
        n_rows=design.n_rows, mode=design.mode, strength=strength,
        channel_actuator={k: (fits[k].tau_m_s, fits[k].delay_s) for k in chans},
        channel_actuator_cov={k: fits[k].full_cov[:2, :2] for k in chans})


def fit_at_channels(design: AttitudeDesign, actuator: dict[int, tuple[float, float]],
                    method: str) -> AttitudeFit:
    """theta and covariance of every channel at its own (tau_m, delay) (``actuator``)."""
    fits = {k: _fit_channel_at(design, k, *actuator[k], method) for k in design.channels}
    return _combine(design, fits, method)

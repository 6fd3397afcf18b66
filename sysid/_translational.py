"""Height and horizontal channels: thrust-to-mass ratio, ground effect, linear drag.

The accelerometer measures the specific force in B, so no position needs differentiating:

    a_z,B = u4_act GE(h) / m_eff - k_z v_z,B        GE(h) = 1 / (1 - kappa / h^2)
    a_x,B = -k_x v_x,B + bias_x,   a_y,B = -k_y v_y,B + bias_y

with ``u4_act`` the total thrust through the motor dynamics identified on the attitude
channels (the same motors), ``h`` the height of the centre of mass above the floor and
``kappa = (R / 4)^2`` the Cheeseman-Bennett ground-effect coefficient (R an equivalent rotor
radius; hubs sit close to the centre of mass on the TAQS, so h is the sonar height). kappa is
fitted only when the flight has samples below ``ground_effect_height_m``; otherwise it is not
identified. The accelerometer's z bias cannot be fitted in flight -- at hover it is collinear
with the thrust term, 0.6 % of m_eff per 0.06 m/s^2 -- so it is calibrated per flight on the
landed, still samples (``accel_z - g cos(phi) cos(theta)``, :func:`landed_accel_z_bias`) and
subtracted. What the calibration leaves (its noise, drift over the flight, local gravity) is
an explicit model-error term ``accel_bias_model_error_m_s2`` per flight, propagated through
the fit's sensitivity into the covariance on top of the Newey-West sandwich. The term also
covers what the thrust model leaves: at a near-constant hover height kappa and the thrust
term trade against each other, and the sonar height is not the hubs' (the ground effect's).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._actuator import actuator_response
from ._config import IdentificationConfig
from ._data import ChannelData
from ._segments import runs
from ._uncertainty import choose_bandwidth, hac_covariance
from ._validation import FitMetrics, fit_metrics

__all__ = ["LinearChannelFit", "fit_drag", "fit_height", "landed_accel_z_bias", "velocity_body"]


@dataclass(frozen=True)
class LinearChannelFit:
    """Parameters, covariance and fit of a height or drag channel."""

    names: list[str]
    theta: np.ndarray
    cov: np.ndarray
    hac_bandwidth: int
    train: FitMetrics
    validation: FitMetrics | None
    n_rows: int
    success: bool = True
    message: str = ""
    accel_bias_z_m_s2: tuple[float | None, ...] = ()


def velocity_body(v_W: np.ndarray, euler_rad: np.ndarray) -> np.ndarray:
    """``v_B = R_WB^T v_W`` with ``R_WB = Rz(psi) Ry(theta) Rx(phi)``; shapes (N, 3)."""
    ph, th, ps = euler_rad[:, 0], euler_rad[:, 1], euler_rad[:, 2]
    cf, sf, ct, st, cp, sp = np.cos(ph), np.sin(ph), np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    R = np.empty((v_W.shape[0], 3, 3))
    R[:, 0, 0] = cp * ct
    R[:, 0, 1] = cp * st * sf - sp * cf
    R[:, 0, 2] = cp * st * cf + sp * sf
    R[:, 1, 0] = sp * ct
    R[:, 1, 1] = sp * st * sf + cp * cf
    R[:, 1, 2] = sp * st * cf - cp * sf
    R[:, 2, 0] = -st
    R[:, 2, 1] = ct * sf
    R[:, 2, 2] = ct * cf
    return np.einsum("nji,nj->ni", R, v_W)


def _slices(masks: list[np.ndarray]) -> list[slice]:
    out, start = [], 0
    for m in masks:
        for a, b in runs(m):
            out.append(slice(start, start + b - a))
            start += b - a
    return out


def landed_accel_z_bias(data: ChannelData, gravity_m_s2: float = 9.80665
                        ) -> tuple[float, float, int] | None:
    """z-accelerometer bias from the landed, still samples of one flight.

    Samples disarmed, with body rates under 0.05 rad/s and ``|accel_z - g| < 0.5 m/s^2``
    (on the gear, not being handled), those before the first arming when there are 50; the
    bias is ``mean(accel_z - g cos(phi) cos(theta))``.

    Returns
    -------
    (bias_m_s2, std_m_s2, n) or None
        None with fewer than 50 such samples. ``std_m_s2`` is the standard error of the mean
        from 25-sample block means (the accelerometer noise is not white after its filter).
    """
    az = data.accel_B_m_s2[:, 2]
    eul = np.nan_to_num(data.euler_rad)
    g = gravity_m_s2 * np.cos(eul[:, 0]) * np.cos(eul[:, 1])
    still = np.linalg.norm(np.nan_to_num(data.rates_rad_s, nan=1.0), axis=1) < 0.05
    ok = (~data.armed) & still & np.isfinite(az) & (np.abs(np.nan_to_num(az) - g) < 0.5)
    if data.armed.any():
        # the start, before the first arming: after a landing the vehicle may rest tilted
        # on its gear or on an unlevel spot (0.1-0.2 m/s^2 apart on the sample flights)
        pre = ok & (np.arange(ok.size) < int(np.argmax(data.armed)))
        if pre.sum() >= 50:
            ok = pre
    n = int(ok.sum())
    if n < 50:
        return None
    e = (az - g)[ok]
    nb = n // 25
    blocks = e[: nb * 25].reshape(nb, 25).mean(axis=1)
    std = float(np.std(blocks, ddof=1) / np.sqrt(nb)) if nb > 1 else float(np.std(e))
    return float(np.mean(e)), std, n


def _height_rows(data: ChannelData, mask: np.ndarray, tau: float, dl: float
                 ) -> tuple[np.ndarray, ...] | None:
    ok = mask & np.isfinite(data.accel_B_m_s2[:, 2]) & np.isfinite(data.z_m)
    ok &= np.isfinite(data.v_W_m_s).all(axis=1) & np.isfinite(data.euler_rad).all(axis=1)
    if ok.sum() < 20:
        return None
    u4 = actuator_response(data.u_cmd[:, 3], data.dt_s, tau, dl)
    # a pointwise rotation: on the used rows only (the same numbers, a fraction of the work)
    vB = velocity_body(np.nan_to_num(data.v_W_m_s[ok]), np.nan_to_num(data.euler_rad[ok]))
    return data.accel_B_m_s2[ok, 2], u4[ok], data.z_m[ok], vB[:, 2], ok


def fit_height(flights: list[tuple[ChannelData, np.ndarray, np.ndarray]], tau_m_s: float,
               delay_s: float, config: IdentificationConfig) -> LinearChannelFit | None:
    """Fit ``[1/m_eff, kappa, k_z]`` on the train masks, validate on the validation masks.

    Parameters
    ----------
    flights : list of (ChannelData, train_mask, validation_mask)
    """
    cal = [landed_accel_z_bias(d, config.gravity_m_s2) for d, _, _ in flights]
    # per flight: bias subtracted and the std of what is left (model error + calibration)
    me = config.accel_bias_model_error_m_s2
    bias = [0.0 if c is None else c[0] for c in cal]
    bias_sd = [5.0 * me if c is None else float(np.hypot(me, c[1])) for c in cal]

    def rows(j: int, m: np.ndarray) -> tuple[np.ndarray, ...] | None:
        r = _height_rows(flights[j][0], m, tau_m_s, delay_s)
        return None if r is None else (r[0] - bias[j],) + r[1:]

    rows_t = [rows(j, mt) for j, (_, mt, _) in enumerate(flights)]
    rows_v = [rows(j, mv) for j, (_, _, mv) in enumerate(flights)]
    rt = [r for r in rows_t if r is not None]
    if not rt:
        return None
    y, u4, h, vz = (np.concatenate([r[i] for r in rt]) for i in range(4))
    masks = [r[4] for r in rt]  # contiguity within each flight
    owner = np.concatenate([np.full(r[0].size, j) for j, r in enumerate(rows_t)
                            if r is not None])
    hmin = float(np.min(h))
    fit_ge = hmin < config.ground_effect_height_m
    kmax = 0.8 * hmin ** 2

    def model(x: np.ndarray, u4_: np.ndarray, h_: np.ndarray, vz_: np.ndarray) -> np.ndarray:
        ge = 1.0 / (1.0 - np.minimum(x[1], kmax) / np.maximum(h_, 1e-3) ** 2)
        return x[0] * u4_ * ge - x[2] * vz_

    def x3(x: np.ndarray) -> np.ndarray:
        return x if fit_ge else np.array([x[0], 0.0, x[1]])

    def fun(x: np.ndarray) -> np.ndarray:
        return y - model(x3(x), u4, h, vz)

    A = np.column_stack([u4, -vz])
    th0 = np.linalg.lstsq(A, y, rcond=None)[0]
    x0 = np.array([th0[0], 1e-4, th0[1]]) if fit_ge else th0
    lo = [0.0, 0.0, -np.inf] if fit_ge else [0.0, -np.inf]
    hi = [np.inf, kmax, np.inf] if fit_ge else [np.inf, np.inf]
    from scipy.optimize import least_squares  # loaded on first use (0.4 s at import)

    res = least_squares(fun, np.clip(x0, np.array(lo) + 1e-12, hi), bounds=(lo, hi),
                        method="trf", x_scale="jac")
    x = res.x
    r = fun(x)
    # Jacobian analytic enough by central differences (3 columns)
    J = np.empty((r.size, x.size))
    for i in range(x.size):
        hstep = 1e-6 * max(abs(x[i]), 1e-4)
        xp, xm = x.copy(), x.copy()
        xp[i] += hstep
        xm[i] -= hstep
        J[:, i] = (fun(xp) - fun(xm)) / (2 * hstep)
    bw = choose_bandwidth(r) if config.hac_bandwidth is None else config.hac_bandwidth
    cov, _ = hac_covariance(J, r, bw, _slices(masks))
    # the bias left in each flight's accel z shifts the solution by pinv(J) 1_j per m/s^2
    for j in np.unique(owner):
        sens = np.linalg.lstsq(J, (owner == j).astype(float), rcond=None)[0]
        cov = cov + np.outer(sens, sens) * bias_sd[int(j)] ** 2
    full = x if fit_ge else np.array([x[0], 0.0, x[1]])
    if fit_ge:
        covf = cov
    else:
        covf = np.full((3, 3), np.nan)
        covf[np.ix_([0, 2], [0, 2])] = cov
    train = fit_metrics(y, model(full, u4, h, vz))
    rv = [r for r in rows_v if r is not None]
    val = None
    if rv:
        yv, u4v, hv, vzv = (np.concatenate([r[i] for r in rv]) for i in range(4))
        val = fit_metrics(yv, model(full, u4v, hv, vzv))
    return LinearChannelFit(names=["thrust_to_mass", "ground_effect_kappa", "drag_z"],
                            theta=full, cov=covf, hac_bandwidth=int(bw), train=train,
                            validation=val, n_rows=int(y.size), success=bool(res.status > 0),
                            accel_bias_z_m_s2=tuple(None if c is None else c[0]
                                                    for c in cal),
                            message=("" if fit_ge else
                                     f"no samples below {config.ground_effect_height_m} m: "
                                     "ground effect not identified"))


def fit_drag(flights: list[tuple[ChannelData, np.ndarray, np.ndarray]], axis: int,
             config: IdentificationConfig) -> LinearChannelFit | None:
    """Linear drag ``k`` (1/s) of body axis 0 (x) or 1 (y), with one bias per flight."""
    nf = len(flights)

    def rows(d: ChannelData, m: np.ndarray, j: int) -> tuple[np.ndarray, np.ndarray,
                                                              np.ndarray] | None:
        ok = m & np.isfinite(d.accel_B_m_s2[:, axis]) & np.isfinite(d.v_W_m_s).all(axis=1)
        ok &= np.isfinite(d.euler_rad).all(axis=1)
        if ok.sum() < 20:
            return None
        vB = velocity_body(np.nan_to_num(d.v_W_m_s[ok]), np.nan_to_num(d.euler_rad[ok]))
        X = np.zeros((int(ok.sum()), 1 + nf))
        X[:, 0] = -vB[:, axis]
        X[:, 1 + j] = 1.0
        return d.accel_B_m_s2[ok, axis], X, ok

    rt = [rows(d, mt, j) for j, (d, mt, _) in enumerate(flights)]
    rt_ok = [r for r in rt if r is not None]
    if not rt_ok:
        return None
    y = np.concatenate([r[0] for r in rt_ok])
    X = np.concatenate([r[1] for r in rt_ok])
    if np.std(X[:, 0]) < 1e-3:
        return None
    keep = np.any(X != 0, axis=0)
    th = np.zeros(X.shape[1])
    th[keep] = np.linalg.lstsq(X[:, keep], y, rcond=None)[0]
    r = y - X @ th
    bw = choose_bandwidth(r) if config.hac_bandwidth is None else config.hac_bandwidth
    cov = np.full((X.shape[1],) * 2, np.nan)
    c, _ = hac_covariance(X[:, keep], r, bw, _slices([q[2] for q in rt_ok]))
    cov[np.ix_(keep, keep)] = c
    rv = [rows(d, mv, j) for j, (d, _, mv) in enumerate(flights)]
    rv_ok = [q for q in rv if q is not None]
    val = None
    if rv_ok:
        yv = np.concatenate([q[0] for q in rv_ok])
        Xv = np.concatenate([q[1] for q in rv_ok])
        val = fit_metrics(yv, Xv @ th)
    name = "drag_x" if axis == 0 else "drag_y"
    return LinearChannelFit(names=[name] + [f"accel_bias_{'xy'[axis]}[{j}]" for j in range(nf)],
                            theta=th, cov=cov, hac_bandwidth=int(bw),
                            train=fit_metrics(y, X @ th), validation=val, n_rows=int(y.size))

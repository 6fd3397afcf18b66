"""Attitude channels: equation error over a (tau_m, delay) grid, then output error.

Model, per body axis k (roll p, pitch q, yaw r), with Euler's rigid-body equations::

    omega_k' = b_k u_k,act + e_k1 u_m,act + e_k2 u_n,act + c_k w_k + d_kj   (j: per flight)
    u_act    = exp(-s T) / (tau_m s + 1) u_cmd        (the same motors for every channel)
    w        = (q r, p r, p q)                        (gyroscopic coupling)

so that ``b_phi = l / Ixx``, ``c_phi = (Iyy - Izz) / Ixx`` etc., and ``d`` is the constant
disturbance torque over inertia (trim). The cross-input gains ``e`` (the other two inputs of
the channel, in the order u1, u2, u3 without u_k) come from products of inertia: with
``Ixz != 0`` a yaw torque accelerates roll and, more so, a roll torque accelerates yaw
(``(J^-1)_zx l`` is about a tenth of ``b_psi`` on an X650); leaving them out biases b_psi
whenever u1 and u3 are correlated. Near hover ``phi'' = p'``: this is the paper's
``phi'' = b_phi u1 + q1`` with q1 split into its known parts.

Both methods are linear in ``theta = (b, e1, e2, c, d_1..d_F)`` once ``(tau_m, T)`` is fixed,
so each is a separable least-squares problem: the residual is ``y - A(tau_m, T) theta`` with
an analytic Jacobian in theta and a finite difference in ``(tau_m, T)`` only.

- Equation error (EE): ``y`` the forward difference of the rates (or, with ``cutoff_hz``, the
  derivative of the low-passed rates with the same low-pass on A), ``A`` the regressors at the
  same samples. With external instruments (the logged excitation, or the setpoints:
  ``AttitudeDesign.mode``) it is instrumental variables, each channel with its own
  (tau_m, T) chosen by the instrument-projected criterion (``sysid._iv``); with lagged commands
  a (tau_m, T) grid on the low-passed equation starts it.
- Output error (OE): the rates simulated over short windows (each starts from the measured,
  low-passed rate, so an integrator cannot drift), ``A`` the windowed running sums of the
  regressors; robust loss, started from EE.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ._actuator import actuator_response
from ._config import IdentificationConfig
from ._data import ChannelData
from ._filters import differentiate, lowpass
from ._segments import runs, saturation_mask
from ._uncertainty import choose_bandwidth, hac_covariance, naive_covariance

__all__ = [
    "CHANNELS",
    "N_FIXED",
    "AttitudeDesign",
    "AttitudeFit",
    "build_design",
    "coloured_rms",
    "fit_at",
    "fit_output_error",
    "instrument_mode",
    "instrument_strength",
    "param_names",
    "predict",
]

CHANNELS = ("phi", "theta", "psi")
#: parameters of a channel before its per-flight trims: b, e1, e2, c
N_FIXED = 4


def _others(k: int) -> list[int]:
    return [m for m in range(3) if m != k]


def param_names(k: int, n_flights: int) -> list[str]:
    """Names of channel k's theta: b_phi, e_phi_u2, e_phi_u3, c_phi, d_phi[0].."""
    ch = CHANNELS[k]
    o = _others(k)
    return ([f"b_{ch}", f"e_{ch}_u{o[0] + 1}", f"e_{ch}_u{o[1] + 1}", f"c_{ch}"]
            + [f"d_{ch}[{j}]" for j in range(n_flights)])


@dataclass
class _FlightPiece:
    data: ChannelData
    rows: np.ndarray            # indices into the flight's samples used (sorted)
    rates_ic: np.ndarray        # (N, 3) low-passed rates: OE window starts
    accel: np.ndarray           # (N, 3) EE output (rad/s^2)
    coupling: np.ndarray        # (N, 3) (q r, p r, p q), filtered like the inputs for EE
    coupling_raw: np.ndarray    # (N, 3)
    win_start: np.ndarray       # (N,) OE window start index of each sample (-1 outside)
    accel_sel: np.ndarray | None = None     # (N, 3) low-passed accel for (tau_m, T) selection
    coupling_sel: np.ndarray | None = None  # (N, 3) low-passed coupling, same filter


@dataclass
class AttitudeDesign:
    """Signals of the selected samples of one or more flights, ready for both methods."""

    pieces: list[_FlightPiece]
    config: IdentificationConfig
    channels: tuple[int, ...] = (0, 1, 2)
    _u_cache: dict[tuple[float, float, bool | str], list[np.ndarray]] = field(
        default_factory=dict)
    _sys_cache: dict[tuple[float, float, str], tuple[np.ndarray, np.ndarray]] = field(
        default_factory=dict)
    Q: np.ndarray | None = None     # orthonormal basis of the EE instruments (n, m), or None
    Qx: np.ndarray | None = None    # basis of the included exogenous columns (coupling, trims)
    mode: str = "lagged"            # instruments: "excitation", "setpoint" or "lagged"
    _red_static: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    #: lagged commands used after the residual was found white enough (coloured_rms)
    white_tested: bool = False
    #: the lagged-command fit's coloured residual RMS per channel (rad/s^2), when computed
    coloured: dict[int, float] = field(default_factory=dict)
    #: value of the trim indicator columns: 1, or the DC gain of the whitening filter the
    #: signals of a prewhitened design went through (so that d keeps its meaning)
    trim_gain: float = 1.0

    @property
    def consistent(self) -> bool:
        """True when the instruments are external signals (consistent in closed loop)."""
        return self.mode in ("excitation", "setpoint")

    @property
    def n_flights(self) -> int:
        return len(self.pieces)

    @property
    def n_rows(self) -> int:
        return int(sum(p.rows.size for p in self.pieces))

    @property
    def n_theta(self) -> int:
        return N_FIXED + self.n_flights

    def u_act(self, tau_m_s: float, delay_s: float, filtered: bool | str) -> list[np.ndarray]:
        """Actual inputs u1..u3 per flight, full length (N_j, 3), optionally low-passed.

        ``filtered``: False, True (the EE filter ``cutoff_hz``) or ``"sel"`` (the selection
        filter ``selection_cutoff_hz``).
        """
        key = (round(tau_m_s, 12), round(delay_s, 12), filtered)
        if key not in self._u_cache:
            out = []
            for p in self.pieces:
                # IV: the mean over the sample step (the forward difference's own average), so
                # that the delay is the physical one, >= 0 (the end-of-step convention of the
                # lagged fit makes it half a step shorter: negative for fast ESCs)
                ua = actuator_response(p.data.u_cmd[:, :3], p.data.dt_s, tau_m_s, delay_s,
                                       interval_mean=self.consistent)
                if filtered == "sel":
                    ua = lowpass(ua, 1.0 / p.data.dt_s, self.config.selection_cutoff_hz,
                                 self.config.filter_order)
                elif filtered:
                    ua = _lp(ua, 1.0 / p.data.dt_s, self.config)
                out.append(ua)
            if len(self._u_cache) > 16:
                self._u_cache.clear()
            self._u_cache[key] = out
        return self._u_cache[key]

    def cols(self, k: int) -> list[int]:
        """Columns of the shared design Z that form channel k's A (order of theta)."""
        o = _others(k)
        return [k, o[0], o[1], 3 + k] + [6 + j for j in range(self.n_flights)]

    def system_all(self, tau_m_s: float, delay_s: float, kind: str
                   ) -> tuple[np.ndarray, np.ndarray]:
        """``Y`` (n, 3) and the shared design ``Z`` (n, 6 + n_flights) of all channels.

        Z's columns are ``[u1, u2, u3, w1, w2, w3, 1_flight0, ..]`` (actual inputs, coupling,
        trim indicators); channel k's residual is ``Y[:, k] - Z[:, cols(k)] theta_k``.
        ``kind`` is ``"ee"`` (accelerations), ``"oe"`` (windowed simulated rates, window
        means removed: free start values) or ``"oe_ic"`` (windows started from the low-passed
        measured rate: the prediction used for validation).
        """
        key = (round(tau_m_s, 12), round(delay_s, 12), kind)
        hit = self._sys_cache.get(key)
        if hit is not None:
            return hit
        ee = kind in ("ee", "sel")
        uas = self.u_act(tau_m_s, delay_s, filtered="sel" if kind == "sel" else ee)
        nz = 6 + self.n_flights
        Ys, Zs = [], []
        for j, p in enumerate(self.pieces):
            r = p.rows
            if ee:
                Z = np.zeros((r.size, nz))
                Z[:, 0:3] = uas[j][r]
                sel = kind == "sel"
                Z[:, 3:6] = (p.coupling_sel if sel else p.coupling)[r]  # type: ignore[index]
                Z[:, 6 + j] = self.trim_gain
                Ys.append((p.accel_sel if sel else p.accel)[r])  # type: ignore[index]
                Zs.append(Z)
            else:
                dt = p.data.dt_s
                C = np.zeros((p.data.n + 1, nz))
                np.cumsum(uas[j] * dt, axis=0, out=C[1:, 0:3])
                np.cumsum(p.coupling_raw * dt, axis=0, out=C[1:, 3:6])
                C[:, 6 + j] = dt * np.arange(p.data.n + 1)
                a = p.win_start[r]
                # omega[i] = omega[a] + sum_{a <= m < i} acc[m] dt
                Zw = C[r] - C[a]
                if kind == "oe":
                    # the start value of each window is a free parameter, eliminated by
                    # removing the window means (a measured start value carries gyro noise
                    # that the feedback has put into the inputs: a bias)
                    Yw = p.data.rates_rad_s[r].copy()
                    # rows are in time order, so each window is a contiguous block of rows
                    starts = np.flatnonzero(np.r_[True, a[1:] != a[:-1]])
                    cnt = np.diff(np.r_[starts, a.size])
                    for M in (Yw, Zw):
                        means = np.add.reduceat(M, starts, axis=0) / cnt[:, None]
                        M -= np.repeat(means, cnt, axis=0)
                    Ys.append(Yw)
                else:                       # "oe_ic": from the low-passed measured start
                    Ys.append(p.data.rates_rad_s[r] - p.rates_ic[a])
                Zs.append(Zw)
        out = (np.concatenate(Ys), np.concatenate(Zs))
        if len(self._sys_cache) > 8:
            self._sys_cache.clear()
        self._sys_cache[key] = out
        return out

    def reduced(self, tau_m_s: float, delay_s: float, kind: str
                ) -> tuple[np.ndarray, np.ndarray]:
        """The system the estimator minimises: ``Q'Y, Q'Z`` for instrumented EE, else Y, Z."""
        if kind == "ee" and self.Q is not None:
            # only the three input columns depend on (tau_m, delay): project the rest once,
            # and at another (tau_m, delay) gather only those columns (not all of Z and Y)
            st = self._red_static
            if st is None or st[0] is not self.Q:
                Y, Z = self.system_all(tau_m_s, delay_s, kind)
                st = (self.Q, self.Q.T @ Y, self.Q.T @ Z[:, 3:])
                self._red_static = st
            QZ = np.empty((self.Q.shape[1], 3 + st[2].shape[1]))
            QZ[:, :3] = self.Q.T @ self._inputs_ee(tau_m_s, delay_s)
            QZ[:, 3:] = st[2]
            return st[1], QZ
        return self.system_all(tau_m_s, delay_s, kind)

    def _inputs_ee(self, tau_m_s: float, delay_s: float) -> np.ndarray:
        """``Z[:, 0:3]`` of ``system_all(tau_m_s, delay_s, "ee")`` (n, 3), C-contiguous: the
        actual inputs at the used rows of every flight (the same values; the projection
        ``Q' Z[:, :3]`` gives the same bits with either layout, BLAS at one thread)."""
        uas = self.u_act(tau_m_s, delay_s, filtered=True)
        return np.concatenate([uas[j][p.rows] for j, p in enumerate(self.pieces)])

    def system(self, k: int, tau_m_s: float, delay_s: float, kind: str
               ) -> tuple[np.ndarray, np.ndarray]:
        """``y`` (n,) and ``A`` (n, n_theta) of channel k, residual ``y - A theta``."""
        Y, Z = self.system_all(tau_m_s, delay_s, kind)
        return Y[:, k], Z[:, self.cols(k)]


def _lp(x: np.ndarray, fs: float, config: IdentificationConfig) -> np.ndarray:
    if config.cutoff_hz is None:
        return x
    return lowpass(x, fs, config.cutoff_hz, config.filter_order)


def _coupling(w: np.ndarray) -> np.ndarray:
    p, q, r = w[:, 0], w[:, 1], w[:, 2]
    return np.column_stack([q * r, p * r, p * q])


def _window_starts(n: int, rows: np.ndarray, n_w: int) -> np.ndarray:
    ws = np.full(n, -1, dtype=np.int64)
    used = np.zeros(n, bool)
    used[rows] = True
    for a, b in runs(used):
        starts = list(range(a, b, n_w))
        if len(starts) > 1 and b - starts[-1] < n_w // 2:
            starts.pop()
        for i, s in enumerate(starts):
            e = starts[i + 1] if i + 1 < len(starts) else b
            ws[s:e] = s
    return ws


def _orthonormal_basis(W: np.ndarray) -> np.ndarray:
    """An orthonormal basis (n, r) of the columns of W (n, m), n >> m.

    From the eigen-decomposition of the (column-scaled) Gram matrix: O(n m^2) and a single
    pass over W, several times faster than a Householder QR of a tall matrix; directions
    with eigenvalues below 1e-10 of the largest are dropped.
    """
    norms = np.sqrt(np.einsum("ij,ij->j", W, W))
    Ws = W / np.where(norms > 0, norms, 1.0)
    evals, evecs = np.linalg.eigh(Ws.T @ Ws)
    keep = evals > 1e-10 * max(float(evals.max()), 1e-300)
    return Ws @ (evecs[:, keep] / np.sqrt(evals[keep]))


#: signal kept on either side of a flight's used samples (s): the filters' and the actuator
#: model's start transients die out within it (a 0.09 s lag: e^-110; the search's bound 0.5 s:
#: e^-20), so the fit is that of the whole flight to rounding: bit for bit when only the
#: tail is cut, 2e-11 relative with 30 s cut before take-off (docs/identification.md, Speed)
_CROP_MARGIN_S = 10.0


def _cropped(data: ChannelData, mask: np.ndarray) -> tuple[ChannelData, np.ndarray]:
    """The flight from ``_CROP_MARGIN_S`` before its first used sample to as long after its
    last: a 10-minute log whose vehicle sits on the ground for most of it (the benchmarks'
    ten-minute excitation flight: 78 s airborne) is not filtered over its grounded part at
    every (tau_m, delay) the search tries."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return data, mask
    m = int(round(_CROP_MARGIN_S / data.dt_s))
    lo, hi = max(int(idx[0]) - m, 0), min(int(idx[-1]) + 1 + m, data.n)
    if lo == 0 and hi == data.n:
        return data, mask
    return data.slice(slice(lo, hi)), mask[lo:hi]


def _excitation_where_known(data: ChannelData, config: IdentificationConfig) -> ChannelData:
    """``data`` with its logged excitation zeroed on the saturated samples.

    ``u - u_pd - u_sc`` is the external signal only where the mixer passed the demand
    through: on a sample with a rotor at its limit the logged (applied) u differs from the
    demand by a correction the mixer computed from the state, which carries the disturbance
    into the instrument (hard seed 10: the yaw excitation wrong on every saturated sample,
    roll's and pitch's on those with rotors at both limits). Zero there is the signal's
    known part only: the instrument stays a function of the external input and of where
    the rotors saturated.
    """
    if data.excitation_n is None:
        return data
    sat = saturation_mask(data, config.saturation_margin)
    if not sat.any():
        return data
    return replace(data, excitation_n=np.where(sat[:, None], 0.0, data.excitation_n))


def build_design(flights: list[tuple[ChannelData, np.ndarray]],
                 config: IdentificationConfig, *, instruments: bool = True) -> AttitudeDesign:
    """Prepare each flight once (filters run over the whole flight: no edge transients).

    Parameters
    ----------
    flights : list of (ChannelData, mask)
        Each flight with its boolean mask (N,) of samples to use.
    instruments : bool
        Build the equation-error instruments (not needed for prediction only).
    """
    pieces = []
    for data, mask in flights:
        data, mask = _cropped(data, mask)
        data = _excitation_where_known(data, config)
        fs = 1.0 / data.dt_s
        rates = np.where(np.isfinite(data.rates_rad_s), data.rates_rad_s, 0.0)
        craw = _coupling(rates)
        rows = np.nonzero(mask)[0]
        if config.cutoff_hz is None:
            rows = rows[rows < data.n - 1]       # the forward difference needs sample i + 1
            acc = np.empty_like(rates)
            acc[:-1] = (rates[1:] - rates[:-1]) / data.dt_s
            acc[-1] = acc[-2]
            coup = craw
        else:
            rlp = lowpass(rates, fs, config.cutoff_hz, config.filter_order)
            acc = differentiate(rlp, data.dt_s)
            coup = lowpass(craw, fs, config.cutoff_hz, config.filter_order)
        ic = lowpass(rates, fs, min(15.0, 0.3 * fs), 2)
        n_w = max(2, int(round(config.oe_window_s * fs)))
        fsel = config.selection_cutoff_hz
        pieces.append(_FlightPiece(data=data, rows=rows, rates_ic=ic, accel=acc, coupling=coup,
                                   coupling_raw=craw,
                                   win_start=_window_starts(data.n, rows, n_w),
                                   accel_sel=lowpass(acc, fs, fsel, config.filter_order),
                                   coupling_sel=lowpass(craw, fs, fsel, config.filter_order)))
    design = AttitudeDesign(pieces=pieces, config=config)
    if instruments and design.n_rows > 0:
        design.mode = instrument_mode(pieces, config)
        _attach_instruments(design)
    return design


def instrument_mode(pieces: list[_FlightPiece], config: IdentificationConfig) -> str:
    """Which instruments the flights allow (``IdentificationConfig.instruments``)."""
    have_exc = all(p.data.excitation_n is not None for p in pieces)
    have_ref = all(p.data.reference is not None for p in pieces)
    want = config.instruments
    if want == "excitation" and have_exc:
        return "excitation"
    if want == "setpoint" and have_ref:
        return "setpoint"
    if want == "lagged":
        return "lagged"
    if have_exc and excitation_rms(pieces).max() > config.min_excitation_n:
        return "excitation"
    return "setpoint" if have_ref else "lagged"


def excitation_rms(pieces: list[_FlightPiece]) -> np.ndarray:
    """RMS (N) of the logged external input ``u - u_pd - u_sc`` per channel over the rows."""
    xs = [p.data.excitation_n[p.rows] for p in pieces if p.data.excitation_n is not None]
    if not xs or sum(x.shape[0] for x in xs) == 0:
        return np.zeros(3)
    x = np.concatenate(xs)
    return np.sqrt(np.mean((x - x.mean(axis=0)) ** 2, axis=0))


def _attach_instruments(design: AttitudeDesign) -> None:
    """The instrument basis Q (and Qx, the included exogenous columns) of ``design.mode``."""
    cfg = design.config
    if design.mode == "lagged" and not cfg.instrument_lags:
        design.Q = design.Qx = None             # ordinary least squares
        return
    nf = len(design.pieces)
    Ws, Xs = [], []
    for j, p in enumerate(design.pieces):
        r = p.rows
        ind = np.zeros((r.size, nf))
        ind[:, j] = 1.0
        if design.mode == "excitation":
            sig = p.data.excitation_n
            assert sig is not None
            cols = [sig[np.clip(r - int(l), 0, None)] for l in cfg.excitation_lags]
            exo = [p.coupling[r], ind]
        elif design.mode == "setpoint":
            ref = p.data.reference
            assert ref is not None
            ref = ref - ref[r].mean(axis=0)
            cols = [ref[np.clip(r - int(l), 0, None)] for l in cfg.reference_lags]
            exo = [p.coupling[r], ind]
        else:
            lags = tuple(int(l) for l in cfg.instrument_lags)
            cols = [p.data.u_cmd[np.clip(r - l, 0, None), :3] for l in lags]
            cols.append(p.coupling_raw[np.clip(r - lags[0], 0, None)])
            exo = [ind]
        Ws.append(np.hstack(cols + exo))
        Xs.append(np.hstack(exo))
    W = np.vstack(Ws)
    W = W[:, np.any(W != 0, axis=0)]
    design.Q = _orthonormal_basis(W)
    X = np.vstack(Xs)
    design.Qx = _orthonormal_basis(X[:, np.any(X != 0, axis=0)])


def coloured_rms(design: AttitudeDesign, fit: AttitudeFit, cutoff_hz: float = 3.0
                 ) -> dict[int, float]:
    """RMS (rad/s^2) of each channel's equation-error residual below ``cutoff_hz``.

    The forward difference of white gyro noise has almost no power there; what is left is
    the coloured angular acceleration the model does not explain (turbulence, prop-wash),
    the very thing that makes lagged commands invalid instruments.
    """
    out = {}
    for k in design.channels:
        tau, dl = fit.actuator_of(k)
        y, A = design.system(k, tau, dl, "ee")
        e = y - A @ fit.theta[k]
        parts = [lowpass(e[s], 1.0 / design.pieces[0].data.dt_s, cutoff_hz, 2)
                 for s in _flight_slices(design) if s.stop - s.start > 50]
        out[k] = float(np.sqrt(np.mean(np.concatenate(parts) ** 2))) if parts else float("nan")
    return out


def instrument_strength(design: AttitudeDesign, tau_m_s: float, delay_s: float
                        ) -> dict[int, tuple[float, float]]:
    """First stage of each channel's own input: (partial R^2, effective F).

    The actual input u_k,act is projected on the instruments after the included exogenous
    columns (coupling, trims) are partialled out; F uses the effective sample count
    ``n / l_c`` with ``l_c`` the first-stage residual's integrated autocorrelation time:
    serially correlated rows are not independent evidence. Weak instruments (F below ~10) bias IV towards least squares and
    make its interval too narrow.
    """
    out: dict[int, tuple[float, float]] = {}
    if design.Q is None:
        return {k: (float("nan"), float("nan")) for k in design.channels}
    _, Z = design.system_all(tau_m_s, delay_s, "ee")
    Q, Qx = design.Q, design.Qx
    m_ex = Q.shape[1] - (0 if Qx is None else Qx.shape[1])
    for k in design.channels:
        u = Z[:, k]
        a = Q.T @ u
        ax = Qx.T @ u if Qx is not None else np.zeros(0)
        tot = float(u @ u - ax @ ax)
        expl = float(a @ a - ax @ ax)
        if tot <= 0 or m_ex <= 0:
            out[k] = (0.0, 0.0)
            continue
        r2 = min(max(expl / tot, 0.0), 1.0)
        resid = u - Q @ a
        n_eff = u.size / _correlation_time(resid)
        f = (r2 / m_ex) / max((1.0 - r2) / max(n_eff - m_ex, 1.0), 1e-300)
        out[k] = (r2, float(f))
    return out


@dataclass(frozen=True)
class AttitudeFit:
    """Parameters of the attitude channels and their covariance.

    ``theta[k]`` is ``[b_k, e_k1, e_k2, c_k, d_k1 .. d_kF]`` for channel k, ``cov[k]`` its
    Newey-West covariance, ``cov_naive[k]`` the white-residual bound. ``tau_m_s``/``delay_s``
    are shared; ``full_cov`` is the covariance of ``[tau_m, delay, theta_0, theta_1, ..]`` in
    the order of ``full_names``.
    """

    method: str
    tau_m_s: float
    delay_s: float
    theta: dict[int, np.ndarray]
    cov: dict[int, np.ndarray]
    cov_naive: dict[int, np.ndarray]
    full_cov: np.ndarray
    full_names: list[str]
    hac_bandwidth: int
    residual_rms: dict[int, float]
    success: bool = True
    message: str = ""
    grid_cost: np.ndarray | None = None
    n_rows: int = 0
    mode: str = "lagged"
    #: per channel: (partial R^2, effective first-stage F) of its own input on the instruments
    strength: dict[int, tuple[float, float]] = field(default_factory=dict)
    #: per channel (IV): its own (tau_m, delay) and their 2x2 covariance; each channel's
    #: torque comes from its own rotor pair (roll 2 and 4, pitch 1 and 3, yaw all four), whose
    #: lags differ from rotor to rotor. ``tau_m_s``/``delay_s`` are then the mean of roll's and
    #: pitch's (all four rotors).
    channel_actuator: dict[int, tuple[float, float]] = field(default_factory=dict)
    channel_actuator_cov: dict[int, np.ndarray] = field(default_factory=dict)

    def actuator_of(self, k: int) -> tuple[float, float]:
        """(tau_m, delay) s of channel k's equation."""
        return self.channel_actuator.get(k, (self.tau_m_s, self.delay_s))

    @property
    def actuator_cov(self) -> np.ndarray:
        return self.full_cov[:2, :2]


def _flight_slices(design: AttitudeDesign) -> list[slice]:
    """Row slices of the contiguous runs, in the order the rows are stacked."""
    out, start = [], 0
    for p in design.pieces:
        used = np.zeros(p.data.n, bool)
        used[p.rows] = True
        for a, b in runs(used):
            out.append(slice(start, start + (b - a)))
            start += b - a
    return out


def _pack(design: AttitudeDesign, tau: float, dl: float, theta: dict[int, np.ndarray]
          ) -> np.ndarray:
    return np.concatenate([[tau, dl]] + [theta[k] for k in design.channels])


def _unpack(design: AttitudeDesign, x: np.ndarray) -> tuple[float, float, dict[int, np.ndarray]]:
    m = design.n_theta
    th = {k: x[2 + i * m: 2 + (i + 1) * m] for i, k in enumerate(design.channels)}
    return float(x[0]), float(x[1]), th


def _solve_linear(design: AttitudeDesign, tau: float, dl: float, kind: str
                  ) -> dict[int, np.ndarray]:
    Y, Z = design.reduced(tau, dl, kind)
    return {k: np.linalg.lstsq(Z[:, design.cols(k)], Y[:, k], rcond=None)[0]
            for k in design.channels}


class _Fixed(Exception):
    """Internal: skip the outer optimisation (tau_m, delay fixed)."""


def _weighted_solve(y: np.ndarray, A: np.ndarray, w: np.ndarray | None) -> np.ndarray:
    if w is None:
        AtA, Aty = A.T @ A, A.T @ y
    else:
        Aw = A * w[:, None]
        AtA, Aty = Aw.T @ A, Aw.T @ y
    return np.linalg.lstsq(AtA, Aty, rcond=None)[0]


def _robust_weights(r: np.ndarray, loss: str, f_scale: float) -> np.ndarray | None:
    """IRLS weights rho'(z) of least_squares' losses, z = (r / f_scale)^2."""
    if loss == "linear":
        return None
    z = (r / f_scale) ** 2
    if loss == "soft_l1":
        return 1.0 / np.sqrt(1.0 + z)
    if loss == "huber":
        return np.where(z <= 1.0, 1.0, 1.0 / np.sqrt(np.maximum(z, 1e-300)))
    if loss == "cauchy":
        return 1.0 / (1.0 + z)
    return 1.0 / (1.0 + z ** 2)   # arctan


def _fit(design: AttitudeDesign, kind: str, x0: np.ndarray, loss: str, max_nfev: int,
         method: str, optimize_actuator: bool = True, covariance: bool = True) -> AttitudeFit:
    """Variable projection over (tau_m, delay); theta by (re)weighted least squares.

    The outer problem has two unknowns, so ``scipy.optimize.least_squares`` (with the robust
    ``loss``) works on the projected residual; the inner linear parameters are the
    (iteratively reweighted, for a robust loss) least-squares solution, on the
    instrument-projected system for EE (two-stage least squares). The covariance is the
    Newey-West sandwich on the (projected) Jacobian ``G = P [dr/dtau_m, dr/dT, -A]`` and the
    structural residual.
    """
    chans = design.channels
    m = design.n_theta
    f_scale = 2.0
    tau0, dl0, th0 = _unpack(design, x0)
    scale = {}
    Y0, Z0 = design.reduced(tau0, dl0, kind)
    for k in chans:
        rr = Y0[:, k] - Z0[:, design.cols(k)] @ th0[k]
        rms = float(np.sqrt(np.mean(rr ** 2)))
        scale[k] = rms if rms > 0 else 1.0

    def inner(tau: float, dl: float) -> tuple[dict[int, np.ndarray], np.ndarray]:
        Y, Z = design.reduced(tau, dl, kind)
        th, res = {}, []
        for k in chans:
            c = design.cols(k)
            y, A = Y[:, k], Z[:, c]
            t_k = _weighted_solve(y, A, None)
            for _ in range(3 if loss != "linear" else 0):
                w = _robust_weights((y - A @ t_k) / scale[k], loss, f_scale)
                t_k = _weighted_solve(y, A, w)
            th[k] = t_k
            res.append((y - A @ t_k) / scale[k])
        return th, np.concatenate(res)

    def outer(z: np.ndarray) -> np.ndarray:
        return inner(max(float(z[0]), 0.0), max(float(z[1]), 0.0))[1]

    from scipy.optimize import least_squares  # loaded on first use (0.4 s at import)

    z0 = np.clip(np.array([tau0, dl0]), 0.0, 0.5)
    try:
        if not optimize_actuator:
            raise _Fixed
        res = least_squares(outer, z0, bounds=([0.0, 0.0], [0.5, 0.5]), loss=loss,
                            f_scale=f_scale, x_scale=[0.01, 0.01], diff_step=1e-3,
                            max_nfev=max_nfev, method="trf")
        z, ok, msg = res.x, bool(res.status > 0), str(res.message)
    except _Fixed:
        z, ok, msg = z0, True, "tau_m and delay given"
    except (ValueError, np.linalg.LinAlgError) as exc:  # pragma: no cover - defensive
        z, ok, msg = z0, False, f"{method} failed: {exc}"
    tau, dl = float(z[0]), float(z[1])
    th, _ = inner(tau, dl)
    names = ["tau_m", "delay"] + [nm for k in chans for nm in param_names(k, design.n_flights)]
    if not covariance:       # a candidate only: its (tau_m, delay) and theta
        nan = np.full((m, m), np.nan)
        return AttitudeFit(method=method, tau_m_s=tau, delay_s=dl, theta=th,
                           cov={k: nan for k in chans}, cov_naive={k: nan for k in chans},
                           full_cov=np.full((len(names),) * 2, np.nan), full_names=names,
                           hac_bandwidth=0, residual_rms={k: np.nan for k in chans},
                           success=ok, message=msg, n_rows=design.n_rows)
    return _fit_with_covariance(design, kind, tau, dl, th, scale, loss, f_scale, method, ok,
                                msg)


def _fit_with_covariance(design: AttitudeDesign, kind: str, tau: float, dl: float,
                         th: dict[int, np.ndarray], scale: dict[int, float], loss: str,
                         f_scale: float, method: str, ok: bool, msg: str) -> AttitudeFit:
    """The fit at (tau, dl, theta) with its Newey-West sandwich on the (projected) Jacobian
    ``G = P [dr/dtau_m, dr/dT, -A]`` and the structural residual (``_fit``)."""
    cfg = design.config
    chans = design.channels
    m = design.n_theta
    # structural residuals and their Jacobian at the solution (full rows, unprojected)
    Y, Z = design.system_all(tau, dl, kind)
    e = np.concatenate([(Y[:, k] - Z[:, design.cols(k)] @ th[k]) / scale[k] for k in chans])
    n = e.size
    nrow = n // len(chans)
    J = np.zeros((n, 2 + m * len(chans)))
    for i, k in enumerate(chans):
        J[i * nrow:(i + 1) * nrow, 2 + i * m: 2 + (i + 1) * m] = -Z[:, design.cols(k)] / scale[k]
    for i in range(2):
        h = 1e-4
        zz = [tau, dl]
        zz[i] += h
        Yp, Zp = design.system_all(zz[0], zz[1], kind)
        ep = np.concatenate([(Yp[:, k] - Zp[:, design.cols(k)] @ th[k]) / scale[k]
                             for k in chans])
        J[:, i] = (ep - e) / h
    if kind == "ee" and design.Q is not None:
        Q = design.Q
        G = np.vstack([Q @ (Q.T @ J[i * nrow:(i + 1) * nrow]) for i in range(len(chans))])
    else:
        G = J
    base = _flight_slices(design)
    slices = [slice(s.start + i * nrow, s.stop + i * nrow) for i in range(len(chans))
              for s in base]
    if cfg.hac_bandwidth is not None:
        bw = cfg.hac_bandwidth
    elif kind == "ee" and design.consistent:
        bw = max(_score_bandwidth(G[i * nrow:(i + 1) * nrow, 2 + i * m] * e[i * nrow:(i + 1) * nrow])
                 for i in range(len(chans)))
    else:
        bw = max(choose_bandwidth(e[i * nrow:(i + 1) * nrow]) for i in range(len(chans)))
    wts = _robust_weights(e, loss, f_scale)
    ew = e if wts is None else e * wts       # the robust score is rho'(r) r
    cov_s, _ = hac_covariance(G, ew, bw, slices)
    covn_s = naive_covariance(G, ew)
    cov, covn, res_rms = {}, {}, {}
    for i, k in enumerate(chans):
        sl = slice(2 + i * m, 2 + (i + 1) * m)
        cov[k] = cov_s[sl, sl]
        covn[k] = covn_s[sl, sl]
        res_rms[k] = float(np.sqrt(np.mean(e[i * nrow:(i + 1) * nrow] ** 2)) * scale[k])
    names = ["tau_m", "delay"] + [nm for k in chans for nm in param_names(k, design.n_flights)]
    return AttitudeFit(method=method, tau_m_s=tau, delay_s=dl, theta=th, cov=cov,
                       cov_naive=covn, full_cov=cov_s, full_names=names, hac_bandwidth=int(bw),
                       residual_rms=res_rms, success=ok, message=msg, n_rows=design.n_rows)


def _correlation_time(x: np.ndarray, max_lag: int = 2000) -> float:
    """Integrated autocorrelation time ``1 + 2 sum_l rho_l`` (samples), summed up to the
    first lag where rho falls below 0.05; at least 1."""
    x = np.asarray(x, float) - float(np.mean(x))
    n = x.size
    if n < 8:
        return 1.0
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    f = np.fft.rfft(x, nfft)
    acf = np.fft.irfft(f * np.conj(f), nfft)[: min(max_lag, n // 4) + 1]
    if acf[0] <= 0:
        return 1.0
    acf = acf / acf[0]
    below = np.nonzero(acf < 0.05)[0]
    stop = int(below[0]) if below.size else acf.size
    return float(max(1.0 + 2.0 * acf[1:stop].sum(), 1.0))


def _score_bandwidth(score: np.ndarray) -> int:
    """Newey-West window (samples) for an IV score series ``z_hat_t e_t``.

    The equation error of a differenced gyro is a negatively correlated MA(1) (the gyro
    noise) plus, in real air, a slowly correlated turbulence; the first hides the second
    from the autocorrelation rule. The window is the larger of the rule on the scores and
    on their 10-sample moving sums (which cancel the MA(1) part and show the slow one).
    """
    k = 10
    c = np.cumsum(np.concatenate([[0.0], score]))
    ms = c[k:] - c[:-k]
    return int(max(choose_bandwidth(score), choose_bandwidth(ms) + k))


def _projected_cost(design: AttitudeDesign, tau: float, dl: float, yss: dict[int, float],
                    mode: str) -> float:
    """Sum over channels of ||P_Q (y - A theta)||^2 / ||P_Q y||^2 on ``design.reduced(tau, dl,
    mode)``: ``"ee"`` is the instrumented criterion (theta_IV), ``"sel"`` the selection grid's."""
    Y, Z = design.reduced(tau, dl, mode)
    c = 0.0
    for k in design.channels:
        A = Z[:, design.cols(k)]
        r = Y[:, k] - A @ np.linalg.lstsq(A, Y[:, k], rcond=None)[0]
        c += float(r @ r) / yss[k]
    return c


def _thinned(design: AttitudeDesign, max_rows: int) -> AttitudeDesign:
    """The most excited stretch of each flight, about ``max_rows`` rows in all.

    Choosing (tau_m, delay) needs a few minutes of excited data, not a whole long log; taking
    a *contiguous* stretch (with 2 s of margin for the filters) also shortens the signals the
    actuator model and the low-pass run over, which is where the time goes.
    """
    if design.n_rows <= max_rows:
        return design
    total = design.n_rows
    pieces = []
    for p in design.pieces:
        n = p.data.n
        L = max(int(max_rows * p.rows.size / total), min(p.rows.size, 500))
        used = np.zeros(n)
        used[p.rows] = 1.0
        u = p.data.u_cmd[:, :3]
        score = used * np.sum((u - u.mean(axis=0)) ** 2 / (u.var(axis=0) + 1e-30), axis=1)
        cs = np.concatenate([[0.0], np.cumsum(score)])
        L = min(L, n)
        a = int(np.argmax(cs[L:] - cs[:-L])) if n > L else 0
        margin = int(round(2.0 / p.data.dt_s))
        lo, hi = max(a - margin, 0), min(a + L + margin, n)
        sl = slice(lo, hi)
        rows = p.rows[(p.rows >= a) & (p.rows < a + L)] - lo
        ws = p.win_start[sl] - lo
        pieces.append(replace(
            p, data=p.data.slice(sl), rows=rows, rates_ic=p.rates_ic[sl], accel=p.accel[sl],
            coupling=p.coupling[sl], coupling_raw=p.coupling_raw[sl],
            win_start=np.where(p.win_start[sl] >= 0, ws, -1),
            accel_sel=None if p.accel_sel is None else p.accel_sel[sl],
            coupling_sel=None if p.coupling_sel is None else p.coupling_sel[sl]))
    out = AttitudeDesign(pieces=pieces, config=design.config, channels=design.channels,
                         mode=design.mode, trim_gain=design.trim_gain)
    if design.Q is not None:
        _attach_instruments(out)
    return out


def fit_output_error(design: AttitudeDesign, start: AttitudeFit) -> AttitudeFit:
    """Refine ``start`` by output error on the windowed rate simulation (module docstring)."""
    x0 = _pack(design, start.tau_m_s, start.delay_s, start.theta)
    fit = _fit(design, "oe", x0, design.config.loss, 40, "output_error")
    return replace(fit, grid_cost=start.grid_cost)


def fit_at(design: AttitudeDesign, tau_m_s: float, delay_s: float, method: str
           ) -> AttitudeFit:
    """theta (and covariance) at a given (tau_m, delay), by ``method``
    (``"equation_error"`` or ``"output_error"``)."""
    kind = "ee" if method == "equation_error" else "oe"
    x0 = _pack(design, tau_m_s, delay_s, _solve_linear(design, tau_m_s, delay_s, kind))
    loss = "linear" if kind == "ee" else design.config.loss
    return _fit(design, kind, x0, loss, 0, method, optimize_actuator=False)


def predict(design: AttitudeDesign, fit: AttitudeFit, k: int, kind: str
            ) -> tuple[np.ndarray, np.ndarray]:
    """Measured and predicted output of channel k on ``design``'s rows.

    ``kind="ee"``: angular acceleration (rad/s^2); ``"sel"``: the same low-passed at
    ``selection_cutoff_hz`` (what the model can be judged on: the forward difference of a
    gyro is mostly noise above it); ``"oe"``: rate simulated over the OE windows (rad/s). Trims of flights the fit did not see are the mean of its trims.
    """
    tau, dl = fit.actuator_of(k)
    y, A = design.system(k, tau, dl, "oe_ic" if kind == "oe" else kind)
    th = fit.theta[k]
    if th.size != A.shape[1]:
        th = np.concatenate([th[:N_FIXED], np.full(A.shape[1] - N_FIXED, th[N_FIXED:].mean())])
    if kind == "oe":
        # y holds omega - omega_ic; give back the rates themselves
        ic = np.concatenate([p.rates_ic[p.win_start[p.rows], k] for p in design.pieces])
        return y + ic, A @ th + ic
    return y, A @ th

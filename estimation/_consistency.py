"""Consistency and accuracy: NIS per sensor, NEES and RMS errors against ground truth."""

from __future__ import annotations

import numpy as np
import pandas as pd

from taqs.estimation._config import chi2_ppf
from taqs.estimation._result import (
    AccuracySummary, InnovationTrace, NeesSummary, SensorConsistency, StateTrajectory,
)
from taqs.flightlog import STATE_KINEMATIC_COLUMNS
from taqs.rotation import quaternion_from_euler_zyx

__all__ = [
    "NeesAccumulator",
    "TruthInterpolant",
    "accuracy_against_truth",
    "nees_against_truth",
    "nees_summary",
    "nees_values",
    "sensor_consistency",
    "truth_on_time_base",
]

#: pseudo-measurements (constraints while landed; the rotor-drag model, whose sigma is raised
#: for its time-correlated residuals so its NIS sits low by construction; EKF2's fake position
#: without horizontal aiding), not sensors
PSEUDO_SENSORS = ("zupt", "level", "drag", "fake_position")

TRUTH_COLUMNS = STATE_KINEMATIC_COLUMNS[:9]  # position, velocity, Euler


def sensor_consistency(trace: InnovationTrace, skipped: dict[str, int]) -> SensorConsistency:
    """Counts and NIS statistics of one sensor's :class:`InnovationTrace`."""
    used = (trace.status == 0) | (trace.status == 3)
    nis = trace.nis[used]
    lo, hi = trace.bounds
    return SensorConsistency(
        sensor=trace.sensor, dof=trace.dof, n_events=int(trace.status.size),
        n_used=int(used.sum()), n_rejected=int((trace.status == 1).sum()),
        n_forced=int((trace.status == 3).sum()), n_out_of_range=int((trace.status == 2).sum()),
        skipped=dict(skipped), nis_mean=float(nis.mean()) if nis.size else float("nan"),
        within_bounds=float(((nis >= lo) & (nis <= hi)).mean()) if nis.size else float("nan"),
        bounds=trace.bounds, pseudo=trace.sensor in PSEUDO_SENSORS)


def truth_on_time_base(truth: pd.DataFrame, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ground truth (``TRUTH_COLUMNS``) interpolated to ``t_s``: (N, 9) and a validity mask.

    Yaw is unwrapped before interpolating. Each column is interpolated over its own finite
    samples (a reference such as PX4's estimate can lack position for a while and still carry
    attitude: dropping whole rows would interpolate the attitude across the gap). Samples
    outside the span of the rows where every column is finite are invalid; a column with no
    finite sample is NaN.
    """
    return TruthInterpolant(truth)(t_s)


class _Unwrapped:
    """``np.unwrap(p)`` without its copy of ``p``: the correction ``np.unwrap`` adds is a
    cumulative sum that changes only at the wraps, so it is kept as its steps (index, value),
    and rows are rebuilt as ``p + correction``: the same operation, the same bits."""

    def __init__(self, p: np.ndarray) -> None:
        self.p = p
        if p.size < 2:
            self.at, self.value = np.zeros(1, np.int64), np.zeros(1)
            return
        corr = np.concatenate([[0.0], np.cumsum(_phase_correction(p))])
        step = np.flatnonzero(np.diff(corr) != 0.0) + 1
        self.at = np.concatenate([[0], step]).astype(np.int64)
        self.value = corr[self.at]

    def rows(self, lo: int, hi: int) -> np.ndarray:
        """Rows ``lo:hi`` of ``np.unwrap(p)``."""
        idx = np.arange(lo, hi)
        c = self.value[np.searchsorted(self.at, idx, side="right") - 1]
        return self.p[lo:hi] + c


def _phase_correction(p: np.ndarray) -> np.ndarray:
    """``np.unwrap``'s per-step correction of ``p`` (period 2 pi, discont pi), as it computes it."""
    dd = np.diff(p)
    ddmod = np.mod(dd + np.pi, 2 * np.pi) - np.pi
    ddmod[(ddmod == -np.pi) & (dd > 0)] = np.pi
    ph_correct = ddmod - dd
    ph_correct[np.abs(dd) < np.pi] = 0
    return ph_correct


def _bracket(tt: np.ndarray, t_s: np.ndarray) -> tuple[np.ndarray, int, int]:
    """``(tt, lo, hi)``: the rows of ``tt`` that bracket every ``t_s`` (np.interp on
    ``tt[lo:hi]`` is np.interp on ``tt``)."""
    if t_s.size == 0:
        return tt, 0, min(tt.size, 1)
    lo = max(int(np.searchsorted(tt, t_s.min(), side="right")) - 1, 0)
    hi = min(int(np.searchsorted(tt, t_s.max(), side="left")) + 1, tt.size)
    return tt, lo, max(hi, lo + 1)


class TruthInterpolant:
    """:func:`truth_on_time_base` prepared once (yaw unwrapped, finite samples per column), to
    be evaluated on pieces of a time base: each sample's value does not depend on the piece."""

    def __init__(self, truth: pd.DataFrame) -> None:
        # the table's own arrays where they are whole (views of its float64 block: no (N, 9)
        # copy of a truth at the IMU rate); copies only of columns with gaps, and of the yaw
        tt_all = truth.index.to_numpy(dtype=float)
        raw = [truth[c].to_numpy(dtype=float) for c in TRUTH_COLUMNS]
        ok = np.ones(tt_all.size, bool)
        for a in raw:
            ok &= np.isfinite(a)
        rows = np.flatnonzero(ok)
        self.span_s = (float(tt_all[rows[0]]), float(tt_all[rows[-1]])) if rows.size else None
        del ok, rows
        tt_fin = np.isfinite(tt_all)
        self.columns: list[tuple[np.ndarray, np.ndarray] | None] = []
        shared: tuple[np.ndarray, np.ndarray] | None = None
        for i, a in enumerate(raw):
            fin = np.isfinite(a) & tt_fin
            if not fin.any():
                self.columns.append(None)
                continue
            whole = bool(fin.all())
            col = a if whole else a[fin]
            if i == 8:
                col = _Unwrapped(col)
            # columns finite on the same rows share one time array (the usual truth table)
            if shared is None or not np.array_equal(shared[0], fin):
                shared = (fin, tt_all if whole else tt_all[fin])
            self.columns.append((shared[1], col))

    def __call__(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(truth (N, 9), valid (N,))`` at ``t_s`` (s)."""
        out = np.full((t_s.size, 9), np.nan)
        for i, c in enumerate(self.columns):
            if c is None:
                continue
            if isinstance(c[1], _Unwrapped):  # only the rows around t_s, unwrapped
                tt, lo, hi = _bracket(c[0], t_s)
                out[:, i] = np.interp(t_s, tt[lo:hi], c[1].rows(lo, hi))
            else:
                out[:, i] = np.interp(t_s, c[0], c[1])
        return out, self.valid(t_s)

    def valid(self, t_s: np.ndarray) -> np.ndarray:
        """(N,) whether ``t_s`` lies in the span of the rows where every column is finite."""
        if self.span_s is None:
            return np.zeros(t_s.size, bool)
        return (t_s >= self.span_s[0]) & (t_s <= self.span_s[1])


def _errors(traj: StateTrajectory, truth: np.ndarray) -> np.ndarray:
    """Error states (N, 9): truth (-) estimate for position, velocity, attitude (body side)."""
    return _errors_of(traj.position_m_W, traj.velocity_m_s_W, traj.quaternion_WB, truth)


def _errors_of(position_m_W: np.ndarray, velocity_m_s_W: np.ndarray, quaternion_WB: np.ndarray,
               truth: np.ndarray) -> np.ndarray:
    """``difference(x_truth, x_estimate)[E_NAV]`` (N, 9) for every row, vectorised: the same
    operations in the same order as :func:`estimation._models.difference` (the same bits)."""
    n = position_m_W.shape[0]
    d = np.empty((n, 9))
    d[:, 0:3] = truth[:, 0:3] - np.asarray(position_m_W, np.float64)
    d[:, 3:6] = truth[:, 3:6] - np.asarray(velocity_m_s_W, np.float64)
    qt = quaternion_from_euler_zyx(truth[:, 6:9])
    qe = np.asarray(quaternion_WB, np.float64)
    a0, a1, a2, a3 = qe[:, 0], -qe[:, 1], -qe[:, 2], -qe[:, 3]  # the estimate's conjugate
    b0, b1, b2, b3 = qt[:, 0], qt[:, 1], qt[:, 2], qt[:, 3]
    w = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    v = np.stack([a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                  a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
                  a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0], axis=1)
    sgn = np.where(w < 0.0, -1.0, 1.0)
    w = np.abs(w)
    nv = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2])
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(nv < 1e-8, 2.0 / w, 2.0 * np.arctan2(nv, w) / nv)
    d[:, 6:9] = (sgn * k)[:, None] * v
    return d


def nees_values(position_m_W: np.ndarray, velocity_m_s_W: np.ndarray, quaternion_WB: np.ndarray,
                cov_blocks: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per-sample NEES (N, 3) of the position, velocity and attitude blocks.

    ``position_m_W``, ``velocity_m_s_W`` (N, 3) W, ``quaternion_WB`` (N, 4) the estimate;
    ``cov_blocks`` (N, 3, 3, 3) its covariance blocks; ``truth`` (N, 9)
    :func:`truth_on_time_base` rows (NaN rows give NaN). Rows are independent, so a flight can
    be evaluated in pieces (the bounded-memory smoother does).
    """
    d = _errors_of(position_m_W, velocity_m_s_W, quaternion_WB, truth)
    out = np.empty((d.shape[0], 3))
    for b in range(3):
        e = d[:, 3 * b: 3 * b + 3]
        C = cov_blocks[:, b]
        try:
            sol = np.linalg.solve(C, e[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:  # a block with zero variance somewhere: pseudo-inverse
            sol = np.einsum("nij,nj->ni", np.linalg.pinv(C), e)
        out[:, b] = np.einsum("ni,ni->n", e, sol)
    return out


class NeesAccumulator:
    """:func:`nees_summary` gathered piece by piece (no per-sample NEES kept): per block the
    number of samples in use, their sum and how many lie within the bounds. The mean sums
    the pieces' sums, so it can differ from ``nees_summary``'s in the last bits (1e-15
    relative); the counts and fractions are the same."""

    def __init__(self, probability: float = 0.95) -> None:
        self.bounds = (chi2_ppf((1 - probability) / 2, 3),
                       chi2_ppf(1 - (1 - probability) / 2, 3))
        self.n = np.zeros(3, np.int64)
        self.total = np.zeros(3)
        self.within = np.zeros(3, np.int64)

    def add(self, nees: np.ndarray, use: np.ndarray) -> None:
        """Per-sample NEES ``nees`` (L, 3) of one piece, rows ``use`` (L,) counted."""
        v = nees[use]
        lo, hi = self.bounds
        self.n += v.shape[0]
        self.total += v.sum(axis=0)
        self.within += ((v >= lo) & (v <= hi)).sum(axis=0)

    def summary(self) -> dict[str, NeesSummary]:
        """The :class:`NeesSummary` per block, as :func:`nees_summary` gives it."""
        lo, hi = self.bounds
        out: dict[str, NeesSummary] = {}
        for b, name in enumerate(("position", "velocity", "attitude")):
            n = int(self.n[b])
            if n == 0:
                out[name] = NeesSummary(name, 0, float("nan"), float("nan"), (lo, hi))
                continue
            out[name] = NeesSummary(name, n, float(self.total[b] / n),
                                    float(self.within[b] / n), (float(lo), float(hi)))
        return out


def nees_summary(nees: np.ndarray, use: np.ndarray,
                 probability: float = 0.95) -> dict[str, NeesSummary]:
    """:class:`NeesSummary` per block from per-sample NEES ``nees`` (N, 3) over rows ``use``."""
    lo, hi = chi2_ppf((1 - probability) / 2, 3), chi2_ppf(1 - (1 - probability) / 2, 3)
    out: dict[str, NeesSummary] = {}
    for b, name in enumerate(("position", "velocity", "attitude")):
        v = nees[use, b]
        if v.shape[0] == 0:
            out[name] = NeesSummary(name, 0, float("nan"), float("nan"), (lo, hi))
            continue
        out[name] = NeesSummary(name, int(v.shape[0]), float(v.mean()),
                                float(((v >= lo) & (v <= hi)).mean()), (float(lo), float(hi)))
    return out


def nees_against_truth(traj: StateTrajectory, cov_blocks: np.ndarray, truth: pd.DataFrame,
                       mask: np.ndarray | None = None,
                       probability: float = 0.95) -> dict[str, NeesSummary]:
    """NEES of the position, velocity and attitude blocks against ``/ground_truth``.

    Parameters
    ----------
    traj : the estimate.
    cov_blocks : (N, 3, 3, 3) covariance blocks (position, velocity, attitude) of the estimate.
    truth : the ``/ground_truth`` table.
    mask : (N,) samples to use (default: all within the truth's span).
    probability : two-sided bounds of a single 3-dof NEES sample.
    """
    tr, valid = truth_on_time_base(truth, traj.t_s)
    use = valid if mask is None else (valid & mask)
    nees = nees_values(traj.position_m_W[use], traj.velocity_m_s_W[use],
                       traj.quaternion_WB[use], cov_blocks[use], tr[use])
    return nees_summary(nees, np.ones(nees.shape[0], bool), probability)


#: rows of the time base the accuracy is summed over at a time (bounded temporaries)
_ACCURACY_BLOCK = 1 << 14


def accuracy_against_truth(traj: StateTrajectory, truth: pd.DataFrame,
                           airborne_height_m: float = 0.15,
                           interp: TruthInterpolant | None = None) -> AccuracySummary:
    """RMS errors over the samples where the true height exceeds ``airborne_height_m``.

    The squares are summed in blocks of ``_ACCURACY_BLOCK`` samples (the truth interpolated
    to one block at a time: no (N, 9) copy of it; ``interp``, the truth prepared once, is
    reused when given); the blocks change only the summation order (last bits)."""
    interp = interp if interp is not None else TruthInterpolant(truth)
    wrap = lambda a: (a + np.pi) % (2 * np.pi) - np.pi
    sums = np.zeros(6)
    n = 0
    for k0 in range(0, traj.t_s.size, _ACCURACY_BLOCK):
        sl = slice(k0, k0 + _ACCURACY_BLOCK)
        tr, valid = interp(traj.t_s[sl])
        use = valid & (tr[:, 2] > airborne_height_m)
        if not use.any():
            continue
        e = np.asarray(traj.euler_rad[sl][use], np.float64)
        t = tr[use]
        v = np.asarray(traj.velocity_m_s_W[sl][use, :2], np.float64)
        p = np.asarray(traj.position_m_W[sl][use], np.float64)
        parts = (wrap(e[:, 0] - t[:, 6]), wrap(e[:, 1] - t[:, 7]), wrap(e[:, 2] - t[:, 8]),
                 np.linalg.norm(v - t[:, 3:5], axis=1), p[:, 2] - t[:, 2],
                 np.linalg.norm(p[:, :2] - t[:, 0:2], axis=1))
        sums += [float(np.sum(np.square(x))) for x in parts]
        n += int(use.sum())
    if n == 0:
        nan = float("nan")
        return AccuracySummary(0, airborne_height_m, nan, nan, nan, nan, nan, nan)
    rms = np.sqrt(sums / n)
    return AccuracySummary(
        n=n, airborne_height_m=airborne_height_m, roll_deg=float(np.degrees(rms[0])),
        pitch_deg=float(np.degrees(rms[1])), yaw_deg=float(np.degrees(rms[2])),
        velocity_h_m_s=float(rms[3]), height_m=float(rms[4]), position_h_m=float(rms[5]))

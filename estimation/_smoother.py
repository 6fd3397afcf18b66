"""Bounded-memory forward filter and RTS smoother: checkpoints instead of histories.

The fixed-interval RTS pass needs, at each IMU step ``k``, the filtered state and covariance
of that step. Storing them for the whole flight costs 1,928 bytes per IMU sample (16 + 225
float64): 6.9 GB for an hour at 1 kHz. Here the forward pass keeps only

* a *checkpoint* every ``segment`` IMU samples: the state, covariance, next event and
  rejection counters the compiled pass resumes from (about 2 kB per checkpoint);
* what the result is made of (the filtered trajectory, per-event innovations) and, for the
  calibration passes, the few per-event quantities the noise and model learning read.

The backward pass walks the segments from the end: it re-runs the forward kernel over one
segment from its checkpoint into a segment-sized buffer (the same compiled code on the same
inputs: bit-identical states), replaces the buffer's last row by the smoothed state that
closes the segment, and runs the compiled RTS kernel over it. Memory grows with the flight
only by the outputs; the price is one more forward pass (the smoother's recomputation).

The kernels are unchanged and index their arrays absolutely; a segment is handed to them as
contiguous slices (IMU arrays from one sample before the segment, event arrays re-based), so
no new kernel signature (nor compilation) is needed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from taqs.estimation import _kernels as kn
from taqs.estimation._consistency import NeesAccumulator, TruthInterpolant, nees_values
from taqs.estimation._models import BA, BG, E_ATT, E_POS, E_VEL, POS, QUAT, VEL
from taqs.estimation._result import StateTrajectory
from taqs.estimation._rotation import euler_zyx_from_quaternions

__all__ = ["FLOAT32_ABOVE", "SEGMENT", "EventStates", "ForwardResult", "TrajectoryBuffer", "forward_stream",
           "smooth_stream", "storage_dtype"]

#: IMU samples per segment (checkpoint spacing and buffer length: 4097 x 1,928 B = 7.9 MB)
SEGMENT = 4096

#: IMU samples above which the output trajectories are stored as float32 (``storage="auto"``)
FLOAT32_ABOVE = 1 << 19


def storage_dtype(storage: str, n: int) -> type:
    """The dtype of the stored trajectories: ``"float64"``, ``"float32"``, or ``"auto"``
    (float32 above :data:`FLOAT32_ABOVE` samples: 87 min at 100 Hz, 8.7 min at 1 kHz).

    float32 keeps 24 bits: 6e-8 relative, 6e-5 m at 1 km, 6e-8 rad of attitude, against the
    filter's sigmas of 1e-3 m and 1e-3 rad and more: the rounding is four orders of
    magnitude below the uncertainty it reports. Time stays float64 (the filter, its
    checkpoints and the NEES are computed in float64 whatever the storage)."""
    if storage == "auto":
        return np.float32 if n > FLOAT32_ABOVE else np.float64
    if storage in ("float64", "float32"):
        return np.float64 if storage == "float64" else np.float32
    raise ValueError(f"storage must be 'auto', 'float64' or 'float32', not {storage!r}")


#: event kinds whose filter state the calibration passes read (magnetic field, drag)
_STATE_KINDS = (kn.MAG, kn.MAG_VECTOR, kn.DRAG)


@dataclass
class TrajectoryBuffer:
    """The output arrays of one trajectory (N rows), filled segment by segment.

    ``nees`` gathers the NEES summary of the position, velocity and attitude blocks (bounds
    of ``probability``) when ground truth ``truth`` is given: evaluated on ``t_s`` (N,) segment
    by segment over the samples within the truth's span, so neither the truth on the IMU time
    base nor a per-sample NEES is held whole; None without truth. ``finite``: every state
    and covariance written so far was finite. ``dtype`` is the
    storage of the states and sigmas (float64, or float32 for long flights: see
    :func:`storage_dtype`); the filter itself always computes in float64.
    """

    n: int
    truth: TruthInterpolant | None = None
    t_s: np.ndarray | None = None
    dtype: type = np.float64
    probability: float = 0.95
    x: np.ndarray = field(init=False)
    sigma: np.ndarray = field(init=False)
    nees: NeesAccumulator | None = field(init=False)
    finite: bool = field(init=False, default=True)

    def __post_init__(self) -> None:
        self.x = np.empty((self.n, 16), self.dtype)
        self.sigma = np.empty((self.n, 15), self.dtype)
        self.nees = NeesAccumulator(self.probability) if self.truth is not None else None

    def write(self, k0: int, x: np.ndarray, P: np.ndarray) -> None:
        """Rows ``k0 .. k0 + len(x)`` from states ``x`` (L, 16) and covariances ``P`` (L, 15, 15)."""
        k1 = k0 + x.shape[0]
        self.x[k0:k1] = x
        self.sigma[k0:k1] = np.sqrt(np.maximum(np.einsum("nii->ni", P), 0.0))
        finite = bool(np.isfinite(x).all() and np.isfinite(P).all())
        self.finite = self.finite and finite
        if self.nees is None:
            return
        assert self.truth is not None and self.t_s is not None
        tr, valid = self.truth(self.t_s[k0:k1])
        if not finite:  # a diverged filter: no NEES (nor a singular solve)
            self.nees.add(np.full((k1 - k0, 3), np.nan), valid)
            return
        blocks = np.stack([P[:, E_POS, E_POS], P[:, E_VEL, E_VEL], P[:, E_ATT, E_ATT]], axis=1)
        self.nees.add(nees_values(x[:, POS], x[:, VEL], x[:, QUAT], blocks, tr), valid)

    def trajectory(self, t: np.ndarray, gyro: np.ndarray, smoothed: bool) -> StateTrajectory:
        """The :class:`StateTrajectory` of the buffer (the arrays are handed over, not copied)."""
        x = self.x
        q = x[:, QUAT]
        euler: np.ndarray = np.empty((self.n, 3), self.dtype)
        rates: np.ndarray = np.empty((self.n, 3), self.dtype)
        for k0 in range(0, self.n, 1 << 16):  # in blocks: no float64 temporaries of N rows
            k1 = min(self.n, k0 + (1 << 16))
            euler[k0:k1] = euler_zyx_from_quaternions(q[k0:k1])
            rates[k0:k1] = gyro[k0:k1] - x[k0:k1, BG]
        return StateTrajectory(t_s=t, position_m_W=x[:, POS], velocity_m_s_W=x[:, VEL],
                               quaternion_WB=q, euler_rad=euler,
                               body_rates_rad_s=rates,
                               gyro_bias_rad_s=x[:, BG], accel_bias_m_s2=x[:, BA],
                               sigma=self.sigma, smoothed=smoothed)


@dataclass
class EventStates:
    """What the calibration steps read of the filter at the events (M events).

    ``x`` (M, 16) the state after the updates of the event's IMU step, filled only for the
    magnetometer and drag events (NaN elsewhere is not stored: rows of other kinds are
    absent and ``row`` maps an event to its row, -1 if none); ``tilt_var`` (M,)
    ``max(P66, 0) + max(P77, 0)`` (rad^2) and ``vel_var`` (M,) ``max(P33, 0) + max(P44, 0)``
    (m^2/s^2), NaN for the events of other kinds.
    """

    row: np.ndarray
    x: np.ndarray
    tilt_var: np.ndarray
    vel_var: np.ndarray

    @classmethod
    def empty(cls, kind: np.ndarray) -> EventStates:
        sel = np.isin(kind, _STATE_KINDS)
        row = np.full(kind.size, -1, np.int64)
        row[sel] = np.arange(int(sel.sum()))
        return cls(row=row, x=np.full((int(sel.sum()), 16), np.nan),
                   tilt_var=np.full(kind.size, np.nan), vel_var=np.full(kind.size, np.nan))

    def write(self, e0: int, k_local: np.ndarray, x: np.ndarray, P: np.ndarray) -> None:
        """Events ``e0 .. e0 + len(k_local)`` at buffer rows ``k_local``."""
        idx = np.arange(e0, e0 + k_local.size)
        keep = self.row[idx] >= 0
        idx, kl = idx[keep], k_local[keep]
        if idx.size == 0:
            return
        self.x[self.row[idx]] = x[kl]
        self.tilt_var[idx] = np.maximum(P[kl, 6, 6], 0.0) + np.maximum(P[kl, 7, 7], 0.0)
        self.vel_var[idx] = np.maximum(P[kl, 3, 3], 0.0) + np.maximum(P[kl, 4, 4], 0.0)

    def state(self, e: np.ndarray) -> np.ndarray:
        """States (len(e), 16) at events ``e`` (all of a stored kind)."""
        return self.x[self.row[e]]


@dataclass
class _Checkpoint:
    """Where the forward kernel resumes at IMU index ``k``: the state after step ``k - 1``."""

    k: int
    x: np.ndarray
    P: np.ndarray
    e: int
    consec: np.ndarray


@dataclass
class ForwardResult:
    """One forward pass: per-event ``innov`` (M, 3), ``nis`` (M,), ``status`` (M,); the event
    states for calibration; ``finite`` whether every state and covariance was finite;
    ``checkpoints`` (for the smoother) and ``x_last``, ``P_last`` (the state at N - 1)."""

    innov: np.ndarray
    nis: np.ndarray
    status: np.ndarray
    states: EventStates
    finite: bool
    checkpoints: list[_Checkpoint]
    x_last: np.ndarray
    P_last: np.ndarray
    kept: dict[int, _Kept] = field(default_factory=dict)


@dataclass
class _Kept:
    """A forward segment's rows kept for the smoother (steps ``k0 .. k0 + len(x)``): states
    (L, 16), covariances (L, 15, 15) and re-acquisition inflations (L,)."""

    x: np.ndarray
    P: np.ndarray
    infl: np.ndarray

    @property
    def nbytes(self) -> int:
        return self.x.nbytes + self.P.nbytes + self.infl.nbytes


class _Workspace:
    """Segment-sized buffers the kernels write into (reused across segments and passes)."""

    def __init__(self, rows: int) -> None:
        self.x = np.empty((rows, 16))
        self.P = np.empty((rows, 15, 15))
        self.infl = np.ones(rows)


def _run_segment(ws: _Workspace, x: np.ndarray, P: np.ndarray, e: int, consec: np.ndarray,
                 imu, ev, params: np.ndarray, k0: int, k1: int,
                 innov: np.ndarray, nis: np.ndarray, status: np.ndarray):
    """The compiled forward pass over IMU steps ``k0 <= k < k1`` into the workspace.

    Buffer row ``k - base`` holds step ``k`` (``base = max(k0 - 1, 0)``: the kernel reads the
    IMU interval ending at ``k0``). Returns ``(x, P, e, base)`` after step ``k1 - 1``.
    """
    base = max(k0 - 1, 0)
    e1 = int(np.searchsorted(ev.k, k1, side="left"))
    L = k1 - base
    x, P, e_loc = kn.forward_pass(
        x, P, imu.t_s[base:k1], imu.gyro_rad_s[base:k1], imu.accel_m_s2[base:k1],
        imu.q_shock[base:k1], ev.k[e:e1] - base, ev.kind[e:e1], ev.z[e:e1], ev.aux[e:e1],
        params, k0 - base, k1 - base, 0, consec, ws.x[:L], ws.P[:L], ws.infl[:L],
        innov[e:e1], nis[e:e1], status[e:e1])
    return x, P, e + int(e_loc), base


def forward_stream(x0: np.ndarray, P0: np.ndarray, imu, ev, params: np.ndarray, *,
                   output: TrajectoryBuffer | None = None, checkpoints: bool = False,
                   segment: int = SEGMENT, retain_bytes: int = 0,
                   report: Callable[[int], None] = lambda done: None) -> ForwardResult:
    """One forward pass of the compiled filter without a per-sample history.

    Parameters
    ----------
    x0 : (16,) initial state; P0 : (15, 15) its covariance.
    imu : events.ImuData; ev : events.EventData; params : kernels.pack_params layout.
    output : the filtered trajectory is written here when given.
    checkpoints : keep a checkpoint every ``segment`` samples (for :func:`smooth_stream`).
    retain_bytes : with ``checkpoints``, also keep the rows of the last segments, up to this
        many bytes (1,936 per IMU sample): :func:`smooth_stream` takes them instead of
        re-filtering those segments (the same rows: the same kernel on the same inputs).
        0 (default): none, memory bounded by the outputs alone.
    report : called with the IMU samples processed.
    """
    n, m = imu.t_s.size, ev.k.size
    innov = np.full((m, 3), np.nan)
    nis = np.full(m, np.nan)
    status = np.zeros(m, np.int64)
    states = EventStates.empty(ev.kind)
    consec = np.zeros(kn.FAKE_SLOT + 1)  # + the fake position's carried time
    consec[kn.FAKE_SLOT] = -np.inf
    ws = _Workspace(segment + 1)
    x, P, e = x0.copy(), P0.copy(), 0
    cks: list[_Checkpoint] = []
    kept: dict[int, _Kept] = {}
    finite = True
    for k0 in range(0, n, segment):
        k1 = min(n, k0 + segment)
        if checkpoints:
            cks.append(_Checkpoint(k0, x.copy(), P.copy(), e, consec.copy()))
        e_start = e
        x, P, e, base = _run_segment(ws, x, P, e, consec, imu, ev, params, k0, k1, innov, nis,
                                     status)
        lo, hi = k0 - base, k1 - base
        xs, Ps = ws.x[lo:hi], ws.P[lo:hi]
        finite = finite and bool(np.isfinite(xs).all() and np.isfinite(Ps).all())
        states.write(e_start, ev.k[e_start:e] - base, ws.x, ws.P)
        if output is not None:
            output.write(k0, xs, Ps)
        if checkpoints and retain_bytes > 0:
            _keep(kept, k0, _Kept(xs.copy(), Ps.copy(), ws.infl[lo:hi].copy()), retain_bytes)
        report(k1)
    return ForwardResult(innov=innov, nis=nis, status=status, states=states, finite=finite,
                         checkpoints=cks, x_last=x, P_last=P, kept=kept)


def _keep(kept: dict[int, _Kept], k0: int, seg: _Kept, budget: int) -> None:
    """Add segment ``k0``; drop the earliest ones while the kept rows exceed ``budget``
    bytes (the last segments stay: the smoother takes them first and frees them)."""
    kept[k0] = seg
    total = sum(s.nbytes for s in kept.values())
    while kept and total > budget:
        total -= kept.pop(next(iter(kept))).nbytes


def smooth_stream(fwd: ForwardResult, imu, ev, params: np.ndarray, output: TrajectoryBuffer,
                  *, segment: int = SEGMENT,
                  report: Callable[[int], None] = lambda done: None) -> None:
    """The RTS backward pass over the checkpointed forward pass ``fwd``, written to ``output``.

    Each segment ``[k_lo, k_hi]`` (``k_hi`` the first sample of the next one, or N - 1) is
    re-filtered from its checkpoint into the workspace (step ``k_hi`` included: its
    re-acquisition inflation is process noise of the step into it), or taken from the rows
    ``fwd`` kept (``forward_stream(retain_bytes=...)``: the same rows); row ``k_hi`` is then
    replaced by the smoothed state there and :func:`kernels.backward_pass` smooths the rest.
    ``report`` gets the samples smoothed so far.
    """
    n = imu.t_s.size
    if not fwd.checkpoints:
        raise ValueError("smooth_stream needs a forward pass run with checkpoints=True")
    ws = _Workspace(segment + 2)
    xs_hi, Ps_hi = fwd.x_last.copy(), fwd.P_last.copy()  # smoothed = filtered at N - 1
    output.write(n - 1, xs_hi[None], Ps_hi[None])
    k_hi = n - 1
    infl_hi: float | None = None  # the inflation of step k_hi, once known
    for ck in reversed(fwd.checkpoints):
        k_lo = ck.k
        kept = fwd.kept.pop(k_lo, None)  # freed as the pass goes
        if k_lo >= k_hi:  # a last segment of one sample: its inflation is all it gives
            infl_hi = None if kept is None else float(kept.infl[0])
            continue
        base = max(k_lo - 1, 0)
        lo, hi = k_lo - base, k_hi - base
        if kept is not None and (kept.infl.size > hi - lo or infl_hi is not None):
            _restore(ws, kept, lo, hi, infl_hi)
        else:
            _refilter(ws, ck, imu, ev, params, k_lo, k_hi)
        ws.x[hi] = xs_hi
        ws.P[hi] = Ps_hi
        kn.backward_pass(imu.t_s[base:k_hi + 1], imu.gyro_rad_s[base:k_hi + 1],
                         imu.accel_m_s2[base:k_hi + 1], imu.q_shock[base:k_hi + 1], params,
                         ws.x[:hi + 1], ws.P[:hi + 1], ws.infl[:hi + 1], hi, lo)
        output.write(k_lo, ws.x[lo:hi], ws.P[lo:hi])
        xs_hi, Ps_hi = ws.x[lo].copy(), ws.P[lo].copy()
        infl_hi = float(ws.infl[lo])
        k_hi = k_lo
        report(n - k_lo)


def _refilter(ws: _Workspace, ck: _Checkpoint, imu, ev, params: np.ndarray, k_lo: int,
              k_hi: int) -> None:
    """Re-run the forward kernel over ``[k_lo, k_hi]`` from checkpoint ``ck`` into ``ws``; the
    kernel sees event indices re-based to the checkpoint."""
    e1 = int(np.searchsorted(ev.k, k_hi + 1, side="left"))
    m_seg = e1 - ck.e
    innov = np.empty((m_seg, 3))
    nis = np.empty(m_seg)
    status = np.empty(m_seg, np.int64)
    _run_segment(ws, ck.x.copy(), ck.P.copy(), 0, ck.consec.copy(), imu, _Shifted(ev, ck.e),
                 params, k_lo, k_hi + 1, innov, nis, status)


def _restore(ws: _Workspace, kept: _Kept, lo: int, hi: int, infl_hi: float | None) -> None:
    """The kept forward rows of steps ``k_lo .. k_hi - 1`` into workspace rows ``lo .. hi - 1``;
    the inflation of step ``k_hi`` (row ``hi``) from the kept rows or ``infl_hi`` (the next
    segment's first step)."""
    m = hi - lo
    ws.x[lo:hi] = kept.x[:m]
    ws.P[lo:hi] = kept.P[:m]
    ws.infl[lo:hi] = kept.infl[:m]
    if kept.infl.size > m:
        ws.infl[hi] = kept.infl[m]
    else:
        assert infl_hi is not None
        ws.infl[hi] = infl_hi


class _Shifted:
    """The events from index ``e0`` on (views), so a segment's kernel call starts at event 0."""

    def __init__(self, ev, e0: int) -> None:
        self.k = ev.k[e0:]
        self.kind = ev.kind[e0:]
        self.z = ev.z[e0:]
        self.aux = ev.aux[e0:]

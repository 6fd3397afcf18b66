"""The bounded-memory smoother against the full-history RTS pass it replaces.

The checkpointed pass re-runs the same compiled forward kernel over each segment from its
checkpoint, on the same inputs, so it must reproduce the full-history pass exactly (bit for
bit: no tolerance). Segments of 97 samples make the 6 s peer segment (600 samples at 100 Hz)
cross many segment boundaries, re-acquisitions and events included.
"""

from __future__ import annotations

import numpy as np
import pytest

from taqs.estimation import EkfConfig
from taqs.estimation import _kernels as kn
from taqs.estimation._events import build_events, imu_from_table, initial_state
from taqs.estimation._smoother import TrajectoryBuffer, forward_stream, smooth_stream


@pytest.fixture(scope="module")
def segment(peer_ros2):
    from taqs.flightlog import read_flight

    flight = read_flight(peer_ros2)
    return {k: v.loc[v.index < 6.0] for k, v in flight.topics.items()}


def _full(imu, init, ev, params):
    t, g, a, qs = imu.t_s, imu.gyro_rad_s, imu.accel_m_s2, imu.q_shock
    n, m = t.size, ev.k.size
    xk, Pk = np.empty((n, 16)), np.empty((n, 15, 15))
    yk, nk, sk = np.full((m, 3), np.nan), np.full(m, np.nan), np.zeros(m, np.int64)
    ik = np.ones(n)
    kn.forward_pass(init.x0.copy(), init.P0.copy(), t, g, a, qs, ev.k, ev.kind, ev.z, ev.aux,
                    params, 0, n, 0, np.zeros(len(kn.SENSOR_NAMES)), xk, Pk, ik, yk, nk, sk)
    xf, Pf = xk.copy(), Pk.copy()
    kn.backward_pass(t, g, a, qs, params, xk, Pk, ik, n - 1, 0)
    return xf, Pf, xk, Pk, yk, nk, sk


@pytest.mark.parametrize("seg, retain", [(97, 0), (4096, 0), (97, 600_000), (97, 1 << 30),
                                         (4096, 1 << 30), ("one-sample tail", 1 << 30),
                                         ("one-sample tail", 600_000)])
def test_checkpointed_smoother_equals_the_full_history_pass(segment, seg, retain) -> None:
    """Bit for bit, whether each segment is re-filtered or (``retain_bytes``: all of them, or
    the last three or four of 97 samples, 1,936 bytes each) taken from the forward pass's kept rows;
    also with a last segment of one sample (its inflation is the only row it gives)."""
    cfg = EkfConfig()
    imu = imu_from_table(segment["/imu"], cfg)
    init = initial_state(imu, segment.get("/mag"), segment.get("/sonar"), cfg)
    ev = build_events(segment, imu, cfg)
    params = kn.pack_params(cfg, init.declination_rad)
    if seg == "one-sample tail":
        seg = (imu.t_s.size - 1) // 5 if (imu.t_s.size - 1) % 5 == 0 else imu.t_s.size - 1
        assert imu.t_s.size % seg == 1
    xf, Pf, xs, Ps, yk, nk, sk = _full(imu, init, ev, params)
    filt, smooth = TrajectoryBuffer(imu.t_s.size), TrajectoryBuffer(imu.t_s.size)
    done: list[int] = []
    fwd = forward_stream(init.x0, init.P0, imu, ev, params, output=filt, checkpoints=True,
                         segment=seg, retain_bytes=retain)
    kept = set(fwd.kept)
    if retain == 600_000 and seg == 97:
        # the last segments (three of 97 samples, and a shorter last one), not all
        tail = {c.k for c in fwd.checkpoints[-len(kept):]}
        assert 3 <= len(kept) < len(fwd.checkpoints) and kept == tail
    smooth_stream(fwd, imu, ev, params, smooth, segment=seg, report=done.append)
    assert len(fwd.checkpoints) == -(-imu.t_s.size // seg) and done[-1] == imu.t_s.size
    assert not fwd.kept  # the smoother freed what it took
    sig = lambda P: np.sqrt(np.maximum(np.einsum("nii->ni", P), 0.0))
    np.testing.assert_array_equal(filt.x, xf)
    np.testing.assert_array_equal(filt.sigma, sig(Pf))
    np.testing.assert_array_equal(smooth.x, xs)
    np.testing.assert_array_equal(smooth.sigma, sig(Ps))
    np.testing.assert_array_equal(fwd.innov, yk)
    np.testing.assert_array_equal(fwd.nis, nk)
    np.testing.assert_array_equal(fwd.status, sk)
    # what the calibration steps read at the magnetometer events
    mag = np.flatnonzero(ev.kind == kn.MAG)
    np.testing.assert_array_equal(fwd.states.state(mag), xf[ev.k[mag]])
    np.testing.assert_array_equal(fwd.states.tilt_var[mag],
                                  np.maximum(Pf[ev.k[mag], 6, 6], 0) + np.maximum(Pf[ev.k[mag], 7, 7], 0))


def test_smoothing_needs_checkpoints(segment) -> None:
    cfg = EkfConfig()
    imu = imu_from_table(segment["/imu"], cfg)
    init = initial_state(imu, segment.get("/mag"), segment.get("/sonar"), cfg)
    ev = build_events(segment, imu, cfg)
    params = kn.pack_params(cfg, init.declination_rad)
    fwd = forward_stream(init.x0, init.P0, imu, ev, params)
    with pytest.raises(ValueError, match="checkpoints"):
        smooth_stream(fwd, imu, ev, params, TrajectoryBuffer(imu.t_s.size))


def test_unwrapped_yaw_rows_are_np_unwrap_bit_for_bit() -> None:
    """The truth's yaw unwrapped row range by row range (no copy of the column) is
    ``np.unwrap``'s result exactly (tolerance 0: the same operations)."""
    from taqs.estimation._consistency import _Unwrapped

    rng = np.random.default_rng(1)
    for n in (1, 2, 1000):
        p = np.cumsum(rng.normal(0, 1.5, n))
        p = (p + np.pi) % (2 * np.pi) - np.pi
        u, want = _Unwrapped(p), np.unwrap(p)
        for lo, hi in ((0, n), (n // 3, n // 2 + 1), (max(n - 3, 0), n)):
            assert np.array_equal(u.rows(lo, hi), want[lo:hi])


def test_nees_accumulator_matches_nees_summary() -> None:
    """The NEES summary gathered in pieces equals the one-array summary: counts and fractions
    exactly, the means to 1e-13 relative (only the summation order differs)."""
    from taqs.estimation._consistency import NeesAccumulator, nees_summary

    rng = np.random.default_rng(2)
    nees = rng.chisquare(3, (5000, 3))
    use = rng.random(5000) > 0.2
    acc = NeesAccumulator(0.95)
    for k0 in range(0, 5000, 700):
        acc.add(nees[k0:k0 + 700], use[k0:k0 + 700])
    got, want = acc.summary(), nees_summary(nees, use, 0.95)
    for b in want:
        assert (got[b].n, got[b].within_bounds, got[b].bounds) == \
            (want[b].n, want[b].within_bounds, want[b].bounds)
        assert got[b].mean == pytest.approx(want[b].mean, rel=1e-13)

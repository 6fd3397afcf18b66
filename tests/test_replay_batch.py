"""The batched closed-loop replay and Monte Carlo against the single replay, member by member.

Tolerance: states and figures to 1e-12 relative (1e-12 absolute near 0). The batch runs the
same compiled plant on the same inputs and the controller's one law text (numpy ufuncs for
``math``): on this x86-64 it is the same to the bit; the tolerance leaves an ulp of room for
SIMD ufuncs elsewhere (the closed loop would carry such an ulp on, so 1e-12 over a 10 s
flight is a tight bound, not a loose one).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_replay_closed_loop import MD, _controller, _params
from test_replay_noise import _fb

from taqs.controller import BatchController
from taqs.replay import Disturbance, References, Trajectory, fit_disturbance_process
from taqs.replay import identified_model, replay_closed_loop
from taqs.replay._batch_loop import replay_closed_loop_batch
from taqs.replay._montecarlo import ControllerSpec, McCaseSpec, MonteCarloConfig
from taqs.replay._noise import GaussMarkov, realise_gauss_markov
from taqs.errors import ConfigError

TOL = dict(rtol=1e-12, atol=1e-12)


def _take_off_and_land(duration_s: float = 10.0) -> tuple[References, Trajectory]:
    """Armed at 1 s, up to 1 m, hold, down through the landing cut-off (0.2 m) by 9.5 s."""
    t = np.arange(0.0, duration_s, 0.04)
    z = np.interp(t, [0.0, 1.0, 3.0, 7.0, 9.5], [0.0, 0.0, 1.0, 1.0, 0.0])
    vz = np.gradient(z, t)
    pos = np.zeros((t.size, 3))
    pos[:, 2] = z
    vel = np.zeros_like(pos)
    vel[:, 2] = vz
    zero = np.zeros(t.size)
    refs = References(t, pos, vel, np.zeros_like(pos), zero, zero, zero, t,
                      np.zeros((t.size, 3)), t >= 1.0)
    tr = np.arange(0.0, duration_s, 0.01)
    st = np.zeros((tr.size, 12))
    st[:, 2] = np.interp(tr, t, z)
    return refs, Trajectory.from_states(tr, st, thrust_n=np.zeros((tr.size, 4)),
                                        label="recorded")


def _air(t: np.ndarray, seed: int) -> Disturbance:
    rng = np.random.default_rng(seed)
    air = t > 2.0
    d = realise_gauss_markov([GaussMarkov(0.0, 0.3, 0.2)] * 3, t.size, 0.01, rng)
    d[~air] = 0.0
    return Disturbance(t, d, 0.09, 0.3 * d, air)


def _members():
    """Four different members: b_i, PD or compensated, air or none, estimate error or none.
    The third's x estimate turns huge at 5 s (saturated: it loses the vehicle, the divergence
    check stops it), the fourth's x and y (their sum is not finite: its single replay
    raises)."""
    refs, rec = _take_off_and_land()
    t = np.arange(0.0, 10.0, 0.01)
    fb = _fb(10.0, 0.002, rate_white=0.004)
    models = [identified_model(_params(), MD, b_scale=s)
              for s in ((1.0, 1.0, 1.0), (0.8, 1.2, 1.0), (1.1, 0.9, 1.3), (1.0, 1.0, 1.0))]
    ctrls = [_controller(True), _controller(False), _controller(True), _controller(True)]
    dists = [_air(t, 1), None, _air(t, 2), None]

    def bad(columns: list[int]):
        def feed(tt: np.ndarray) -> np.ndarray:
            e = fb.realise(tt, np.random.default_rng(5))
            e[np.ix_(tt > 5.0, columns)] = np.inf
            return e
        return feed
    feeds = [lambda tt: fb.realise(tt, np.random.default_rng(3)), None, bad([0]), bad([0, 1])]
    return refs, rec, models, ctrls, dists, feeds


def test_batched_replay_equals_each_single_replay() -> None:
    from taqs.sim import compiled_advance

    refs, rec, models, ctrls, dists, feeds = _members()
    replay_closed_loop(rec, refs, models[1], _controller(False))      # the kernel's types
    signatures = list(compiled_advance.signatures)
    got = replay_closed_loop_batch(rec, refs, models, BatchController(ctrls),
                                   disturbances=dists, feedback_errors=feeds)
    assert compiled_advance.signatures == signatures      # the batch compiles nothing new
    for i in range(4):
        try:
            ref = replay_closed_loop(rec, refs, models[i], ctrls[i], disturbance=dists[i],
                                     feedback_error=feeds[i])
        except ConfigError as exc:      # the member whose estimate went non-finite
            assert i == 3 and got[i] == str(exc) and "non-finite" in got[i]
            continue
        res = got[i]
        assert not isinstance(res, str) and res.success == ref.success == (i != 2)
        assert res.message == ref.message
        np.testing.assert_allclose(res.trajectory.states, ref.trajectory.states, **TOL)
        np.testing.assert_allclose(res.trajectory.thrust_n, ref.trajectory.thrust_n, **TOL)
        np.testing.assert_allclose(res.u_n, ref.u_n, **TOL)
        np.testing.assert_array_equal(res.armed, ref.armed)
        if i != 2:                    # armed, then the landing cut-off
            assert ref.armed.any() and not ref.armed[-1]
        for a, b in zip(res.claims, ref.claims):
            assert a.claim.id == b.claim.id and a.applicable == b.applicable
            np.testing.assert_allclose(a.measured, b.measured, **TOL)


def _serial(tasks):
    """The Monte Carlo's reference: each realisation flown alone."""
    import taqs.replay._montecarlo as mcm

    return [mcm._one(a) for a in tasks]


@pytest.mark.parametrize("workers", [1, 2])
def test_batched_monte_carlo_equals_the_serial_one(workers: int, monkeypatch) -> None:
    """Every realisation's figures as the reference (each realisation flown alone by
    ``_one``), for the same seeds: b_i drawn, the air realised, both feedback modes."""
    import taqs.replay._montecarlo as mcm
    from taqs.controller import ControllerGains, NominalVehicle, PositionGains

    refs, rec = _take_off_and_land()
    t = np.arange(0.0, 10.0, 0.01)
    like = _air(t, 4)
    proc = fit_disturbance_process(like)
    fb = _fb(10.0, 0.002, rate_white=0.004)
    gains = ControllerGains(position=PositionGains(kzd=5.0, kzp=4.0))
    veh = NominalVehicle.from_metadata(MD)
    cases = [McCaseSpec("as_flown", "x", ControllerSpec(gains, veh, None, True), "robust",
                        "recorded"),
             McCaseSpec("pd", "y", ControllerSpec(gains, veh, None, False), "pd", "realised")]
    mc = MonteCarloConfig(n_realisations=3, workers=workers, seed=7)

    def run():
        return [c.as_dict() for c in mcm.run_monte_carlo(
            cases, rec, refs, _params(), MD, feedback=fb, process=proc, like=like, mc=mc)]
    batched = run()
    monkeypatch.setattr(mcm, "_batch", _serial)
    serial = run()
    assert batched[0]["b_sampled"] and batched[0]["n_ok"] == 3
    for b, s in zip(batched, serial):
        assert b["n_ok"] == s["n_ok"] and b["messages"] == s["messages"]
        assert b["claims"].keys() == s["claims"].keys()
        for cid, cb in b["claims"].items():
            cs = s["claims"][cid]
            np.testing.assert_allclose(cb["values"], cs["values"], **TOL, err_msg=cid)
            for k in ("median", "lo", "hi", "model_form_log_sd"):
                np.testing.assert_allclose(cb[k], cs[k], **TOL, err_msg=f"{cid} {k}")
            assert cb["verdict"] == cs["verdict"]

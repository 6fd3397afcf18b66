"""Many :class:`controller.RobustController` members stepped together, one array per quantity.

A Monte Carlo flies the same references with the same controller several times (other air,
other estimate errors, other ``b_i``): the Python cost of a step is paid once for the batch,
not once per member. Each member is a :class:`RobustController` (its gains, compensator,
nominal vehicle: all may differ); the batch shares what the references decide: the step
times, the setpoint, arming (:meth:`BatchController.reset`) and so the landing cut-off and
the position-loop clock. The position loop is the reference text (:mod:`controller._step`,
with numpy ufuncs for ``math``); the attitude loop, the compensator's propagation and the
mixer's fast path run compiled (:mod:`controller._batch_kernel`: the same operations member by
member, one call per step), and a member that saturates goes through its own
:meth:`Mixer.mix`. ``tests/test_controller_batch.py`` checks every member against its own
``RobustController`` stepped alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from taqs.controller._batch_kernel import attitude_mix
from taqs.controller._laws import ARRAY
from taqs.controller._robust import RobustController, period_cached
from taqs.controller._step import position_targets
from taqs.controller._types import Setpoint
from taqs.errors import ConfigError

__all__ = ["BatchController", "BatchOutput"]


class NonFiniteMembers(ConfigError):
    """Members whose state estimate is not finite (``members``: their indices); the batch is
    left as it was, as :meth:`RobustController.step` leaves a controller."""

    def __init__(self, message: str, members: Sequence[int]) -> None:
        super().__init__(message)
        self.members = tuple(int(i) for i in members)


@dataclass(frozen=True, eq=False)
class BatchOutput:
    """What :meth:`BatchController.step` commands, one row per member (the fields of
    :class:`controller.ControlOutput`, stacked; ``armed`` is common to the batch)."""

    t_s: float
    thrust_n: np.ndarray              # (B, n_rotors), N
    u_n: np.ndarray                   # (B, 4), N: applied, M @ thrust
    attitude_setpoint_rad: np.ndarray  # (B, 3), rad
    u_pd_n: np.ndarray                # (B, 3), N
    u_sc_n: np.ndarray                # (B, 3), N
    armed: bool
    u_cmd_n: np.ndarray               # (B, 4), N
    saturated: np.ndarray             # (B,) bool


def _col(members: Sequence[RobustController], attr: str) -> tuple[np.ndarray, ...]:
    """Per position of the members' tuple ``attr``, the members' values as one array."""
    rows = [getattr(m, attr) for m in members]
    return tuple(np.array(v, float) for v in zip(*rows))


def _channels(members: Sequence[RobustController], attr: str) -> np.ndarray:
    """The members' per-channel tuple ``attr`` as a (3, B) array (channel by member)."""
    return np.ascontiguousarray(np.array([getattr(m, attr) for m in members], float).T)


class BatchController:
    """Step the members together (see the module docstring).

    Parameters
    ----------
    members : sequence of RobustController
        The members (at least one); they must share the position law, the loop rates, the
        landing cut-off height and the mixer (geometry, limits, priority). Their own state is
        not used or changed: the batch starts from :meth:`reset`.
    """

    def __init__(self, members: Sequence[RobustController]) -> None:
        members = list(members)
        if not members or not all(isinstance(m, RobustController) for m in members):
            raise ConfigError("BatchController: expected one or more RobustController members")
        m0 = members[0]
        for m in members[1:]:
            same = (m.position_law == m0.position_law
                    and m.attitude_period_s == m0.attitude_period_s
                    and m.position_period_s == m0.position_period_s
                    and m.landing_cutoff_m == m0.landing_cutoff_m
                    and m.mixer.priority == m0.mixer.priority
                    and np.array_equal(m.mixer.thrust_min_n, m0.mixer.thrust_min_n)
                    and np.array_equal(m.mixer.thrust_max_n, m0.mixer.thrust_max_n)
                    and np.array_equal(m.geometry.mixing_matrix, m0.geometry.mixing_matrix))
            if not same:
                raise ConfigError("BatchController: the members must share the position law, "
                                  "the loop rates, the landing cut-off and the mixer")
        self.members = members
        self._setup_constants()
        self.reset(0.0, armed=False)

    def _setup_constants(self) -> None:
        ms = self.members
        m0 = ms[0]
        self.position_law = m0.position_law
        self.attitude_period_s = m0.attitude_period_s
        self.position_period_s = m0.position_period_s
        self.landing_cutoff_m = m0.landing_cutoff_m
        self.n_members = len(ms)
        self._n = m0.geometry.n_rotors
        self._pos = _col(ms, "_pos")
        self._kp, self._kd = _channels(ms, "_kp"), _channels(ms, "_kd")
        self._g2, self._ksc = _channels(ms, "_g2"), _channels(ms, "_ksc")
        # kp, kd, ksc, g2 as one (4, 3, B) array for the compiled attitude loop
        self._gains = np.ascontiguousarray(np.stack([self._kp, self._kd, self._ksc, self._g2]))
        self._use_sc = np.array([m.use_compensator for m in ms])
        self._any_sc = bool(self._use_sc.any())
        self._all_sc = bool(self._use_sc.all())
        veh = [m.vehicle for m in ms]
        self._mass = np.array([v.mass_kg for v in veh])
        self._g = np.array([v.g_m_s2 for v in veh])
        self._hover = np.array([v.hover_thrust_n for v in veh])
        mix = m0.mixer
        # pinv(M) as (4 inputs, n rotors): f_j = sum_i P[i, j] u_i, summed in the order
        # Mixer.mix sums it ((u1 + u2) + u3 + u4), for every member at once
        self._P = np.ascontiguousarray(mix.geometry.mixing_matrix.T)
        self._lo, self._hi = mix.thrust_min_n.copy(), mix.thrust_max_n.copy()
        self._lo_max, self._hi_min = float(mix.thrust_min_n.max()), float(mix.thrust_max_n.min())
        self._co_cache: dict[int, np.ndarray] = {}
        self._co_nominal = self._coeffs(self.attitude_period_s)

    def _coeffs(self, dt_s: float) -> np.ndarray:
        """The members' ZOH coefficients over ``dt_s``: (8, 3, B), a11 ... bu2 by channel
        and member."""
        def make(_key: int) -> np.ndarray:
            per = np.array([m._coeffs(dt_s) for m in self.members], float)   # (B, 3, 8)
            return np.ascontiguousarray(per.transpose(2, 1, 0))

        hit: np.ndarray = period_cached(self._co_cache, dt_s, make)
        return hit

    @property
    def armed(self) -> bool:
        return self._armed

    def reset(self, t_s: float, *, armed: bool = True) -> None:
        """:meth:`RobustController.reset` of every member at ``t_s`` (s)."""
        b = self.n_members
        self._armed = bool(armed)
        self._initialised = False
        self._t_prev: float | None = None
        self._t_next_pos = float(t_s)
        self._z1, self._z2 = np.zeros((3, b)), np.zeros((3, b))   # channel by member
        self._last_x, self._last_u = np.zeros((3, b)), np.zeros((3, b))
        zero = np.zeros(b)
        self._att_d: tuple[np.ndarray, np.ndarray] = (zero, zero)
        self._u4 = self._hover.copy()
        self._zd_prev: float | None = None
        self._zd_was_high = False
        self._last_att_sp = np.zeros((b, 3))

    def select(self, keep: Sequence[int]) -> None:
        """Keep only the members ``keep`` (indices, in order), with their state."""
        idx = np.asarray(keep, dtype=np.intp)
        self.members = [self.members[i] for i in idx.tolist()]
        z1, z2, lx, lu, ad, u4, la = (self._z1, self._z2, self._last_x, self._last_u,
                                      self._att_d, self._u4, self._last_att_sp)
        self._setup_constants()
        self._z1, self._z2 = z1[:, idx], z2[:, idx]
        self._last_x, self._last_u = lx[:, idx], lu[:, idx]
        self._att_d = (ad[0][idx], ad[1][idx])
        self._u4 = u4[idx]
        self._last_att_sp = la[idx]

    def _disarmed(self, t_s: float) -> BatchOutput:
        b = self.n_members
        z4 = np.zeros((b, 4))
        return BatchOutput(t_s, np.zeros((b, self._n)), z4, self._last_att_sp.copy(),
                           np.zeros((b, 3)), np.zeros((b, 3)), False, z4.copy(),
                           np.zeros(b, dtype=bool))

    def _cut_off(self, t_s: float, zd: float, vzd: float) -> bool:
        """The landing cut-off (common to the batch): True when it disarms now."""
        if zd >= self.landing_cutoff_m:
            self._zd_was_high = True
        elif self._zd_was_high and (vzd < 0.0 or (self._zd_prev is not None
                                                   and zd < self._zd_prev)):
            self._armed = False
            self._t_prev = t_s
            return True
        self._zd_prev = zd
        return False

    def step(self, t_s: float, state: np.ndarray, setpoint: Setpoint) -> BatchOutput:
        """One attitude-loop step of every member (a position-loop step when one is due).

        Parameters
        ----------
        t_s : float
            Time of the step, s (non-decreasing).
        state : ndarray, shape (B, 12)
            Per member: position (m, W), velocity (m/s, W), ZYX Euler angles (rad), body
            rates (rad/s, B).
        setpoint : Setpoint
            The references, common to the batch.

        Raises
        ------
        NonFiniteMembers
            Some member's state (or the setpoint position) is not finite; nothing changed.
        """
        st = np.ascontiguousarray(np.asarray(state, float).T)
        if st.shape != (12, self.n_members):
            raise ConfigError(f"BatchController.step: state of shape {np.shape(state)}, "
                              f"expected ({self.n_members}, 12)")
        return self.step_columns(t_s, st, setpoint)

    def step_columns(self, t_s: float, st: np.ndarray, setpoint: Setpoint) -> BatchOutput:
        """:meth:`step` with the state as its (12, B) transpose (C-contiguous rows)."""
        if self._t_prev is not None and t_s < self._t_prev:
            raise ConfigError(f"BatchController.step: t_s went backwards ({t_s} < "
                              f"{self._t_prev})")
        if not self._armed:
            self._t_prev = t_s
            return self._disarmed(t_s)
        xd, yd, zd = setpoint.position_m_W.tolist()
        # the reference's check, per member: the state's sum in its order (rows added one by
        # one) plus the setpoint's, NaN or inf (an overflowing sum too) refused
        with np.errstate(over="ignore", invalid="ignore"):
            total = st.sum(axis=0) + xd + yd + zd
        ok = np.isfinite(total)
        if not ok.all():
            raise NonFiniteMembers("RobustController.step: non-finite state estimate or "
                                   f"setpoint at t_s = {t_s}", np.flatnonzero(~ok).tolist())
        vzd = float(setpoint.velocity_m_s_W[2])
        if self._cut_off(t_s, zd, vzd):
            return self._disarmed(t_s)
        co = None             # the compensator propagates over the interval (in _attitude)
        if self._initialised and self._any_sc:
            dt = t_s - self._t_prev  # type: ignore[operator]
            if dt > 0.0:
                co = (self._co_nominal if abs(dt - self.attitude_period_s) < 1e-9
                      else self._coeffs(dt))
        euler = (st[6], st[7], st[8])
        if t_s >= self._t_next_pos - 1e-6 or not self._initialised:
            self._att_d, self._u4 = position_targets(
                self.position_law, (st[0], st[1], st[2]), (st[3], st[4], st[5]), euler,
                (xd, yd, zd), setpoint.velocity_m_s_W.tolist(),
                setpoint.acceleration_m_s2_W.tolist(), self._pos, self._mass, self._g,
                self._hover, xp=ARRAY)
            self._t_next_pos += self.position_period_s
            if self._t_next_pos <= t_s:
                self._t_next_pos = t_s + self.position_period_s
        return self._attitude(t_s, st, setpoint, co)

    def _attitude(self, t_s: float, st: np.ndarray, setpoint: Setpoint,
                  co: np.ndarray | None) -> BatchOutput:
        """The attitude loop and the mixer of :meth:`step` (channel-by-member arrays; the
        arithmetic compiled, :func:`controller._batch_kernel.attitude_mix`), after the
        compensator's propagation with the ZOH coefficients ``co`` (8, 3, B) (None: none)."""
        b = self.n_members
        phi_d, theta_d = self._att_d
        psi_d = setpoint.yaw_rad
        x, xdot = np.empty((3, b)), np.empty((3, b))
        u_pd, u_sc, u_cmd = np.empty((3, b)), np.empty((3, b)), np.empty((4, b))
        thrust = np.empty((b, self._n))
        start = not self._initialised
        if start and self._any_sc:
            self._z1, self._z2 = np.empty((3, b)), np.empty((3, b))
        inside = attitude_mix(st, np.ascontiguousarray(phi_d, float),
                              np.ascontiguousarray(theta_d, float), float(psi_d),
                              float(setpoint.yaw_rate_rad_s), self._gains, self._z1, self._z2,
                              self._use_sc, self._any_sc, start,
                              np.ascontiguousarray(self._u4, float), self._P, self._lo_max,
                              self._hi_min, x, xdot, u_pd, u_sc, u_cmd, thrust,
                              co is not None, self._co_nominal if co is None else co,
                              self._last_x, np.ascontiguousarray(self._last_u))
        u_app, saturated = self._saturate(inside, u_cmd, thrust)
        self._last_x = x
        self._last_u = u_app[:3]
        self._t_prev = t_s
        self._initialised = True
        att_sp = np.empty((b, 3))
        att_sp[:, 0], att_sp[:, 1], att_sp[:, 2] = phi_d, theta_d, psi_d
        self._last_att_sp = att_sp
        return BatchOutput(t_s, thrust, u_app.T, att_sp, u_pd.T, u_sc.T, True, u_cmd.T,
                           saturated)

    def _saturate(self, inside: bool, u_cmd: np.ndarray, thrust: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`Mixer.mix` of the members the fast path (``thrust`` (B, n): ``pinv(M)
        u_cmd``, in place) does not cover: their own mixer. Returns (applied u (4, B),
        saturated (B,))."""
        saturated = np.zeros(self.n_members, dtype=bool)
        if inside:
            return u_cmd, saturated
        ok = ((thrust >= self._lo) & (thrust <= self._hi)).all(axis=1)
        u_app = u_cmd
        if not ok.all():
            u_app = u_cmd.copy()
            for i in np.flatnonzero(~ok).tolist():
                mixer = self.members[i].mixer
                fi, sat_i = mixer.mix(u_cmd[:, i].tolist())
                thrust[i] = fi
                saturated[i] = sat_i
                if sat_i:
                    u_app[:, i] = mixer.applied_u(fi)
        return u_app, saturated

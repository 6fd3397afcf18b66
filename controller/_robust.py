"""The paper's robust tracking controller as a stateful, cheap step function.

Structure (paper Sections 3 and 5):

* position loop, every ``1/position_rate_hz`` (25 Hz): desired roll and pitch from the
  horizontal errors (simplified law or full eq. 4) and the total thrust u4 from the height law
  in its dimensionally consistent form; both held until the next position tick;
* attitude loop, every call (called at ``attitude_rate_hz``, 100 Hz): PD (eq. 9) on
  ``x_i = eta_i - eta_d,i`` and ``x_{i+3}`` = ZYX Euler-angle rates (from the body rates) minus
  the reference rate (0 for roll and pitch: derivative on measurement; ``yaw_rate`` for yaw),
  plus the robust compensator (eq. 12) discretised by zero-order hold, fed the input actually
  applied after the mixer's saturation;
* mixer with thrust limits (:class:`controller.Mixer`);
* landing cut-off: once the height reference has been at or above ``landing_cutoff_m``, a
  reference below it while descending (``v_z,d < 0`` or z_d falling) stops all rotors and
  disarms until :meth:`RobustController.reset`.

The compensator's state is propagated lazily at the start of the next call over the interval
actually elapsed (exact ZOH for that interval; the coefficients for the nominal period are
precomputed, others are computed once and cached).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from taqs.controller._compensator import compensator_state_space, discretize_zoh
from taqs.controller._geometry import RotorGeometry
from taqs.controller._mixer import Mixer
from taqs.controller._params import ControllerGains, NominalVehicle
from taqs.controller._step import (
    attitude_errors, pd_channel, position_targets, propagate_channel, sc_channel, start_channel,
)
from taqs.controller._types import ControlOutput, Setpoint, StateEstimate
from taqs.errors import ConfigError

__all__ = ["RobustController"]

_Coeffs = tuple[tuple[float, ...], ...]


#: ZOH coefficients by (g1, g2, b^N, dt in 1e-7 s): a pure function of them, shared by every
#: controller (a Monte Carlo builds one per realisation; each expm is a BLAS call)
_ZOH_ROWS: dict[tuple[float, float, float, int], tuple[float, ...]] = {}


def _zoh_row(g1: float, g2: float, b_n: float, key: int) -> tuple[float, ...]:
    """(a11, a12, a21, a22, bx1, bu1, bx2, bu2) of one channel over ``key * 1e-7`` s."""
    k = (g1, g2, b_n, key)
    row = _ZOH_ROWS.get(k)
    if row is None:
        A, B = compensator_state_space(g1, g2, b_n)[:2]
        Ad, Bd = discretize_zoh(A, B, key * 1e-7)
        row = (Ad[0, 0], Ad[0, 1], Ad[1, 0], Ad[1, 1], Bd[0, 0], Bd[0, 1], Bd[1, 0], Bd[1, 1])
        if len(_ZOH_ROWS) < 4096:
            _ZOH_ROWS[k] = row
    return row



def period_cached(cache: dict[int, Any], dt_s: float, make: Callable[[int], Any]) -> Any:
    """``cache``'s entry for the period ``dt_s`` (s, keyed to 0.1 us), made by ``make(key)`` on
    a miss and kept while the cache holds fewer than 256 periods (a replay sees a handful)."""
    key = int(round(dt_s * 1e7))
    hit = cache.get(key)
    if hit is None:
        hit = make(key)
        if len(cache) < 256:
            cache[key] = hit
    return hit


class RobustController:
    """Position loop, PD attitude loop with robust compensator, mixer, landing cut-off.

    Parameters
    ----------
    gains : ControllerGains
        All gains (defaults: the paper's Section 5).
    vehicle : NominalVehicle
        Nominal mass, ``b^N`` and thrust limits.
    geometry : RotorGeometry, optional
        Rotor layout; default the '+' frame with the vehicle's arm length and k_f.
    use_compensator : bool
        Add the robust compensator to the PD law (False: PD alone, ``u_sc = 0``).
    position_law : {"simplified", "full", "heading"}
        The horizontal law: the simplified one the paper flies (psi near 0), eq. 4, or the
        simplified law in the heading frame (any yaw; this project's addition).
    attitude_rate_hz, position_rate_hz : float
        Loop rates, Hz (100 and 25 in the paper). ``step`` is expected at the attitude rate.
    landing_cutoff_m : float
        Height reference below which a descent stops the rotors, m (0.2 in the paper).
    mixer_priority : {"attitude", "thrust"}
        What the mixer keeps first when saturating (yaw always last).

    Examples
    --------
    >>> ctrl = RobustController(ControllerGains(), NominalVehicle())
    >>> state = StateEstimate.at_rest()
    >>> ctrl.reset(0.0, state)
    >>> out = ctrl.step(0.0, state, Setpoint.hold((0.0, 0.0, 0.11)))
    >>> round(float(out.u_n[3]), 3)   # hover thrust m g
    14.715
    """

    def __init__(self, gains: ControllerGains | None = None,
                 vehicle: NominalVehicle | None = None,
                 geometry: RotorGeometry | None = None, use_compensator: bool = True,
                 position_law: str = "simplified", *, attitude_rate_hz: float = 100.0,
                 position_rate_hz: float = 25.0, landing_cutoff_m: float = 0.2,
                 mixer_priority: str = "attitude") -> None:
        gains = ControllerGains() if gains is None else gains
        vehicle = NominalVehicle() if vehicle is None else vehicle
        if geometry is None:
            geometry = RotorGeometry.plus(vehicle.arm_length_m, vehicle.k_f_m)
        if not isinstance(gains, ControllerGains):
            raise ConfigError(f"RobustController.gains: expected ControllerGains, "
                              f"got {type(gains).__name__}")
        if not isinstance(vehicle, NominalVehicle):
            raise ConfigError(f"RobustController.vehicle: expected NominalVehicle, "
                              f"got {type(vehicle).__name__}")
        if position_law not in ("simplified", "full", "heading"):
            raise ConfigError("RobustController.position_law: expected 'simplified', 'full' or "
                              f"'heading', got {position_law!r}")
        for name, v in (("attitude_rate_hz", attitude_rate_hz),
                        ("position_rate_hz", position_rate_hz),
                        ("landing_cutoff_m", landing_cutoff_m)):
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"RobustController.{name}: must be positive, got {v!r}")
        self.gains = gains
        self.vehicle = vehicle
        self.geometry = geometry
        self.use_compensator = bool(use_compensator)
        self.position_law = position_law
        self.attitude_period_s = 1.0 / attitude_rate_hz
        self.position_period_s = 1.0 / position_rate_hz
        self.landing_cutoff_m = float(landing_cutoff_m)
        self.mixer = Mixer(geometry, vehicle.thrust_min_n, vehicle.thrust_max_n, mixer_priority)
        pg, ag, cg = gains.position, gains.attitude, gains.compensator
        self._pos = (pg.kxp, pg.kxd, pg.kyp, pg.kyd, pg.kzp, pg.kzd, pg.c_sat)
        self._kp = (ag.k1p, ag.k2p, ag.k3p)
        self._kd = (ag.k1d, ag.k2d, ag.k3d)
        self._g1 = tuple(cg.g1.tolist())
        self._g2 = tuple(cg.g2.tolist())
        self._bn = tuple(vehicle.b_n.tolist())
        self._ksc = tuple(a * b / c for a, b, c in zip(self._g1, self._g2, self._bn))
        self._coeff_cache: dict[int, _Coeffs] = {}
        self._coeffs_nominal = self._coeffs(self.attitude_period_s)
        self._n = geometry.n_rotors
        self._zeros_n = np.zeros(self._n)
        self._armed = False
        self._initialised = False
        self.reset(0.0, None, armed=False)

    # ------------------------------------------------------------------------------------
    def _coeffs(self, dt_s: float) -> _Coeffs:
        """Per channel (a11, a12, a21, a22, bx1, bu1, bx2, bu2) of the ZOH discretisation."""
        return period_cached(self._coeff_cache, dt_s, lambda key: tuple(
            _zoh_row(g1, g2, bn, key) for g1, g2, bn in zip(self._g1, self._g2, self._bn)))

    @property
    def armed(self) -> bool:
        """True while the controller drives the rotors."""
        return self._armed

    @property
    def compensator_state(self) -> np.ndarray:
        """(z_i1, z_i2) per channel, shape (3, 2), after the last step's propagation."""
        return np.array(self._z, dtype=float).reshape(3, 2)

    def reset(self, t_s: float, state: StateEstimate | None = None, *,
              armed: bool = True) -> None:
        """Re-initialise and (by default) arm at time ``t_s``.

        The first :meth:`step` after it runs the position loop at once and sets the
        compensator state so that ``u_sc`` starts at 0 with zero slope (bumpless start).

        Parameters
        ----------
        t_s : float
            Time of arming, s.
        state : StateEstimate, optional
            The state at arming (informational; the first step's state is used).
        armed : bool
            Arm now (default) or stay disarmed (rotors stopped).
        """
        self._armed = bool(armed)
        self._initialised = False
        self._t_prev: float | None = None
        self._t_next_pos = float(t_s)
        self._z = [0.0] * 6
        self._last_x = (0.0, 0.0, 0.0)
        self._last_u = (0.0, 0.0, 0.0)
        self._att_d = (0.0, 0.0)       # phi_d, theta_d held by the position loop
        self._u4 = self.vehicle.hover_thrust_n
        self._zd_prev: float | None = None
        self._zd_was_high = False
        self._last_att_sp = np.zeros(3)

    def disarm(self) -> None:
        """Stop all rotors until the next :meth:`reset`."""
        self._armed = False

    # ------------------------------------------------------------------------------------
    def _disarmed_output(self, t_s: float) -> ControlOutput:
        z4 = np.zeros(4)
        return ControlOutput(t_s, self._zeros_n.copy(), z4, self._last_att_sp.copy(),
                             np.zeros(3), np.zeros(3), False, z4.copy(), False)

    def step(self, t_s: float, state: StateEstimate, setpoint: Setpoint, *,
             attitude_offset_rad: Sequence[float] | None = None,
             u_offset_n: Sequence[float] | None = None) -> ControlOutput:
        """One attitude-loop step (and a position-loop step when one is due).

        Parameters
        ----------
        t_s : float
            Time of the step, s (non-decreasing between calls).
        state : StateEstimate
            Position/velocity in W, ZYX Euler angles, body rates in B.
        setpoint : Setpoint
            References of the position loop.
        attitude_offset_rad : sequence of 3 float, optional
            Added to (phi_d, theta_d, psi_d) of this step (identification excitation), rad.
        u_offset_n : sequence of 3 float, optional
            Added to the commanded u1..u3 of this step (identification excitation), N; it is
            part of the applied input the compensator sees.

        Returns
        -------
        ControlOutput

        Raises
        ------
        taqs.errors.ConfigError
            ``t_s`` went backwards, or the state or setpoint position is not finite (the
            controller's state is left as it was).
        """
        return self.step_values(t_s, state.position_m_W.tolist() + state.velocity_m_s_W.tolist()
                                + state.euler_rad.tolist() + state.body_rates_rad_s.tolist(),
                                setpoint, attitude_offset_rad=attitude_offset_rad,
                                u_offset_n=u_offset_n)

    def step_values(self, t_s: float, state: Sequence[float], setpoint: Setpoint, *,
                    attitude_offset_rad: Sequence[float] | None = None,
                    u_offset_n: Sequence[float] | None = None) -> ControlOutput:
        """:meth:`step` with the state as 12 floats: position (m, W), velocity (m/s, W), ZYX
        Euler angles (rad), body rates (rad/s, B), the fields of a :class:`StateEstimate` in
        order (a replay's fast path: no arrays made to be read back). The same numbers."""
        if self._t_prev is not None and t_s < self._t_prev:
            raise ConfigError(f"RobustController.step: t_s went backwards ({t_s} < "
                              f"{self._t_prev})")
        if not self._armed:
            self._t_prev = t_s
            return self._disarmed_output(t_s)
        px, py, pz, vx, vy, vz, phi, theta, psi, p, q, r = state
        xd, yd, zd = setpoint.position_m_W.tolist()
        total = px + py + pz + vx + vy + vz + phi + theta + psi + p + q + r + xd + yd + zd
        if total - total != 0.0:     # NaN or inf somewhere: never let it into the filter state
            raise ConfigError(f"RobustController.step: non-finite state estimate or setpoint "
                              f"at t_s = {t_s}")
        # -- landing cut-off --------------------------------------------------------------
        vzd = float(setpoint.velocity_m_s_W[2])
        if zd >= self.landing_cutoff_m:
            self._zd_was_high = True
        elif self._zd_was_high and (vzd < 0.0 or (self._zd_prev is not None
                                                   and zd < self._zd_prev)):
            self._armed = False
            self._t_prev = t_s
            return self._disarmed_output(t_s)
        self._zd_prev = zd

        # -- propagate the compensator over the elapsed interval (ZOH of last x and u) -----
        if self._initialised and self.use_compensator:
            self._propagate_compensator(t_s - self._t_prev)  # type: ignore[operator]

        # -- position loop (25 Hz) -----------------------------------------------------------
        if t_s >= self._t_next_pos - 1e-6 or not self._initialised:
            self._position_step(t_s, setpoint, px, py, pz, vx, vy, vz, phi, theta, psi,
                                xd, yd, zd, vzd)

        # -- attitude loop (every call) ------------------------------------------------------
        phi_d, theta_d = self._att_d
        psi_d = setpoint.yaw_rad
        if attitude_offset_rad is not None:
            o1, o2, o3 = (float(v) for v in attitude_offset_rad)
            phi_d, theta_d, psi_d = phi_d + o1, theta_d + o2, psi_d + o3
        x, xdot = attitude_errors((phi, theta, psi), (p, q, r), (phi_d, theta_d, psi_d),
                                  setpoint.yaw_rate_rad_s)
        kp, kd = self._kp, self._kd
        u_pd = (pd_channel(kp[0], kd[0], x[0], xdot[0]), pd_channel(kp[1], kd[1], x[1], xdot[1]),
                pd_channel(kp[2], kd[2], x[2], xdot[2]))
        if self.use_compensator:
            z, k = self._z, self._ksc
            if not self._initialised:
                for i in range(3):
                    z[2 * i], z[2 * i + 1] = start_channel(x[i], xdot[i], self._g2[i])
            u_sc = (sc_channel(k[0], z[1], x[0]), sc_channel(k[1], z[3], x[1]),
                    sc_channel(k[2], z[5], x[2]))
        else:
            u_sc = (0.0, 0.0, 0.0)
        u_cmd = [u_pd[0] + u_sc[0], u_pd[1] + u_sc[1], u_pd[2] + u_sc[2], self._u4]
        if u_offset_n is not None:
            for i, v in enumerate(u_offset_n):
                u_cmd[i] += float(v)
        thrust, saturated = self.mixer.mix(u_cmd)
        # unsaturated: M pinv(M) u = u (rank 4), so the applied input is the command
        u_app = self.mixer.applied_u(thrust) if saturated else u_cmd
        self._last_x = x
        self._last_u = (u_app[0], u_app[1], u_app[2])
        self._t_prev = t_s
        self._initialised = True
        att_sp = np.array((phi_d, theta_d, psi_d))
        self._last_att_sp = att_sp
        return ControlOutput(t_s, np.array(thrust), np.array(u_app), att_sp, np.array(u_pd),
                             np.array(u_sc), True, np.array(u_cmd), saturated)

    def _propagate_compensator(self, dt: float) -> None:
        """The compensator states over ``dt`` s (ZOH of the last x and applied u), in place."""
        if dt > 0.0:
            co = (self._coeffs_nominal if abs(dt - self.attitude_period_s) < 1e-9
                  else self._coeffs(dt))
            z = self._z
            for i in range(3):
                z[2 * i], z[2 * i + 1] = propagate_channel(co[i], z[2 * i], z[2 * i + 1],
                                                           self._last_x[i], self._last_u[i])

    def _position_step(self, t_s: float, setpoint: Setpoint, px: float, py: float, pz: float,
                       vx: float, vy: float, vz: float, phi: float, theta: float, psi: float,
                       xd: float, yd: float, zd: float, vzd: float) -> None:
        """One position-loop step: the attitude setpoint (phi_d, theta_d) and u4 (N) it holds
        until the next one (position m and velocity m/s in W, Euler angles rad)."""
        veh = self.vehicle
        self._att_d, u4 = position_targets(
            self.position_law, (px, py, pz), (vx, vy, vz), (phi, theta, psi), (xd, yd, zd),
            setpoint.velocity_m_s_W.tolist(), setpoint.acceleration_m_s2_W.tolist(),
            self._pos, veh.mass_kg, veh.g_m_s2, veh.hover_thrust_n)
        self._u4 = u4
        self._t_next_pos += self.position_period_s
        if self._t_next_pos <= t_s:
            self._t_next_pos = t_s + self.position_period_s

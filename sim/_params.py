"""True parameters of the simulated TAQS: vehicle, actuators, environment.

The paper's Table 1 is not in the text, so these are X650-class values (paper-notes): a 1.5 kg
'+' quadrotor, 0.325 m arms, 12-inch propellers, thrust-to-weight about 1.9. They are the
*truth* the simulator flies; the controller is given *nominal* values that differ from them
(``nominal_vehicle_metadata``), as the paper's robust design assumes (``rho_i < 1``).

Every field has a unit in its name or its comment and a source: "X650" (typical of the frame
class), "paper" (stated in the paper or paper-notes) or "choice" (a modelling choice).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from taqs.errors import ConfigError

__all__ = [
    "GRAVITY_M_S2",
    "N_PARAMS",
    "WORLDS",
    "SensorParams",
    "VehicleParams",
    "WindParams",
    "WorldParams",
    "pack_params",
]

#: standard gravity (m/s^2)
GRAVITY_M_S2 = 9.80665


def _positive(obj: object, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ConfigError(f"{type(obj).__name__}.{name} must be a positive finite number, "
                              f"not {v!r}")


def _nonnegative(obj: object, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise ConfigError(f"{type(obj).__name__}.{name} must be a finite number >= 0, "
                              f"not {v!r}")


@dataclass(frozen=True)
class VehicleParams:
    """The true vehicle: rigid body, rotors, motors, aerodynamics, landing gear.

    Frames: B is FLU with its origin at the centre of mass (which is where the sonar is, per
    the profile). The rotors sit at the profile's '+' positions *of the frame*, whose geometric
    centre is offset from the centre of mass by ``com_offset_m_B``: that offset is the constant
    disturbance torque ``-r_cg x (0, 0, T)`` of a real airframe.
    """

    mass_kg: float = 1.53                    # X650 with battery and avionics (choice)
    ixx_kg_m2: float = 0.0312                # X650 (choice): b_phi = l/Ixx ~ 10.4
    iyy_kg_m2: float = 0.0334                # X650 (choice), battery along x
    izz_kg_m2: float = 0.0580                # X650 (choice)
    ixy_kg_m2: float = 0.0                   # product of inertia (choice)
    ixz_kg_m2: float = 2.0e-4                # product of inertia: avionics hang below (choice)
    iyz_kg_m2: float = 0.0
    arm_length_m: float = 0.325              # X650 (paper-notes)
    k_f_m: float = 0.0165                    # yaw reaction torque per newton of thrust (X650)
    com_offset_x_m: float = 0.0030           # centre of mass ahead of the frame centre (choice)
    com_offset_y_m: float = -0.0033          # centre of mass right of the frame centre (choice)
    yaw_cant_m: float = 3.0e-4               # yaw torque per N of thrust, canted motors (choice)
    rotor_height_m: float = 0.03             # rotor plane above the centre of mass (X650)
    rotor_radius_m: float = 0.152            # 12-inch propeller (X650)
    thrust_max_n: float = 7.2                # per rotor; T/W ~ 1.9 (X650 with 12" props)
    thrust_min_n: float = 0.0                # per rotor (idle is zero: motors stop)
    motor_tau_s: float = 0.035               # first-order thrust lag (issue: 30 to 40 ms)
    motor_delay_s: float = 0.012             # transport delay ESC + motor (choice)
    drag_xy_n_s_m: float = 0.25              # linear drag in body x and y (choice)
    drag_z_n_s_m: float = 0.40               # linear drag in body z (choice)
    ground_effect_max: float = 1.30          # bound of Cheeseman-Bennett (h/R >= 0.55)
    sonar_height_m: float = 0.11             # centre of mass above the floor at rest (paper)
    gear_half_span_m: float = 0.20           # landing-gear feet at (+-a, 0), (0, +-a) (X650)
    gear_stiffness_n_m: float = 6000.0       # per foot (choice: 1 kHz RK4 resolves it)
    gear_damping_n_s_m: float = 60.0         # per foot (choice: well damped)
    gear_friction: float = 0.8               # Coulomb coefficient feet/floor (choice)
    gear_viscous_n_s_m: float = 80.0         # tangential regularisation of friction (choice)
    #: per-rotor thrust (and reaction torque) factor on the nominal rotor, rotors 1..4
    #: (hard world: 2-4 % scatter; 1 = identical rotors)
    rotor_thrust_scale: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    #: per-rotor factor on ``motor_tau_s`` (hard world: lag scatter)
    rotor_tau_scale: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        if not all(0.5 < float(s) < 1.5 for s in (*self.rotor_thrust_scale,
                                                   *self.rotor_tau_scale)) \
                or len(self.rotor_thrust_scale) != 4 or len(self.rotor_tau_scale) != 4:
            raise ConfigError("VehicleParams.rotor_thrust_scale / rotor_tau_scale: four "
                              "factors in (0.5, 1.5)")
        _positive(self, "mass_kg", "ixx_kg_m2", "iyy_kg_m2", "izz_kg_m2", "arm_length_m",
                  "k_f_m", "rotor_radius_m", "thrust_max_n", "motor_tau_s", "ground_effect_max",
                  "sonar_height_m", "gear_half_span_m", "gear_stiffness_n_m")
        _nonnegative(self, "thrust_min_n", "motor_delay_s", "drag_xy_n_s_m", "drag_z_n_s_m",
                     "rotor_height_m", "gear_damping_n_s_m", "gear_friction",
                     "gear_viscous_n_s_m")
        if self.thrust_min_n >= self.thrust_max_n:
            raise ConfigError("VehicleParams.thrust_min_n must be below thrust_max_n")
        if self.ground_effect_max < 1.0:
            raise ConfigError("VehicleParams.ground_effect_max must be >= 1")
        if 4 * self.thrust_max_n <= self.mass_kg * GRAVITY_M_S2:
            raise ConfigError("VehicleParams.thrust_max_n: four rotors cannot lift mass_kg")
        eig = np.linalg.eigvalsh(self.inertia_kg_m2)
        if eig.min() <= 0:
            raise ConfigError("VehicleParams: the inertia tensor is not positive definite")

    @property
    def inertia_kg_m2(self) -> np.ndarray:
        """The inertia tensor J about the centre of mass in B, shape (3, 3), kg m^2."""
        return np.array([[self.ixx_kg_m2, -self.ixy_kg_m2, -self.ixz_kg_m2],
                         [-self.ixy_kg_m2, self.iyy_kg_m2, -self.iyz_kg_m2],
                         [-self.ixz_kg_m2, -self.iyz_kg_m2, self.izz_kg_m2]])

    @property
    def rotor_positions_m_B(self) -> np.ndarray:
        """Rotor hubs relative to the centre of mass in B, shape (4, 3), m (profile order)."""
        l = self.arm_length_m
        frame = np.array([[-l, 0.0, 0.0], [0.0, l, 0.0], [l, 0.0, 0.0], [0.0, -l, 0.0]])
        frame[:, 2] = self.rotor_height_m
        return frame - np.array([self.com_offset_x_m, self.com_offset_y_m, 0.0])

    @property
    def rotor_spin(self) -> np.ndarray:
        """Sign of each rotor's reaction torque about +z_B, shape (4,): tau_psi = k_f (f1 - f2 + f3 - f4)."""
        return np.array([1.0, -1.0, 1.0, -1.0])

    @property
    def gear_foot_length_m(self) -> float:
        """Length of each landing-gear leg below the centre of mass, m.

        Chosen so that the vehicle resting on the floor with the rotors stopped sits with its
        centre of mass (the sonar) exactly ``sonar_height_m`` above the floor: the legs are the
        static spring compression longer.
        """
        return self.sonar_height_m + self.mass_kg * GRAVITY_M_S2 / (4 * self.gear_stiffness_n_m)

    @property
    def hover_thrust_n(self) -> float:
        """Total thrust that holds the true mass out of ground effect, N."""
        return self.mass_kg * GRAVITY_M_S2

    def b_coefficients(self) -> dict[str, float]:
        """The paper's input gains of the true vehicle at hover (rad/s^2 per N).

        ``b_phi = (J^-1)_xx l``, ``b_theta = (J^-1)_yy l``, ``b_psi = (J^-1)_zz k_f``, and
        ``a_i1`` the inverse-inertia parts (``b_phi = a_phi1 l``, ``b_psi = a_psi1 k_f``).
        """
        jinv = np.linalg.inv(self.inertia_kg_m2)
        l, kf = self.arm_length_m, self.k_f_m
        # with rotor scatter the mixer's differential thrust +-u/(2 l) meets rotors of
        # different strength: the effective lever is the scaled mean of the pair's arms
        ts = np.asarray(self.rotor_thrust_scale, float)
        r = self.rotor_positions_m_B
        l_phi = 0.5 * (r[1, 1] * ts[1] - r[3, 1] * ts[3])
        l_theta = 0.5 * (-r[0, 0] * ts[0] + r[2, 0] * ts[2])
        kf_eff = kf * float(ts.mean())
        return {"b_phi": float(jinv[0, 0] * l_phi), "b_theta": float(jinv[1, 1] * l_theta),
                "b_psi": float(jinv[2, 2] * kf_eff), "a_phi1": float(jinv[0, 0] * l_phi / l),
                "a_theta1": float(jinv[1, 1] * l_theta / l),
                "a_psi1": float(jinv[2, 2] * kf_eff / kf)}

    @property
    def motor_tau_mean_s(self) -> float:
        """The rotors' mean motor time constant, s (what one shared tau_m identifies)."""
        return float(self.motor_tau_s * np.mean(self.rotor_tau_scale))

    def disturbance_torque_hover_n_m_B(self) -> np.ndarray:
        """The constant torque at hover thrust from the centre-of-mass offset, shape (3,), N m, B."""
        t = self.hover_thrust_n
        return np.array([-self.com_offset_y_m * t, self.com_offset_x_m * t,
                         self.yaw_cant_m * t])

    def identifiable(self) -> dict[str, dict[str, object]]:
        """The truth under the names of the identification output (PARAMS.json), with units.

        ``d_*`` are the constant disturbance angular accelerations at hover thrust
        (``J^-1 tau_dist``); ``delay`` is the transport delay from the ``/control`` stamp to the
        motor model's input; ``drag_z`` is ``drag_z_n_s_m / m``.
        """
        b = self.b_coefficients()
        d = np.linalg.solve(self.inertia_kg_m2, self.disturbance_torque_hover_n_m_B())
        strength = float(np.mean(self.rotor_thrust_scale))
        vals = {
            "b_phi": (b["b_phi"], "rad/s^2/N"), "b_theta": (b["b_theta"], "rad/s^2/N"),
            "b_psi": (b["b_psi"], "rad/s^2/N"), "a_phi1": (b["a_phi1"], "rad/s^2/(N m)"),
            "a_theta1": (b["a_theta1"], "rad/s^2/(N m)"), "a_psi1": (b["a_psi1"], "rad/s^2/(N m)"),
            "tau_m": (self.motor_tau_mean_s, "s"), "delay": (self.motor_delay_s, "s"),
            # the rotors' mean strength scales the thrust the commands give (hard world's
            # scatter; 1 for identical rotors): what the height channel identifies
            "mass_eff": (self.mass_kg / strength, "kg"),
            "thrust_to_mass": (strength / self.mass_kg, "1/kg"),
            "d_phi": (float(d[0]), "rad/s^2"), "d_theta": (float(d[1]), "rad/s^2"),
            "d_psi": (float(d[2]), "rad/s^2"),
            "drag_x_n_s_m": (self.drag_xy_n_s_m, "N s/m"),
            "drag_y_n_s_m": (self.drag_xy_n_s_m, "N s/m"),
            "drag_z": (self.drag_z_n_s_m / self.mass_kg, "1/s"),
        }
        return {k: {"value": float(v), "unit": u} for k, (v, u) in vals.items()}

    def to_dict(self) -> dict[str, object]:
        """Every field plus the derived quantities, for the truth JSON."""
        d: dict[str, object] = dict(asdict(self))
        d.update(self.b_coefficients())
        d["inertia_kg_m2"] = self.inertia_kg_m2.tolist()
        d["rotor_positions_m_B"] = self.rotor_positions_m_B.tolist()
        d["rotor_spin"] = self.rotor_spin.tolist()
        for key in ("rotor_thrust_scale", "rotor_tau_scale"):   # hard world only: the kind
            if tuple(getattr(self, key)) == (1.0,) * 4:          # world's truth files stay
                del d[key]
            else:
                d[key] = list(getattr(self, key))
        d["disturbance_torque_hover_n_m_B"] = self.disturbance_torque_hover_n_m_B().tolist()
        d["gear_foot_length_m"] = self.gear_foot_length_m
        return d


@dataclass(frozen=True)
class WindParams:
    """Indoor air: a mean wind plus gusts, each axis a first-order Gauss-Markov process.

    The gust of each axis has standard deviation ``gust_std_m_s`` and correlation time
    ``gust_tau_s`` (a Dryden-like low-pass of white noise); vertical gusts are scaled by
    ``vertical_ratio``.
    """

    mean_x_m_s: float = 0.0                  # W (choice: indoors)
    mean_y_m_s: float = 0.0
    gust_std_m_s: float = 0.15               # draughts of a lab (choice)
    gust_tau_s: float = 2.0
    vertical_ratio: float = 0.3

    def __post_init__(self) -> None:
        _positive(self, "gust_tau_s")
        _nonnegative(self, "gust_std_m_s", "vertical_ratio")


#: the worlds a flight can be flown in (``sim.simulate(world=...)``)
WORLDS = ("kind", "hard")


@dataclass(frozen=True)
class WorldParams:
    """How kind the world is: what real vehicles feel and the kind world leaves out.

    ``WorldParams()`` is the kind world (no rotational process noise, the controller flies
    on the bias-corrected rates, identical rotors). :meth:`hard` draws a hard world
    (docs/deviations.md, "The hard world"):

    - ``gyro_in_loop``: the rate feedback is the logged gyro sample itself, bias and noise
      included (what a real rate loop does); otherwise the estimator's bias-corrected rate.
    - turbulence torques: per body axis a first-order Gauss-Markov (Dryden-like) angular
      acceleration of RMS ``turb_rms_rad_s2`` and correlation time ``turb_tau_s``, applied as
      the torque ``J alpha``;
    - near-ground prop-wash: a further Gauss-Markov angular acceleration (x, y; correlation
      ``ground_tau_s``) of RMS ``ground_rms_rad_s2 exp(-(z - z_rest) / ground_height_m)``,
      scaled by the rotors' share of hover thrust (nothing while they stand still);
    - rotor scatter: drawn into ``VehicleParams.rotor_thrust_scale`` / ``rotor_tau_scale``
      by :meth:`hard` (``rotor_thrust_scatter``, ``rotor_tau_scatter``: relative std).
    """

    name: str = "kind"
    gyro_in_loop: bool = False
    turb_rms_rad_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turb_tau_s: tuple[float, float, float] = (0.3, 0.3, 0.3)
    ground_rms_rad_s2: float = 0.0
    ground_height_m: float = 0.15
    ground_tau_s: float = 0.1
    rotor_thrust_scatter: float = 0.0
    rotor_tau_scatter: float = 0.0

    def __post_init__(self) -> None:
        if self.name not in WORLDS:
            raise ConfigError(f"WorldParams.name: expected one of {', '.join(WORLDS)}, "
                              f"not {self.name!r}")
        if min(self.turb_rms_rad_s2) < 0 or min(self.turb_tau_s) <= 0:
            raise ConfigError("WorldParams: turbulence RMS must be >= 0 and tau > 0")
        _positive(self, "ground_height_m", "ground_tau_s")
        _nonnegative(self, "ground_rms_rad_s2", "rotor_thrust_scatter", "rotor_tau_scatter")

    @property
    def has_torques(self) -> bool:
        return max(self.turb_rms_rad_s2) > 0 or self.ground_rms_rad_s2 > 0

    @classmethod
    def hard(cls, seed: int) -> WorldParams:
        """A hard world drawn from ``seed`` (its own generator: the flight's noise stream is
        untouched). Sizes (docs/deviations.md): x, y turbulence RMS U(0.1, 0.5) rad/s^2 and
        correlation time U(0.15, 0.6) s (issue 12: what an independent simulator and the X500
        leave unexplained); z a tenth of the mean of x and y (no lever arm: turbulence yaws a
        quadrotor only through the rotors' differential inflow); rotor thrust scatter 3 % and
        lag scatter 10 % (relative std); prop-wash 0.4 rad/s^2 RMS at rest height, e-folding
        over 0.15 m (one rotor radius)."""
        rng = np.random.default_rng([int(seed), 12])
        rx, ry = rng.uniform(0.1, 0.5, 2)
        tx, ty, tz = rng.uniform(0.15, 0.6, 3)
        return cls(name="hard", gyro_in_loop=True,
                   turb_rms_rad_s2=(float(rx), float(ry), float((rx + ry) / 20.0)),
                   turb_tau_s=(float(tx), float(ty), float(tz)), ground_rms_rad_s2=0.4,
                   ground_height_m=0.15, ground_tau_s=0.1, rotor_thrust_scatter=0.03,
                   rotor_tau_scatter=0.10)

    def scatter_rotors(self, vehicle: VehicleParams, seed: int) -> VehicleParams:
        """``vehicle`` with rotor thrust and lag factors drawn (unless already set)."""
        from dataclasses import replace
        if self.rotor_thrust_scatter == 0 and self.rotor_tau_scatter == 0:
            return vehicle
        if (tuple(vehicle.rotor_thrust_scale) != (1.0,) * 4
                or tuple(vehicle.rotor_tau_scale) != (1.0,) * 4):
            return vehicle
        rng = np.random.default_rng([int(seed), 13])
        ts = np.clip(1.0 + self.rotor_thrust_scatter * rng.standard_normal(4), 0.9, 1.1)
        tt = np.clip(1.0 + self.rotor_tau_scatter * rng.standard_normal(4), 0.7, 1.3)
        a, b, c, d = (float(v) for v in ts)
        e, f, g, h = (float(v) for v in tt)
        return replace(vehicle, rotor_thrust_scale=(a, b, c, d), rotor_tau_scale=(e, f, g, h))

    def draw_torques(self, rng: np.random.Generator, n: int, dt_s: float
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Unit-free draws of the flight: turbulence (n, 3) rad/s^2 and the unit prop-wash
        process (n, 2) (scaled by the loop with height and thrust). Exact discretisation."""
        out = np.zeros((n, 3))
        gnd = np.zeros((n, 2))
        if not self.has_torques:
            return out, gnd
        rms = np.asarray(self.turb_rms_rad_s2, float)
        a = np.exp(-dt_s / np.asarray(self.turb_tau_s, float))
        e = rng.standard_normal((n, 3)) * rms * np.sqrt(1 - a * a)
        ag = math.exp(-dt_s / self.ground_tau_s)
        eg = rng.standard_normal((n, 2)) * math.sqrt(1 - ag * ag)
        out[0] = rng.standard_normal(3) * rms
        gnd[0] = rng.standard_normal(2)
        for k in range(1, n):
            out[k] = a * out[k - 1] + e[k]
            gnd[k] = ag * gnd[k - 1] + eg[k]
        return out, gnd


@dataclass(frozen=True)
class SensorParams:
    """Sensor models (log-profile): noise, biases, rates, failure modes.

    Standard deviations are per sample; random walks are per square-root second.
    """

    imu_rate_hz: float = 100.0               # paper
    gyro_noise_rad_s: float = 0.004          # MEMS gyro at 100 Hz (choice)
    gyro_bias_init_rad_s: float = 0.01       # turn-on bias std (choice)
    gyro_bias_rw_rad_s_sqrt_s: float = 2e-4  # bias random walk (choice)
    accel_noise_m_s2: float = 0.06           # with propeller vibration (choice)
    accel_bias_init_m_s2: float = 0.04       # turn-on bias std (choice)
    accel_bias_rw_m_s2_sqrt_s: float = 5e-4
    mag_rate_hz: float = 50.0                # profile
    mag_field_t: float = 50e-6               # site field strength (choice: mid latitude)
    mag_inclination_rad: float = math.radians(60.0)   # dip, positive downwards (choice)
    mag_declination_rad: float = math.radians(-6.0)   # magnetic north east of true north
    w_heading_rad: float = math.radians(35.0)          # azimuth of W's x axis from true north
    mag_noise_t: float = 0.4e-6
    mag_hard_iron_t: tuple[float, float, float] = (1.5e-6, -1.0e-6, 0.8e-6)   # B (choice)
    sonar_rate_hz: float = 20.0              # profile
    sonar_noise_m: float = 0.004
    sonar_min_m: float = 0.05
    sonar_max_m: float = 4.0
    sonar_max_tilt_rad: float = math.radians(25.0)    # beyond it the echo is lost
    sonar_dropout_prob: float = 0.02         # no echo (reported as NaN)
    sonar_spike_prob: float = 0.01           # multipath: a uniform reading in [min, max]
    flow_rate_hz: float = 25.0               # profile
    flow_noise_rad_s: float = 0.02
    flow_min_height_m: float = 0.15          # lens out of focus below (ADNS2610 + lens)
    flow_full_height_m: float = 0.30         # full quality above
    flow_quality_threshold: int = 40         # below it the sensor reports garbage
    flow_dropout_prob: float = 0.01          # quality 0 frames
    poor_texture_center_m: tuple[float, float] = (-1.0, -2.0)   # W: a glossy patch of floor
    poor_texture_radius_m: float = 0.6
    camera_rate_hz: float = 20.0             # profile: 10 to 25 Hz
    camera_noise_m: float = 0.015
    camera_dropout_prob: float = 0.03

    def __post_init__(self) -> None:
        _positive(self, "imu_rate_hz", "mag_rate_hz", "sonar_rate_hz", "flow_rate_hz",
                  "camera_rate_hz", "mag_field_t", "sonar_min_m", "sonar_max_m",
                  "flow_full_height_m")
        _nonnegative(self, "gyro_noise_rad_s", "gyro_bias_init_rad_s",
                     "gyro_bias_rw_rad_s_sqrt_s", "accel_noise_m_s2", "accel_bias_init_m_s2",
                     "accel_bias_rw_m_s2_sqrt_s", "mag_noise_t", "sonar_noise_m",
                     "flow_noise_rad_s", "camera_noise_m", "poor_texture_radius_m",
                     "flow_min_height_m")
        for name in ("sonar_dropout_prob", "sonar_spike_prob", "flow_dropout_prob",
                     "camera_dropout_prob"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"SensorParams.{name} must be in [0, 1], not {v!r}")
        if self.sonar_min_m >= self.sonar_max_m:
            raise ConfigError("SensorParams.sonar_min_m must be below sonar_max_m")
        if self.flow_min_height_m >= self.flow_full_height_m:
            raise ConfigError("SensorParams.flow_min_height_m must be below flow_full_height_m")
        for name in ("imu_rate_hz", "mag_rate_hz", "sonar_rate_hz", "flow_rate_hz",
                     "camera_rate_hz"):
            ratio = 100.0 / getattr(self, name)
            if abs(ratio - round(ratio)) > 1e-9:
                raise ConfigError(f"SensorParams.{name} must divide 100 Hz (the loop rate)")

    def mag_field_T_W(self) -> np.ndarray:
        """The site's magnetic field in W (z up, x = the initial heading), shape (3,), tesla."""
        h = self.mag_field_t * math.cos(self.mag_inclination_rad)
        down = self.mag_field_t * math.sin(self.mag_inclination_rad)
        ang = self.w_heading_rad - self.mag_declination_rad  # magnetic north, CCW from x_W
        return np.array([h * math.cos(ang), h * math.sin(ang), -down])


# layout of the flat parameter vector the compiled plant reads (numba takes no dataclasses)
_P_NAMES = ("mass", "g", "jxx", "jxy", "jxz", "jyy", "jyz", "jzz",
            "ji00", "ji01", "ji02", "ji10", "ji11", "ji12", "ji20", "ji21", "ji22",
            "r1x", "r1y", "r1z", "r2x", "r2y", "r2z", "r3x", "r3y", "r3z", "r4x", "r4y", "r4z",
            "s1", "s2", "s3", "s4", "kf", "yaw_cant", "rotor_radius", "ge_max",
            "motor_tau", "fmin", "fmax", "drag_xy", "drag_z",
            "foot_len", "gear_span", "gear_k", "gear_c", "gear_mu", "gear_cv",
            "ts1", "ts2", "ts3", "ts4", "tt1", "tt2", "tt3", "tt4")
N_PARAMS = len(_P_NAMES)
P = {name: i for i, name in enumerate(_P_NAMES)}


def pack_params(v: VehicleParams) -> np.ndarray:
    """The vehicle as the flat float64 vector (``N_PARAMS``,) of the compiled plant."""
    j = v.inertia_kg_m2
    ji = np.linalg.inv(j)
    r = v.rotor_positions_m_B
    vals = [v.mass_kg, GRAVITY_M_S2, j[0, 0], j[0, 1], j[0, 2], j[1, 1], j[1, 2], j[2, 2],
            *ji.ravel().tolist(), *r.ravel().tolist(), *v.rotor_spin.tolist(), v.k_f_m,
            v.yaw_cant_m, v.rotor_radius_m, v.ground_effect_max, v.motor_tau_s,
            v.thrust_min_n, v.thrust_max_n, v.drag_xy_n_s_m, v.drag_z_n_s_m,
            v.gear_foot_length_m, v.gear_half_span_m, v.gear_stiffness_n_m,
            v.gear_damping_n_s_m, v.gear_friction, v.gear_viscous_n_s_m,
            *[float(a) for a in v.rotor_thrust_scale], *[float(a) for a in v.rotor_tau_scale]]
    out = np.array(vals, dtype=np.float64)
    assert out.shape == (N_PARAMS,)  # internal layout invariant, not user input
    return out


"""Parameters of the LEO attitude and health management task (paper Sec. IV.B, Eqs. 17-19).

Published values (paper and its first author's code, ``shared/reference/parameters.md``): the
epoch 2021 MAY 04 07:47:48.965 UTC; a = 6371 + 500 km; the random orbit ranges; the 330 kg
1.38 x 1.04 x 1.58 m box; three Honeywell HR16 wheels (50 N m s) on the body axes with initial
speeds U(-800, 800) rpm; MRP feedback K = 7, P = 35 with the integral term off; eight MOOG
Monarc-1 thrusters with thruster momentum management at hs_min = 4 N m s and a 0.002 s minimum
firing time; a 20 Wh battery starting at U(8, 20) Wh; a 0.06 m^2 panel at 20 % efficiency; a
5 W load; a disturbance torque of about 2e-4 N m; decisions of 180 s; 540 decisions; the failure
wheel speed of 3000 rpm (the code's value; the paper's Eq. 17 says 250 rad/s).

Choices of ours (not published):

* **Geometry.** The box's height h = 1.58 m lies along body x, its width w = 1.38 m along y and
  its depth d = 1.04 m along z, so that I = m/12 diag(w^2 + d^2, d^2 + h^2, w^2 + h^2)
  (parameters.md) is the inertia of that box. The panel normal is body -y (the paper's first
  choice); sun pointing turns it to the Sun, so either sign sees the Sun equally.
* **Disturbance torque.** Constant in the body frame, 2e-4 N m along (1, -1, 1)/sqrt(3) (the
  paper gives only the magnitude); it builds wheel momentum in every mode.
* **Thrusters.** Eight Monarc-1 in four opposed pairs near the +-y faces (r = (+-0.04, +-0.69,
  +-0.52) m), firing tangentially in the x-y plane: each pair is a pure couple and the four
  couple axes (+-0.37, +-0.37, +-0.46) N m per newton of thrust span all torques with
  non-negative forces, as ``thrForceMapping`` with ``thrForceSign = +1`` requires.
* **Dumping cadence.** ``thrMomentumDumping`` fires at most one control period (1 s) and then
  waits ``desat_wait_periods`` = 4 control periods for the wheels to re-stabilise (bsk_rl's
  default).
* **Integration steps.** Dynamics ``dynamics_dt_s`` = 1 s (the paper's 0.1 s costs 7x) and
  flight software ``fsw_dt_s`` = 1 s; desaturation decisions are integrated at
  ``desat_dynamics_dt_s`` = 0.1 s, because Basilisk's thruster effector sees a pulse's on-time
  only at the integrator's sub-steps (at 1 s a 0.57 N m s dump came out 68 % off).
* **Initial attitude of random ICs.** Uniform on SO(3) with body rates uniform in a ball of
  ``initial_rate_max_rad_s`` = 1e-4 rad/s (bsk_rl's ``random_tumble``); the demonstration IC
  starts at sigma_BN = 0 at rest ("static attitude").
* **Demonstration orbit.** e = 1e-4, i = 45 deg, RAAN = 45 deg (published); argument of
  perigee and true anomaly 0 (not published).
* **Gravity.** Earth point mass by default (mu = 398600.436 km^3/s^2, R = 6378.1366 km:
  Basilisk's values); ``earth_j2 = EARTH_J2`` adds the J2 zonal term (Basilisk's
  spherical-harmonics model with explicit coefficients, no data file). J2 moves the node by
  about 6 deg over an episode at i = 45 deg, which shifts the eclipse pattern slowly but not
  the task. Drag is left out: at 500 km the published exponential atmosphere (1.22 kg/m^3,
  8 km scale height) gives a density of ~1e-27 kg/m^3, so its force and torque are nil.
* **Gravity-gradient torque** (``gravity_gradient``, off by default). L_gg = 3 mu / |r|^5
  r_B x (I r_B) (r_B the position in body axes; Basilisk's ``GravityGradientEffector``).
  For this box at 500 km it is at most 3/2 n^2 (I_z - I_x) = 7.2e-5 N m (n^2 = mu / r^3,
  at a 45 deg tilt of the radial direction between the extreme axes), about a third of the
  disturbance torque, and zero in exact nadir pointing (the radial direction is a principal
  axis), so it acts in sun pointing and during slews. The paper's
  setup does not list it: Fig. 8's block diagram and the published parameters name gravity,
  eclipse, the solar panel, the battery, drag and a disturbance torque of ~2e-4 N m, but no
  gravity-gradient effector, so it stays off by default to reproduce that setup; turn it on
  to study the systemic error it adds (paper Sec. V.C).
* **Initial conditions beyond a failure limit** (a wheel above ``wheel_speed_limit_rpm``, an
  empty battery, or more charge than the capacity) are refused by both backends
  (:meth:`LEOParams.check_initial_condition`): such an episode would fail before the agent
  acts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from opsrl.tasks.base import ConfigError, Params

# Thruster octet (module docstring): four opposed pairs, each a pure couple; MOOG Monarc-1
# (Basilisk's simIncludeThruster: 0.9 N).
_THR_X, _THR_Y, _THR_Z = 0.04, 0.69, 0.52
_C = math.sqrt(0.5)
THRUSTER_POS_B = (
    (_THR_X, -_THR_Y, _THR_Z),
    (_THR_X, -_THR_Y, -_THR_Z),
    (-_THR_X, -_THR_Y, _THR_Z),
    (-_THR_X, -_THR_Y, -_THR_Z),
    (-_THR_X, _THR_Y, _THR_Z),
    (-_THR_X, _THR_Y, -_THR_Z),
    (_THR_X, _THR_Y, _THR_Z),
    (_THR_X, _THR_Y, -_THR_Z),
)
THRUSTER_DIR_B = (
    (-_C, _C, 0.0),
    (-_C, _C, 0.0),
    (_C, _C, 0.0),
    (_C, _C, 0.0),
    (_C, -_C, 0.0),
    (_C, -_C, 0.0),
    (-_C, -_C, 0.0),
    (-_C, -_C, 0.0),
)


THRUSTER_MAX_N = 0.9

MODE_NAMES: tuple[str, ...] = ("science", "charge", "desaturation")
EARTH_J2 = 1.082616e-3  # Basilisk astroConstants.J2_EARTH


@dataclass(frozen=True)
class LEOInitialCondition:
    """One spacecraft's initial condition (angles in degrees, as users state them).

    Attributes:
        sma_km, ecc, inc_deg, raan_deg, argp_deg, true_anomaly_deg: classical elements.
        wheel_speed_rpm: (3,) initial wheel speeds about body x, y, z [rpm].
        stored_charge_wh: initial battery charge [W h].
        sigma_bn: (3,) initial body-to-inertial attitude, MRP.
        omega_bn_rad_s: (3,) initial body rate w.r.t. inertial, body frame [rad/s].
    """

    sma_km: float
    ecc: float
    inc_deg: float
    raan_deg: float
    argp_deg: float
    true_anomaly_deg: float
    wheel_speed_rpm: tuple[float, float, float]
    stored_charge_wh: float
    sigma_bn: tuple[float, float, float] = (0.0, 0.0, 0.0)
    omega_bn_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in (
            "sma_km",
            "ecc",
            "inc_deg",
            "raan_deg",
            "argp_deg",
            "true_anomaly_deg",
            "stored_charge_wh",
        ):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ConfigError(name, v, "must be a finite number")
        for name in ("wheel_speed_rpm", "sigma_bn", "omega_bn_rad_s"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                raise ConfigError(name, v, "must be three finite numbers")
        if self.sma_km <= 0:
            raise ConfigError("sma_km", self.sma_km, "must be > 0")
        if not 0 <= self.ecc < 1:
            raise ConfigError("ecc", self.ecc, "must be in [0, 1)")
        if self.stored_charge_wh < 0:
            raise ConfigError("stored_charge_wh", self.stored_charge_wh, "must be >= 0")


@dataclass(frozen=True)
class LEOParams(Params):
    """All constants of the LEO task in one frozen dataclass (SI units named in fields)."""

    # Epoch and Earth
    epoch_utc: str = "2021-05-04T07:47:48.965"
    mu_earth_m3_s2: float = 3.98600436e14
    earth_radius_km: float = 6378.1366
    earth_j2: float = 0.0  # 0: point mass; EARTH_J2: with the J2 zonal term
    gravity_gradient: bool = False  # Earth's gravity-gradient torque (module docstring)
    # Orbit (random ICs draw e, i, RAAN, argp, f; sma is fixed)
    sma_km: float = 6371.0 + 500.0
    ecc_max: float = 0.05
    inc_max_deg: float = 90.0
    # Spacecraft hub (Table 5 varies mass_kg over 200-400 kg)
    mass_kg: float = 330.0
    width_m: float = 1.38
    depth_m: float = 1.04
    height_m: float = 1.58
    # Reaction wheels (Honeywell HR16)
    wheel_max_momentum_nms: float = 50.0
    wheel_init_speed_max_rpm: float = 800.0
    wheel_speed_limit_rpm: float = 3000.0
    # Attitude control (mrpFeedback, integral off)
    mrp_k_nm: float = 7.0
    mrp_p_nms: float = 35.0
    # Desaturation (thrMomentumManagement / thrMomentumDumping, MOOG Monarc-1)
    hs_min_nms: float = 4.0
    thruster_min_fire_s: float = 0.002
    desat_wait_periods: int = 4
    # Power (Table 5 varies load_w over 3-7 W)
    battery_capacity_wh: float = 20.0
    charge_init_min_wh: float = 8.0
    charge_init_max_wh: float = 20.0
    # The load stays at the authors' 5 W (parameters.md; the middle of Table 5's 3-7 W). At
    # 5 W science in sunlight is nearly power-neutral (-0.015 Wh per decision, measured), so
    # a greedy-safe mode choice loses little and foresight adds ~0 over the heuristic (README,
    # Results). At 7 W (`--param load_w=7`, Table 5's upper end) it drains 0.12 Wh per
    # decision and planning ahead pays; that is a documented variant, not the default, so
    # that the nominal task stays the paper's and nothing is tuned to reproduce its numbers.
    load_w: float = 5.0
    panel_area_m2: float = 0.06
    panel_efficiency: float = 0.20
    panel_normal_b: tuple[float, float, float] = (0.0, -1.0, 0.0)
    # Environment
    disturbance_torque_nm: tuple[float, float, float] = (
        2e-4 / math.sqrt(3.0),
        -2e-4 / math.sqrt(3.0),
        2e-4 / math.sqrt(3.0),
    )
    # Timing
    decision_dt_s: float = 180.0
    n_decisions: int = 540
    dynamics_dt_s: float = 1.0
    desat_dynamics_dt_s: float = 0.1
    fsw_dt_s: float = 1.0
    # Initial attitude of random ICs
    initial_rate_max_rad_s: float = 1e-4
    # Demonstration initial condition (parameters.md)
    demo_ecc: float = 1e-4
    demo_inc_deg: float = 45.0
    demo_raan_deg: float = 45.0
    demo_argp_deg: float = 0.0
    demo_true_anomaly_deg: float = 0.0
    demo_wheel_speed_rpm: float = 400.0
    demo_charge_wh: float = 15.0
    # Which initial conditions ``sample`` draws
    ic: Literal["demo", "random"] = "random"

    _positive: ClassVar[tuple[str, ...]] = (
        "mu_earth_m3_s2",
        "earth_radius_km",
        "sma_km",
        "mass_kg",
        "width_m",
        "depth_m",
        "height_m",
        "wheel_max_momentum_nms",
        "wheel_speed_limit_rpm",
        "mrp_k_nm",
        "mrp_p_nms",
        "battery_capacity_wh",
        "panel_area_m2",
        "panel_efficiency",
        "decision_dt_s",
        "n_decisions",
        "dynamics_dt_s",
        "desat_dynamics_dt_s",
        "fsw_dt_s",
        "desat_wait_periods",
    )
    _non_negative: ClassVar[tuple[str, ...]] = (
        "earth_j2",
        "ecc_max",
        "inc_max_deg",
        "wheel_init_speed_max_rpm",
        "hs_min_nms",
        "thruster_min_fire_s",
        "charge_init_min_wh",
        "charge_init_max_wh",
        "load_w",
        "initial_rate_max_rad_s",
        "demo_ecc",
        "demo_wheel_speed_rpm",
        "demo_charge_wh",
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("n_decisions", "desat_wait_periods"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool):
                raise ConfigError(name, v, "must be an integer")
        if not isinstance(self.gravity_gradient, bool):
            raise ConfigError("gravity_gradient", self.gravity_gradient, "must be true or false")
        for name in ("panel_normal_b", "disturbance_torque_nm"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                raise ConfigError(name, v, "must be three finite numbers")
        if abs(math.hypot(*self.panel_normal_b) - 1.0) > 1e-9:
            raise ConfigError("panel_normal_b", self.panel_normal_b, "must be a unit vector")
        if self.ecc_max >= 1 or self.demo_ecc >= 1:
            raise ConfigError("ecc_max", self.ecc_max, "eccentricities must be < 1")
        if self.sma_km * (1.0 - max(self.ecc_max, self.demo_ecc)) <= self.earth_radius_km:
            raise ConfigError("sma_km", self.sma_km, "perigee would be inside the Earth")
        if self.panel_efficiency > 1:
            raise ConfigError("panel_efficiency", self.panel_efficiency, "must be <= 1")
        self._check_charges()
        self.check_divides("dynamics_dt_s", "decision_dt_s")
        self.check_divides("dynamics_dt_s", "fsw_dt_s")
        self.check_divides("fsw_dt_s", "decision_dt_s")
        self.check_divides("desat_dynamics_dt_s", "fsw_dt_s")

    def _check_charges(self) -> None:
        """Initial-charge ranges within the battery: min <= max <= capacity, demo <= capacity."""
        if self.charge_init_min_wh > self.charge_init_max_wh:
            raise ConfigError(
                "charge_init_min_wh", self.charge_init_min_wh, "must be <= charge_init_max_wh"
            )
        if self.charge_init_max_wh > self.battery_capacity_wh:
            raise ConfigError(
                "charge_init_max_wh", self.charge_init_max_wh, "must be <= battery_capacity_wh"
            )
        if self.demo_charge_wh > self.battery_capacity_wh:
            raise ConfigError(
                "demo_charge_wh", self.demo_charge_wh, "must be <= battery_capacity_wh"
            )

    # -- derived values ------------------------------------------------------------------
    @property
    def inertia_kg_m2(self) -> np.ndarray:
        """(3, 3) hub inertia about its centre of mass, body frame (box, see module doc)."""
        m, w, d, h = self.mass_kg, self.width_m, self.depth_m, self.height_m
        return np.diag([m / 12 * (w**2 + d**2), m / 12 * (d**2 + h**2), m / 12 * (w**2 + h**2)])

    @property
    def battery_capacity_j(self) -> float:
        """Battery capacity [J] (Basilisk's ``simpleBattery`` unit)."""
        return self.battery_capacity_wh * 3600.0

    @property
    def wheel_speed_limit_rad_s(self) -> float:
        """Wheel over-speed failure limit [rad/s]."""
        return self.wheel_speed_limit_rpm * 2.0 * math.pi / 60.0

    @property
    def orbit_period_s(self) -> float:
        """Keplerian period of the ``sma_km`` orbit, 2 pi sqrt(a^3 / mu) [s]."""
        return 2.0 * math.pi * math.sqrt((self.sma_km * 1e3) ** 3 / self.mu_earth_m3_s2)

    @property
    def episode_duration_s(self) -> float:
        """Simulated time of a full episode, ``decision_dt_s * n_decisions`` [s]."""
        return self.decision_dt_s * self.n_decisions

    # -- initial conditions --------------------------------------------------------------
    def check_initial_condition(self, ic: LEOInitialCondition) -> None:
        """ConfigError if ``ic`` starts beyond a failure limit (paper Eq. 17's R) or overfull.

        Refused: any wheel faster than ``wheel_speed_limit_rpm``, a stored charge <= 0 W h
        (an empty battery) or above ``battery_capacity_wh``.
        """
        w = max(abs(x) for x in ic.wheel_speed_rpm)
        if w > self.wheel_speed_limit_rpm:
            raise ConfigError(
                "wheel_speed_rpm",
                ic.wheel_speed_rpm,
                f"starts beyond the failure limit wheel_speed_limit_rpm="
                f"{self.wheel_speed_limit_rpm:g} (the episode would fail at once)",
            )
        if ic.stored_charge_wh <= 0.0:
            raise ConfigError(
                "stored_charge_wh",
                ic.stored_charge_wh,
                "starts with an empty battery (the episode would fail at once)",
            )
        if ic.stored_charge_wh > self.battery_capacity_wh:
            raise ConfigError(
                "stored_charge_wh",
                ic.stored_charge_wh,
                f"exceeds battery_capacity_wh={self.battery_capacity_wh}",
            )

    def demonstration_ic(self) -> LEOInitialCondition:
        """The fixed IC of Table 4 'Demonstration' (parameters.md)."""
        w = self.demo_wheel_speed_rpm
        return LEOInitialCondition(
            sma_km=self.sma_km,
            ecc=self.demo_ecc,
            inc_deg=self.demo_inc_deg,
            raan_deg=self.demo_raan_deg,
            argp_deg=self.demo_argp_deg,
            true_anomaly_deg=self.demo_true_anomaly_deg,
            wheel_speed_rpm=(w, w, w),
            stored_charge_wh=self.demo_charge_wh,
        )

    def sample(self, rng: np.random.Generator) -> LEOInitialCondition:
        """One initial condition: the demonstration IC (``ic='demo'``) or a random one.

        Random ICs (parameters.md): e ~ U(0, ecc_max), i ~ U(-inc_max, inc_max) deg, RAAN, argp,
        f ~ U(0, 360) deg, wheel speeds ~ U(-800, 800) rpm, charge ~ U(8, 20) Wh; attitude
        uniform on SO(3), body rate uniform in a ball of ``initial_rate_max_rad_s``.
        """
        if self.ic == "demo":
            return self.demonstration_ic()
        e = rng.uniform(0.0, self.ecc_max)
        inc = rng.uniform(-self.inc_max_deg, self.inc_max_deg)
        raan, argp, f = rng.uniform(0.0, 360.0, size=3)
        wheels = rng.uniform(-self.wheel_init_speed_max_rpm, self.wheel_init_speed_max_rpm, 3)
        charge = rng.uniform(self.charge_init_min_wh, self.charge_init_max_wh)
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        if q[0] < 0:  # short-rotation MRP set, |sigma| <= 1
            q = -q
        sigma = q[1:] / (1.0 + q[0])
        direction = rng.standard_normal(3)
        direction /= np.linalg.norm(direction)
        omega = direction * self.initial_rate_max_rad_s * rng.uniform() ** (1.0 / 3.0)
        return LEOInitialCondition(
            sma_km=self.sma_km,
            ecc=float(e),
            inc_deg=float(inc),
            raan_deg=float(raan),
            argp_deg=float(argp),
            true_anomaly_deg=float(f),
            wheel_speed_rpm=(float(wheels[0]), float(wheels[1]), float(wheels[2])),
            stored_charge_wh=float(charge),
            sigma_bn=(float(sigma[0]), float(sigma[1]), float(sigma[2])),
            omega_bn_rad_s=(float(omega[0]), float(omega[1]), float(omega[2])),
        )

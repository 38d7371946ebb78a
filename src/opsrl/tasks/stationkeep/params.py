"""Parameters of the Mars stationkeeping task (paper Sec. IV.A, Eqs. 10-16).

Published values come from the paper and its authors' code (``shared/reference/parameters.md``):
Mars mu, J2 and radius; orbits; the control gains of Eq. 13 (K1 = 0.01 I, K2 = 0.1 I); the
estimator's A_est = -0.1 I (Eq. 15), process noise Q = 0.001 I per second (Eq. 14) and post-OD
covariance 0.05 I; the 300 s decision interval; the "simple-science" variant's 100 decisions and
initial estimate at a = 7110 km (the variant behind the paper's Table 4 and Fig. 10).

Choices of ours (not published; made as a flight-dynamics engineer would):

* **Units of P and Q.** The published 0.05 and 0.001 are read as km^2 and km^2/s for the
  position block (post-OD 1-sigma 224 m, growing to ~1.7 km an hour after the last OD: typical
  of a Mars orbiter between tracking passes). The velocity block is the position block times
  n^2 (n = reference mean motion), i.e. velocity uncertainty ~ n x position uncertainty as for
  orbit-determination errors (224 m <-> 7.7 cm/s); an unscaled 0.05 (km/s)^2 would be a
  0.22 km/s velocity error, absurd after an OD arc. P stays diagonal (Q and the post-OD P are).
* **Sensor noise q of Eq. 15.** White, intensity 2|a_est| P_post, so the OD mode's stationary
  estimation error is distributed exactly as the covariance it reports (N(0, P_post)).
* **Initial covariance.** 100 km^2 (1-sigma 10 km), matching the demonstration IC's 10 km
  error in semi-major axis of the initial estimate.
* **Critical bounds (failure, Eq. 16).** True position error |e_s| > 100 km or estimated control
  error |e_c| > 100 km ends the episode with reward -1. The demonstration IC starts 71 km
  along-track of the reference (a 0.01 rad phase offset), so there is margin for one
  estimate-then-burn cycle but not for idling.
* **Linear regimes (Sec. IV.A.1: "these modes fail to operate if the respective error state
  falls outside of a specified bound").** The burn (Eq. 13) only engages when the estimated
  control error is within 80 km; the orbit-determination filter only converges when the true
  estimation error is within 50 km (outside it the estimate coasts and P keeps growing).
* **Science reward.** At the end of a science decision: (1 / n_decisions) / (1 + (|e_s|/L)^2),
  L = 1 km, so a perfect episode scores at most 1 (paper Sec. IV.B's normalisation).
* **Integration.** The paper integrates everything with RK4 at 1 s (5 s in the science
  variant). Here the closed-loop control error and the estimation error have exact linear
  solutions (matrix exponentials), and in control mode the truth is integrated as the
  estimation error e_est = x - x_hat, in which the burn cancels. What remains to integrate
  (two-body reference and estimate, J2 truth) varies on the orbital time scale (~5 h), so RK4
  at 60 s is accurate to 0.2 m per orbit (tested against scipy's
  ``solve_ivp`` at rtol 1e-10).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from opsrl.astro import elements_to_rv, mean_motion_rad_s
from opsrl.tasks.base import ConfigError, Params


@dataclass(frozen=True)
class StationkeepIC:
    """One spacecraft's initial condition: truth, reference and estimate states (km, km/s)."""

    x_true: np.ndarray
    x_ref: np.ndarray
    x_est: np.ndarray


@dataclass(frozen=True)
class StationkeepParams(Params):
    """All constants of the stationkeeping task in one frozen dataclass (km, s, rad)."""

    # Mars (parameters.md)
    mu_km3_s2: float = 42828.314
    j2: float = 1960.45e-6
    radius_km: float = 3396.19
    # Robustness knobs (paper Table 5)
    j2_scale: float = 1.0
    q_scale: float = 1.0
    # Timing
    decision_dt_s: float = 300.0
    integrator_dt_s: float = 60.0
    n_decisions: int = 100
    # Control law, Eq. 13
    k1_per_s2: float = 0.01
    k2_per_s: float = 0.1
    # Estimator, Eqs. 14-15
    a_est_per_s: float = -0.1
    q_pos_km2_s: float = 0.001
    p_post_od_pos_km2: float = 0.05
    p0_pos_km2: float = 100.0
    # Failure and linear-regime bounds (ours, see module docstring)
    state_error_crit_km: float = 100.0
    control_error_crit_km: float = 100.0
    control_linear_limit_km: float = 80.0
    od_linear_limit_km: float = 50.0
    # Reward and observation scales
    science_length_km: float = 1.0
    obs_length_km: float = 10.0
    # Demonstration initial condition (parameters.md, science variant)
    truth_sma_km: float = 7100.0
    truth_ecc: float = 0.01
    ref_sma_km: float = 7105.0
    ref_true_anomaly_rad: float = 0.01
    est_sma_km: float = 7110.0
    # Random initial conditions (``sample`` with ic='random', and the jitted trainer's sampler
    # :mod:`.functional`): uniform bounds of the truth's elements and the reference's offsets
    ic_sma_min_km: float = 7050.0
    ic_sma_max_km: float = 7150.0
    ic_ecc_max: float = 0.02
    ic_inc_max_deg: float = 60.0
    ic_ref_sma_offset_max_km: float = 10.0
    ic_ref_phase_offset_max_rad: float = 0.01
    # Which initial conditions ``sample`` draws
    ic: Literal["demo", "random"] = "random"

    _positive: ClassVar[tuple[str, ...]] = (
        "mu_km3_s2",
        "radius_km",
        "decision_dt_s",
        "integrator_dt_s",
        "n_decisions",
        "k1_per_s2",
        "k2_per_s",
        "p_post_od_pos_km2",
        "p0_pos_km2",
        "state_error_crit_km",
        "control_error_crit_km",
        "control_linear_limit_km",
        "od_linear_limit_km",
        "science_length_km",
        "obs_length_km",
        "truth_sma_km",
        "ref_sma_km",
        "est_sma_km",
        "ic_sma_min_km",
    )
    _non_negative: ClassVar[tuple[str, ...]] = (
        "j2",
        "j2_scale",
        "q_scale",
        "q_pos_km2_s",
        "truth_ecc",
        "ic_ecc_max",
        "ic_inc_max_deg",
        "ic_ref_sma_offset_max_km",
        "ic_ref_phase_offset_max_rad",
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.n_decisions, int) or isinstance(self.n_decisions, bool):
            raise ConfigError("n_decisions", self.n_decisions, "must be an integer")
        if self.a_est_per_s >= 0 or not math.isfinite(self.a_est_per_s):
            raise ConfigError("a_est_per_s", self.a_est_per_s, "must be < 0 (Hurwitz, Eq. 15)")
        self.check_divides("integrator_dt_s", "decision_dt_s")
        if self.truth_ecc >= 1:
            raise ConfigError("truth_ecc", self.truth_ecc, "must be < 1 (elliptic orbit)")
        if self.ic_ecc_max >= 1:
            raise ConfigError("ic_ecc_max", self.ic_ecc_max, "must be < 1 (elliptic orbits)")
        if self.ic_sma_max_km < self.ic_sma_min_km:
            raise ConfigError("ic_sma_max_km", self.ic_sma_max_km, "must be >= ic_sma_min_km")

    # -- derived values ------------------------------------------------------------------
    @property
    def n_substeps(self) -> int:
        """Integrator sub-steps per decision, ``decision_dt_s / integrator_dt_s``."""
        return round(self.decision_dt_s / self.integrator_dt_s)

    @property
    def mean_motion_rad_s(self) -> float:
        """Mean motion of the demonstration reference orbit; scales velocity-like quantities."""
        return mean_motion_rad_s(self.mu_km3_s2, self.ref_sma_km)

    @property
    def block_scale(self) -> np.ndarray:
        """(6,) weights [1,1,1,n^2,n^2,n^2] turning a position variance into a 6-state one."""
        n2 = self.mean_motion_rad_s**2
        return np.array([1.0, 1.0, 1.0, n2, n2, n2])

    @property
    def q_diag(self) -> np.ndarray:
        """Process-noise growth rate of P per second (Eq. 14), times ``q_scale``."""
        return self.q_scale * self.q_pos_km2_s * self.block_scale

    @property
    def p_post_od_diag(self) -> np.ndarray:
        """(6,) covariance diagonal right after an orbit determination [km^2, km^2/s^2]."""
        return self.p_post_od_pos_km2 * self.block_scale

    @property
    def p0_diag(self) -> np.ndarray:
        """(6,) initial covariance diagonal [km^2, km^2/s^2]."""
        return self.p0_pos_km2 * self.block_scale

    # -- initial conditions --------------------------------------------------------------
    def demonstration_ic(self) -> StationkeepIC:
        """Table 4's demonstration IC.

        Truth a = 7100 km, reference 7105 km 0.01 rad ahead, estimate at 7110 km (equatorial,
        same eccentricity; parameters.md).
        """
        mu = self.mu_km3_s2
        x = elements_to_rv(mu, self.truth_sma_km, self.truth_ecc, 0.0, 0.0, 0.0, 0.0)
        xr = elements_to_rv(
            mu, self.ref_sma_km, self.truth_ecc, 0.0, 0.0, 0.0, self.ref_true_anomaly_rad
        )
        xe = elements_to_rv(mu, self.est_sma_km, self.truth_ecc, 0.0, 0.0, 0.0, 0.0)
        return StationkeepIC(x, xr, xe)

    def sample(self, rng: np.random.Generator) -> StationkeepIC:
        """One initial condition: the demonstration IC, or a random one (``ic='random'``).

        Random ICs (defaults of the ``ic_*`` fields): truth a ~ U(7050, 7150) km,
        e ~ U(0, 0.02), i ~ U(0, 60) deg, RAAN, argp, true anomaly ~ U(0, 360) deg; the
        reference shares the truth's plane and shape with a offset ~ U(-10, 10) km and phase
        offset ~ U(-0.01, 0.01) rad; the estimate is the truth plus a N(0, P0) error.
        :meth:`ic_bounds` gives the same bounds to the jitted trainer's sampler.
        """
        mu = self.mu_km3_s2
        if self.ic == "demo":
            return self.demonstration_ic()
        lo, hi = self.ic_bounds()
        a = rng.uniform(lo[0], hi[0])
        e = rng.uniform(lo[1], hi[1])
        inc = rng.uniform(lo[2], hi[2])
        raan, argp, f = rng.uniform(0.0, 2 * math.pi, size=3)
        x = elements_to_rv(mu, a, e, inc, raan, argp, f)
        da = rng.uniform(lo[6], hi[6])
        df = rng.uniform(lo[7], hi[7])
        xr = elements_to_rv(mu, a + da, e, inc, raan, argp, f + df)
        xe = x + rng.standard_normal(6) * np.sqrt(self.p0_diag)
        return StationkeepIC(x, xr, xe)

    def ic_bounds(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(low, high) of the uniform draws of a random IC, in draw order.

        a [km], e, i [rad], RAAN, argp, true anomaly [rad] of the truth, then the reference's
        offsets in a [km] and in true anomaly [rad].
        """
        two_pi = 2 * math.pi
        da, df = self.ic_ref_sma_offset_max_km, self.ic_ref_phase_offset_max_rad
        lo = (self.ic_sma_min_km, 0.0, 0.0, 0.0, 0.0, 0.0, -da, -df)
        hi = (self.ic_sma_max_km, self.ic_ecc_max, math.radians(self.ic_inc_max_deg),
              two_pi, two_pi, two_pi, da, df)  # fmt: skip
        return lo, hi

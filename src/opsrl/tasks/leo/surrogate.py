"""Batched, mode-level surrogate of the LEO attitude and health task (paper Sec. IV.B, Eqs. 17-19).

A pure model of what :class:`~opsrl.tasks.leo.basilisk.BasiliskLEOSim` simulates, one decision
interval (``decision_dt_s`` = 180 s) at a time, for N spacecraft at once. Every function takes
the array namespace ``xp`` (numpy or jax.numpy): no in-place mutation, mode branches are
``where`` selections, no randomness (deterministic given the initial condition). Within a
decision each spacecraft is stepped once per FSW period (``fsw_dt_s`` = 1 s, the command held
over it as Basilisk's is) until it settles (error MRP < SETTLE_SIGMA, rate error <
SETTLE_RATE_RAD_S, dump finished; a settled spacecraft's carry is held by ``where``), then the
settled tail is sampled in closed form at TAIL_SAMPLES = 6 evenly spaced times (issue 10: 4 s
steps over a fixed 100 s window missed slews against 7-9 N m s of wheel momentum). Power, battery
and failure checks use every sample.

* **Orbit.** Kepler propagation of the elements, with the secular J2 drift of RAAN, argument
  of perigee and mean anomaly when ``earth_j2 > 0``; Kepler's equation is solved by Newton at
  ``KEPLER_KNOTS`` = 3 times per decision and interpolated between them (cubic Hermite).
* **Sun.** The Basilisk backend's low-precision Astronomical Almanac ephemeris (the one
  :func:`opsrl.tasks.leo.ephemeris.sun_position_m`, over ``xp``), evaluated, as there, once at
  the start of each decision. Flux 1361 W/m^2 scaled by (1 AU / r_sun)^2.
* **Eclipse.** Cylindrical shadow of radius ``earth_radius_km`` (Basilisk's ``eclipse`` is
  conical; the penumbra lasts ~8 s at 500 km). The sunlit fraction of each sample interval is
  found by linear interpolation of the signed distance to the shadow cylinder.
* **Attitude (paper Eq. 17's T).** Slew window: the rigid hub under ``mrpFeedback``'s law
  (control law 0, integral off) u = -K sigma - P omega_BR + omega_RN x H - I (omega x
  omega_RN), with the guidance rates of the Basilisk modules: ``hillPoint`` +
  ``attTrackingError`` (omega_RN the Hill frame's rate) or ``locationPointing`` (omega_BR =
  4 B(sigma)^-1 dsigma/dt, which the module takes by differencing its error over the FSW
  period and the surrogate analytically, plus the rate about the Sun line,
  ``useBoresightRateDamping``). Each axis is clipped to
  torque_scale * u_max (u_max = 0.2 N m, HR16); the external disturbance and dump impulses;
  Euler's equation with the gyroscopic term at the midpoint (stable for the nutation of large
  wheel momentum at 4 s steps) and the rate damping by the trapezoidal rule on unsaturated
  axes (stable for the 200 kg box, P dt / I = 2.8); exact quaternion kinematics. The error is
  the MRP w.r.t. the Hill frame (science) or ``locationPointing``'s minimal-rotation error of
  the panel normal to the Sun (charge, desaturation; roll about the normal is free, damped by
  the boresight rate: the roll reached depends on the slew path, which is why the guidance
  rates matter). Tail: the error left at the end of the window decays about its eigen-axis
  at decay_scale times the slow root of s^2 + (P/I_e) s + K/(4 I_e) (linearised MRP
  feedback, sigma' = omega / 4) towards the Hill frame or the sun-pointing attitude reached.
  Inertia is the box of ``mass_kg``, so settling slows with mass (paper Sec. V.C).
* **Wheels.** The inertial angular momentum H_N of hub + wheels is the state: it changes only
  by the body-fixed disturbance torque and by thruster dumping. The wheels hold
  h_w = C_BN H_N - I omega_BN, so their speeds follow from the attitude and rate exactly
  (momentum conservation): Omega_i = h_w,i / J_s - omega_i with J_s = wheel max momentum /
  6000 rpm (HR16). Nadir pointing fixes the attitude, so wheel speeds after a science decision
  are exact given H_N; after sun pointing they depend on the roll about the panel normal that
  the slew reaches, which is path dependent (the main source of the remaining gap, gap.py).
* **Desaturation.** As ``thrMomentumManagement`` does at the start of the decision, the dump
  request is Delta H = -(1 - hs_min / |h_s|) h_s with h_s = J_s Omega (wheel momentum only,
  zero if |h_s| <= hs_min), scaled by the fitted ``dump_efficiency``. ``thrForceMapping``'s
  min-norm forces give each thruster couple an on-time (:func:`dump_on_times_s`), and
  ``thrMomentumDumping`` fires them in pulses of at most one FSW period, the first one period
  after the request and then every ``desat_wait_periods + 1`` periods
  (:func:`dump_impulses`): body-fixed impulses, rotated into the inertial frame with the
  attitude of the step they fall in. **Tumbling hazard (paper Sec. IV.B.2):** the request
  ignores the hub momentum I omega, which the controller then moves into the wheels, and
  while the body turns fast the body-fixed impulses are smeared in the inertial frame: above
  ~0.05 rad/s (Table 1) the dump can *add* wheel momentum. Both effects follow from the
  dynamics above, not from a fitted term; Basilisk episodes rarely reach such rates (slews
  peak at ~0.07 rad/s), and the test suite checks the effect at 0.15 rad/s.
* **Power.** Panel power eta A S max(0, n_B . s_B) (params' panel area, efficiency and body
  normal), the load ``load_w``; the battery integrates their difference and is clipped to
  [0, capacity] at every sample, as ``simpleBattery`` does.
* **Reward and failure (Eq. 18, Eq. 17's R).** Science only: 1 / (1 + sigma^T sigma) /
  n_decisions with sigma the nadir error at the end of the decision; failure when the charge
  reaches 0 at any sample (code 1) or any wheel exceeds ``wheel_speed_limit_rpm`` at any sample
  (code 2, battery first as in Basilisk); reward -1 on failure.

**Stages.** :func:`step` runs five named stages over one :class:`Carry` (a NamedTuple of
the per-sample state): :func:`sun_orbit` (prologue: Sun, orbit, shadow), :func:`dump_request`,
:func:`slew` (the window, :func:`_slew_substep` per step), :func:`settled_tail`
(:func:`_tail_sample` per sample) and :func:`outcome`; both loops share one power/battery step
(:func:`_power_battery`). The numba kernel has one compiled function per stage, same names.

**Implementation (speed).** Vectors are tuples of (N,) arrays (no size-3 axes, no stacking),
the attitude is carried as Euler parameters (errors are quaternion products, not DCM
products plus Shepperd's method), small-angle sin/cos are Taylor polynomials exact to
rounding, and the three per-sample loops (orbit samples, attitude sub-steps, tail samples) are
each one ``lax.scan`` body under JAX (a Python loop, or broadcasting, for numpy). Besides
keeping the program small (compile ~3 s instead of ~15 s), the scans matter for run time: XLA's
CPU fusion otherwise re-evaluates shared sin/cos/sqrt/divide results inside every consumer
kernel, which made the unrolled program several times slower. The results equal the earlier
DCM-based formulation to rounding (~1e-13).
"""

from __future__ import annotations

import functools
import json
import math
import os
import tempfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from datetime import datetime
from pathlib import Path
from typing import Any, NamedTuple, cast

import numpy as np

from opsrl.tasks.leo.ephemeris import AU_M, julian_date, sun_position_m
from opsrl.tasks.leo.params import (
    THRUSTER_DIR_B,
    THRUSTER_MAX_N,
    THRUSTER_POS_B,
    LEOInitialCondition,
    LEOParams,
)

SOLAR_FLUX_1AU_W_M2 = 1361.0
RPM_TO_RAD_S = 2.0 * math.pi / 60.0
WHEEL_OMEGA_MAX_RAD_S = 6000.0 * RPM_TO_RAD_S  # Honeywell HR16 hardware limit
WHEEL_TORQUE_MAX_NM = 0.2  # Honeywell HR16 u_max
FAILURE_REASONS = ("none", "battery_empty", "wheel_overspeed")
SCIENCE, CHARGE, DESATURATION = 0, 1, 2
DEFAULT_CALIBRATION = Path(__file__).with_name("surrogate_calibration.json")
# Within a decision: one attitude step per FSW period (fsw_dt_s) until the spacecraft settles
# (error MRP below SETTLE_SIGMA, rate error below SETTLE_RATE_RAD_S, dump finished), then the
# settled tail in closed form, sampled at TAIL_SAMPLES evenly spaced times of the decision.
SETTLE_SIGMA = 1e-3
SETTLE_RATE_RAD_S = 1e-4
TAIL_SAMPLES = 6
# The earlier model's fixed slew window [s]; calibrate.py fits the tail decay after it.
SLEW_WINDOW_S = 100.0


class SurrogateState(NamedTuple):
    """Batched state at a decision boundary (all arrays (N, ...), float64).

    Attributes:
        time_s: (N,) time since reset [s].
        elements: (N, 6) sma [m], ecc, inc, RAAN, argp [rad], mean anomaly at t = 0 [rad].
        quat_bn: (N, 4) Euler parameters of [BN] (body from inertial), scalar first, unit norm.
        omega_bn_rad_s: (N, 3) body rate w.r.t. inertial, body frame [rad/s].
        h_total_n_nms: (N, 3) hub + wheel angular momentum, inertial frame [N m s].
        stored_charge_wh: (N,) battery charge [W h].
        wheel_speed_rpm: (N, 3) wheel speeds (derived from the above, kept for the summary).
        sigma_br_nadir: (N, 3) MRP error w.r.t. the Hill frame (derived, for the summary).
        eclipse: (N,) 1.0 inside the cylindrical shadow, else 0.0 (derived, for the summary).
        u_last: (N, 3) the last wheel torque command on the hub, body frame [N m]: it still
            acts for the first FSW period of the next decision (after a reset, the nadir
            command at t = 0).
    """

    time_s: Any
    elements: Any
    quat_bn: Any
    omega_bn_rad_s: Any
    h_total_n_nms: Any
    stored_charge_wh: Any
    wheel_speed_rpm: Any
    sigma_br_nadir: Any
    eclipse: Any
    u_last: Any


@dataclass(frozen=True)
class SurrogateConstants:
    """Empirical coefficients fitted to Basilisk (everything physical comes from LEOParams).

    Attributes:
        torque_scale: effective wheel torque limit over the HR16's u_max = 0.2 N m (-).
        decay_scale: closed-loop decay rate over the linearised MRP-feedback slow root (-).
        dump_efficiency: fraction of the requested Delta H actually delivered (-).
    """

    torque_scale: float = 1.0
    decay_scale: float = 1.0
    dump_efficiency: float = 1.0

    @classmethod
    def load(cls, path: str | Path | None = None) -> SurrogateConstants:
        """Read the ``"constants"`` table of a calibration file (default: the packaged one)."""
        data = json.loads(Path(path or DEFAULT_CALIBRATION).read_text())
        table = data.get("constants", data)
        names = {f.name for f in fields(cls)}
        return cls(**{k: float(v) for k, v in table.items() if k in names})

    def save(self, path: str | Path, report: dict[str, Any] | None = None) -> None:
        """Write atomically (temporary file + rename) with an optional calibration report."""
        path = Path(path)
        payload: dict[str, Any] = {"constants": asdict(self)}
        if report is not None:
            payload["report"] = report
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        with os.fdopen(fd, "w") as fh:
            json.dump(payload, fh, indent=2, sort_keys=True)
            fh.write("\n")
        os.replace(tmp, path)


# -- small batched linear algebra (xp) ---------------------------------------------------------
def _cross(xp: Any, a: Any, b: Any) -> Any:
    return xp.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _mtv(xp: Any, m: Any, v: Any) -> Any:
    """m^T @ v."""
    v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
    return xp.stack(
        [m[..., 0, i] * v0 + m[..., 1, i] * v1 + m[..., 2, i] * v2 for i in range(3)], axis=-1
    )


def _mm(xp: Any, a: Any, b: Any) -> Any:
    """Matrix product a @ b (stacked 3 x 3)."""
    rows = [
        xp.stack(
            [
                a[..., i, 0] * b[..., 0, j]
                + a[..., i, 1] * b[..., 1, j]
                + a[..., i, 2] * b[..., 2, j]
                for j in range(3)
            ],
            axis=-1,
        )
        for i in range(3)
    ]
    return xp.stack(rows, axis=-2)


def _mmt(xp: Any, a: Any, b: Any) -> Any:
    """Matrix product a @ b^T (stacked 3 x 3)."""
    rows = [
        xp.stack(
            [
                a[..., i, 0] * b[..., j, 0]
                + a[..., i, 1] * b[..., j, 1]
                + a[..., i, 2] * b[..., j, 2]
                for j in range(3)
            ],
            axis=-1,
        )
        for i in range(3)
    ]
    return xp.stack(rows, axis=-2)


def _unit(xp: Any, v: Any) -> Any:
    n = xp.sqrt(xp.sum(v * v, axis=-1, keepdims=True))
    return v / xp.where(n > 0, n, 1.0)


def mrp_to_dcm(xp: Any, s: Any) -> Any:
    """DCM [BR] of MRPs s (..., 3): I + (8 S^2 - 4 (1 - s^2) S) / (1 + s^2)^2, S = [s x]."""
    s2 = xp.sum(s * s, axis=-1)[..., None, None]
    z = xp.zeros_like(s[..., 0])
    sk = xp.stack(
        [
            xp.stack([z, -s[..., 2], s[..., 1]], axis=-1),
            xp.stack([s[..., 2], z, -s[..., 0]], axis=-1),
            xp.stack([-s[..., 1], s[..., 0], z], axis=-1),
        ],
        axis=-2,
    )
    eye = xp.eye(3)
    return eye + (8.0 * _mm(xp, sk, sk) - 4.0 * (1.0 - s2) * sk) / (1.0 + s2) ** 2


def dcm_to_mrp(xp: Any, c: Any) -> Any:
    """Short-rotation MRPs (..., 3) of DCMs (..., 3, 3), Shepperd's method with ``where``."""
    tr = c[..., 0, 0] + c[..., 1, 1] + c[..., 2, 2]
    b2 = (
        xp.stack(
            [
                1 + tr,
                1 + 2 * c[..., 0, 0] - tr,
                1 + 2 * c[..., 1, 1] - tr,
                1 + 2 * c[..., 2, 2] - tr,
            ],
            axis=-1,
        )
        / 4.0
    )
    d12, s12 = c[..., 1, 2] - c[..., 2, 1], c[..., 1, 2] + c[..., 2, 1]
    d20, s20 = c[..., 2, 0] - c[..., 0, 2], c[..., 2, 0] + c[..., 0, 2]
    d01, s01 = c[..., 0, 1] - c[..., 1, 0], c[..., 0, 1] + c[..., 1, 0]
    r = xp.sqrt(xp.maximum(b2, 1e-30))
    q0 = xp.stack(
        [r[..., 0], d12 / (4 * r[..., 0]), d20 / (4 * r[..., 0]), d01 / (4 * r[..., 0])], -1
    )
    q1 = xp.stack(
        [d12 / (4 * r[..., 1]), r[..., 1], s01 / (4 * r[..., 1]), s20 / (4 * r[..., 1])], -1
    )
    q2 = xp.stack(
        [d20 / (4 * r[..., 2]), s01 / (4 * r[..., 2]), r[..., 2], s12 / (4 * r[..., 2])], -1
    )
    q3 = xp.stack(
        [d01 / (4 * r[..., 3]), s20 / (4 * r[..., 3]), s12 / (4 * r[..., 3]), r[..., 3]], -1
    )
    k = xp.argmax(b2, axis=-1)[..., None]
    q = xp.where(k == 0, q0, xp.where(k == 1, q1, xp.where(k == 2, q2, q3)))
    q = xp.where(q[..., :1] < 0, -q, q)
    return q[..., 1:] / (1.0 + q[..., :1])


# -- orbit -------------------------------------------------------------------------------------
def _orbit(xp: Any, elements: Any, t: Any, params: LEOParams) -> tuple[Any, Any, Any, Any]:
    """Position r_N (.., 3) [m], orbit normal (.., 3), Hill DCM [HN] (.., 3, 3), f' [rad/s].

    ``elements`` (N, 6) broadcast against times ``t`` (N, K) via a trailing axis.
    """
    mu = params.mu_earth_m3_s2
    a, e, inc, raan0, argp0, m0 = (elements[:, i : i + 1] for i in range(6))
    n = xp.sqrt(mu / a**3)
    p_m = a * (1 - e * e)
    j2 = params.earth_j2 * (params.earth_radius_km * 1e3 / p_m) ** 2 * n
    raan = raan0 - 1.5 * j2 * xp.cos(inc) * t
    argp = argp0 + 0.75 * j2 * (5 * xp.cos(inc) ** 2 - 1) * t
    mean = m0 + (n + 0.75 * j2 * xp.sqrt(1 - e * e) * (3 * xp.cos(inc) ** 2 - 1)) * t
    big_e = mean + e * xp.sin(mean)
    for _ in range(4):  # quadratic convergence: 1e-16 for e <= 0.05
        big_e = big_e - (big_e - e * xp.sin(big_e) - mean) / (1 - e * xp.cos(big_e))
    cos_e, sin_e = xp.cos(big_e), xp.sin(big_e)
    x_pf = a * (cos_e - e)
    y_pf = a * xp.sqrt(1 - e * e) * sin_e
    r = a * (1 - e * cos_e)
    co, so, ci, si = xp.cos(raan), xp.sin(raan), xp.cos(inc), xp.sin(inc)
    cw, sw = xp.cos(argp), xp.sin(argp)
    p_hat = xp.stack([co * cw - so * sw * ci, so * cw + co * sw * ci, sw * si], axis=-1)
    q_hat = xp.stack([-co * sw - so * cw * ci, -so * sw + co * cw * ci, cw * si], axis=-1)
    h_hat = xp.stack([so * si, -co * si, ci * xp.ones_like(co)], axis=-1)
    r_n = x_pf[..., None] * p_hat + y_pf[..., None] * q_hat
    i_r = r_n / r[..., None]
    i_t = _cross(xp, h_hat, i_r)
    hill = xp.stack([i_r, i_t, h_hat], axis=-2)
    f_dot = xp.sqrt(mu * p_m) / r**2
    return r_n, h_hat, hill, f_dot


def _shadow_distance_m(xp: Any, r_n: Any, s_hat: Any, radius_m: float) -> Any:
    """Signed distance to the cylindrical shadow: < 0 inside (continuous across r . s = 0)."""
    along = xp.sum(r_n * s_hat, axis=-1)
    perp = xp.sqrt(xp.maximum(xp.sum(r_n * r_n, axis=-1) - along**2, 0.0))
    rad = xp.sqrt(xp.sum(r_n * r_n, axis=-1))
    return xp.where(along >= 0, rad, perp) - radius_m


# -- initial state -----------------------------------------------------------------------------
def wheel_inertia_kg_m2(params: LEOParams) -> float:
    """Spin inertia J_s of one wheel: max momentum at the HR16's 6000 rpm."""
    return params.wheel_max_momentum_nms / WHEEL_OMEGA_MAX_RAD_S


def initial_state(
    ics: Sequence[LEOInitialCondition], params: LEOParams, consts: SurrogateConstants
) -> SurrogateState:
    """Stack one initial condition per spacecraft (numpy).

    ``u_last`` is the command of Basilisk's FSW tick at t = 0 (nadir pointing, hillPoint +
    attTrackingError + mrpFeedback), which acts during the first FSW period.
    """
    n = len(ics)
    el = np.empty((n, 6))
    for k, ic in enumerate(ics):
        e = ic.ecc
        f = math.radians(ic.true_anomaly_deg)
        big_e = 2.0 * math.atan2(
            math.sqrt(1 - e) * math.sin(f / 2), math.sqrt(1 + e) * math.cos(f / 2)
        )
        el[k] = (
            ic.sma_km * 1e3,
            e,
            math.radians(ic.inc_deg),
            math.radians(ic.raan_deg),
            math.radians(ic.argp_deg),
            big_e - e * math.sin(big_e),
        )
    sigma = np.array([ic.sigma_bn for ic in ics], dtype=float).reshape(n, 3)
    omega = np.array([ic.omega_bn_rad_s for ic in ics], dtype=float).reshape(n, 3)
    wheels = np.array([ic.wheel_speed_rpm for ic in ics], dtype=float).reshape(n, 3) * RPM_TO_RAD_S
    c_bn = mrp_to_dcm(np, sigma)
    h_b = omega @ params.inertia_kg_m2.T + wheel_inertia_kg_m2(params) * (wheels + omega)
    r_n, h_hat, hill, f_dot = _orbit(np, el, np.zeros((n, 1)), params)
    jd = julian_date(datetime.fromisoformat(params.epoch_utc))
    s_n = _unit(np, sun_position_m(np.full(n, jd), np))
    dist = _shadow_distance_m(np, r_n[:, 0], s_n, params.earth_radius_km * 1e3)
    sigma_nadir = dcm_to_mrp(np, _mmt(np, c_bn, hill[:, 0]))
    w_rn = np.einsum("nij,nj->ni", c_bn, h_hat[:, 0] * f_dot[:, :1])
    inertia = np.asarray(params.inertia_kg_m2, dtype=float)
    u_max = consts.torque_scale * WHEEL_TORQUE_MAX_NM
    u_last = np.clip(
        -params.mrp_k_nm * sigma_nadir
        - params.mrp_p_nms * (omega - w_rn)
        + np.cross(w_rn, h_b)
        - np.cross(omega, w_rn) @ inertia.T,
        -u_max,
        u_max,
    )
    return SurrogateState(
        time_s=np.zeros(n),
        elements=el,
        quat_bn=np.stack(_mrp_to_q(tuple(sigma[:, i] for i in range(3))), axis=-1),
        omega_bn_rad_s=omega,
        h_total_n_nms=_mtv(np, c_bn, h_b),
        stored_charge_wh=np.array([ic.stored_charge_wh for ic in ics], dtype=float),
        wheel_speed_rpm=wheels / RPM_TO_RAD_S,
        sigma_br_nadir=sigma_nadir,
        eclipse=np.where(dist < 0, 1.0, 0.0),
        u_last=u_last,
    )


# -- thruster dumping and sample times ---------------------------------------------------------
@functools.cache
def dump_couples() -> tuple[np.ndarray, np.ndarray]:
    """The thruster octet as four couples.

    (torque of a pair per newton of each of its two thrusters, (4, 3) [m]; min-norm force per
    unit torque request, (4, 3) [N / (N m)]).

    ``thrForceMapping`` (all three axes, thrForceSign = +1) takes F = D (D^T D)^-1 L and then
    subtracts min(F). The two thrusters of a pair have the same torque column d_i, so they get
    the same force, and since the couples' torques sum to zero the shift leaves the torque
    unchanged.
    """
    d = np.cross(np.asarray(THRUSTER_POS_B), np.asarray(THRUSTER_DIR_B))
    g = d @ np.linalg.inv(d.T @ d)
    first = [i for i in range(len(d)) if not any(np.allclose(d[i], d[j]) for j in range(i))]
    if len(first) != 4 or not np.allclose(d.sum(axis=0), 0.0):
        raise ValueError("the thruster layout is not four couples summing to zero torque")
    return 2.0 * d[first], g[first]


def dump_on_times_s(xp: Any, request_b: Sequence[Any], params: LEOParams) -> tuple[Any, ...]:
    """Thruster on-time per couple [s] for a body-frame momentum request [N m s]."""
    _, g = dump_couples()
    f = [g[j, 0] * request_b[0] + g[j, 1] * request_b[1] + g[j, 2] * request_b[2]
         for j in range(4)]  # fmt: skip
    f_min = xp.minimum(xp.minimum(f[0], f[1]), xp.minimum(f[2], f[3]))
    return tuple((fj - f_min) * (1.0 / THRUSTER_MAX_N) for fj in f)


def dump_pulse_counts(times: np.ndarray, params: LEOParams) -> np.ndarray:
    """Pulses started before each sample time.

    The first at t = fsw_dt_s (one FSW tick after the request), then every (desat_wait_periods +
    1) * fsw_dt_s (``thrMomentumDumping``).
    """
    period = (params.desat_wait_periods + 1) * params.fsw_dt_s
    first = params.fsw_dt_s
    return np.maximum(np.ceil((np.asarray(times) - first) / period - 1e-9), 0.0)


def dump_impulses(xp: Any, on_t: Sequence[Any], times: np.ndarray, params: LEOParams) -> Any:
    """Body-frame dump impulse [N m s] of each sample interval, (3,) tuple of (K, N).

    By the n-th pulse a couple has fired min(on-time, n fsw_dt_s) at full thrust.
    """
    a, _ = dump_couples()
    fired = dump_pulse_counts(times, params) * params.fsw_dt_s  # (K + 1,)
    out = []
    for c in range(3):
        cum = sum(
            (THRUSTER_MAX_N * a[j, c]) * xp.minimum(on_t[j][None, :], xp.asarray(fired)[:, None])
            for j in range(4)
        )
        out.append(cum[1:] - cum[:-1])
    return tuple(out)


def sample_times_s(params: LEOParams) -> np.ndarray:
    """Sample times within a decision [s]: every fsw_dt_s from 0 to decision_dt_s."""
    n = round(params.decision_dt_s / params.fsw_dt_s)
    return np.arange(n + 1) * float(params.fsw_dt_s)


def tail_indices(params: LEOParams) -> np.ndarray:
    """Indices into :func:`sample_times_s` of the TAIL_SAMPLES evenly spaced tail samples.

    The last one is the decision end; decision_dt_s / fsw_dt_s must be a multiple of
    TAIL_SAMPLES.
    """
    n = round(params.decision_dt_s / params.fsw_dt_s)
    if n % TAIL_SAMPLES:
        raise ValueError(
            f"decision_dt_s / fsw_dt_s = {n}: the surrogate needs a multiple of {TAIL_SAMPLES}"
        )
    return np.arange(1, TAIL_SAMPLES + 1) * (n // TAIL_SAMPLES)


# -- fast structure-of-arrays kernels (vectors are tuples of (N,) or (K, N) arrays) ----------
# Every vector below is a tuple of its components and every batch is a plain array, so each
# operation is one elementwise expression over the spacecraft (numpy) or one fusion (XLA): no
# stacks, no size-3 axes. Trigonometry of small angles is a Taylor polynomial (with angle
# doubling for range), which is exact to rounding and far cheaper than float64 sin/cos.
_COS_C = tuple((-1.0) ** k / math.factorial(2 * k) for k in range(8))  # cos y, y^0..y^14
_SINC_C = tuple((-1.0) ** k / math.factorial(2 * k + 1) for k in range(8))  # sin y / y


def _poly(y2: Any, coeffs: Sequence[float]) -> Any:
    out = coeffs[-1]
    for c in coeffs[-2::-1]:
        out = out * y2 + c
    return out


def _cos_sinc(x2: Any, doublings: int, terms: int = 8) -> tuple[Any, Any]:
    """(cos x, sin x / x) from x^2.

    Exact to rounding for |x| <= 0.5 * 2**doublings (with ``terms`` = 8; fewer where
    :func:`_taylor_terms` says the argument is smaller).
    """
    y2 = x2 * (0.25**doublings)
    c, s = _poly(y2, _COS_C[:terms]), _poly(y2, _SINC_C[:terms])
    for _ in range(doublings):
        c, s = 2.0 * c * c - 1.0, s * c
    return c, s


def _cos_sin(x: Any, doublings: int, terms: int = 8) -> tuple[Any, Any]:
    """(cos x, sin x), exact to rounding for |x| <= 0.5 * 2**doublings (see _cos_sinc)."""
    c, s = _cos_sinc(x * x, doublings, terms)
    return c, s * x


def _taylor_terms(x_max: float) -> tuple[int, int]:
    """(doublings, terms) for _cos_sin with |x| <= x_max: first omitted term < 1e-18."""
    dbl = max(0, math.ceil(math.log2(x_max / 0.5))) if x_max > 0 else 0
    y = x_max * 0.5**dbl
    terms = 1
    while terms < 8 and y ** (2 * terms) / math.factorial(2 * terms) >= 1e-18:
        terms += 1
    return dbl, terms


def _rotate(a: tuple[Any, Any], b: tuple[Any, Any]) -> tuple[Any, Any]:
    """(cos, sin) of the sum of two angles given as (cos, sin)."""
    return a[0] * b[0] - a[1] * b[1], a[1] * b[0] + a[0] * b[1]


def _dot3(a: Sequence[Any], b: Sequence[Any]) -> Any:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross3(a: Sequence[Any], b: Sequence[Any]) -> tuple[Any, Any, Any]:
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def _qdcm(b: Sequence[Any]) -> tuple[Any, ...]:
    """Row-major 9-tuple of the DCM [BN] of Euler parameters b (scalar first)."""
    b0, b1, b2, b3 = b
    return (
        b0 * b0 + b1 * b1 - b2 * b2 - b3 * b3,
        2 * (b1 * b2 + b0 * b3),
        2 * (b1 * b3 - b0 * b2),
        2 * (b1 * b2 - b0 * b3),
        b0 * b0 - b1 * b1 + b2 * b2 - b3 * b3,
        2 * (b2 * b3 + b0 * b1),
        2 * (b1 * b3 + b0 * b2),
        2 * (b2 * b3 - b0 * b1),
        b0 * b0 - b1 * b1 - b2 * b2 + b3 * b3,
    )


def _cv(c: Sequence[Any], v: Sequence[Any]) -> tuple[Any, Any, Any]:
    """C v for a row-major 9-tuple C."""
    return (
        c[0] * v[0] + c[1] * v[1] + c[2] * v[2],
        c[3] * v[0] + c[4] * v[1] + c[5] * v[2],
        c[6] * v[0] + c[7] * v[1] + c[8] * v[2],
    )


def _ctv(c: Sequence[Any], v: Sequence[Any]) -> tuple[Any, Any, Any]:
    """C^T v."""
    return (
        c[0] * v[0] + c[3] * v[1] + c[6] * v[2],
        c[1] * v[0] + c[4] * v[1] + c[7] * v[2],
        c[2] * v[0] + c[5] * v[1] + c[8] * v[2],
    )


def _qcompose(outer: Sequence[Any], inner: Sequence[Any]) -> tuple[Any, Any, Any, Any]:
    """Euler parameters of [outer][inner] (e.g. [BR] = [BN][NR] from b_BN and b_NR)."""
    a0, a1, a2, a3 = inner
    b0, b1, b2, b3 = outer
    return (
        a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
        a1 * b0 + a0 * b1 - a3 * b2 + a2 * b3,
        a2 * b0 + a3 * b1 + a0 * b2 - a1 * b3,
        a3 * b0 - a2 * b1 + a1 * b2 + a0 * b3,
    )


def _qconj(b: Sequence[Any]) -> tuple[Any, Any, Any, Any]:
    return b[0], -b[1], -b[2], -b[3]


def _q_to_mrp(xp: Any, b: Sequence[Any]) -> tuple[Any, Any, Any]:
    """Short-rotation MRPs of Euler parameters (either sign)."""
    f = xp.where(b[0] < 0, -1.0, 1.0) / (1.0 + xp.abs(b[0]))
    return b[1] * f, b[2] * f, b[3] * f


def _binv_mrp(s: Sequence[Any], v: Sequence[Any]) -> tuple[Any, Any, Any]:
    """B(s)^-1 v = ((1 - s^2) v - 2 s x v + 2 s (s . v)) / (1 + s^2)^2 (omega from 4 ds/dt)."""
    s2 = _dot3(s, s)
    sv = _dot3(s, v)
    sxv = _cross3(s, v)
    f = 1.0 / ((1.0 + s2) * (1.0 + s2))
    return tuple(((1.0 - s2) * v[i] - 2.0 * sxv[i] + 2.0 * s[i] * sv) * f for i in range(3))


def _mrp_to_q(s: Sequence[Any]) -> tuple[Any, Any, Any, Any]:
    s2 = _dot3(s, s)
    f = 1.0 / (1.0 + s2)
    return (1.0 - s2) * f, 2.0 * s[0] * f, 2.0 * s[1] * f, 2.0 * s[2] * f


def _sun_error_soa(xp: Any, p_b: Sequence[float], perp: Sequence[float], s_b: Sequence[Any]):
    """``locationPointing`` error MRP: the minimal rotation turning p_b onto s_b (unit vectors).

    sigma = -tan(theta / 4) k_hat, k = p_b x s_b; with cos(theta / 2) = ch and sin(theta / 2)
    = sh, tan(theta / 4) = sh / (1 + ch). Up to 120 deg sh = |k| / (2 ch) (no 1 / |k|, exact at
    theta -> 0); beyond, sh = sqrt((1 - cos theta) / 2) and k_hat = k / |k| (``perp`` at 180 deg).
    """
    c = _dot3(p_b, s_b)
    k = _cross3(p_b, s_b)
    ch = xp.sqrt(xp.maximum(0.5 * (1.0 + c), 0.0))
    sh = xp.sqrt(xp.maximum(0.5 * (1.0 - c), 0.0))
    kn = xp.sqrt(_dot3(k, k))
    near = ch > 0.5
    deg = kn <= 1e-12
    fac = xp.where(
        near,
        1.0 / (2.0 * xp.where(near, ch, 1.0) * (1.0 + ch)),
        sh / ((1.0 + ch) * xp.where(deg, 1.0, kn)),
    )
    far_deg = deg & ~near
    return tuple(xp.where(far_deg, -perp[i], -fac * k[i]) for i in range(3))


# Below this cos(theta / 2) (theta > 174 deg) the Sun-pointing error's axis is ill-defined and
# its rate is taken at this value (Basilisk's difference is as erratic there).
SUN_RATE_CH_MIN = 0.05


def _sun_error_rate_soa(xp: Any, p_b: Sequence[float], s_b: Sequence[Any], s_dot: Sequence[Any]):
    """d/dt of ``locationPointing``'s error (:func:`_sun_error_soa`) for s_b moving at s_dot.

    sigma = -F(c) k with k = p_b x s_b, c = p_b . s_b, F = 1 / (2 ch (1 + ch)), ch = cos(theta /
    2) = sqrt((1 + c) / 2), so sigma' = -(F k' + F'(c) c' k), F' = -F^2 (1 + 2 ch) / (2 ch).
    """
    c = _dot3(p_b, s_b)
    ch = xp.maximum(xp.sqrt(xp.maximum(0.5 * (1.0 + c), 0.0)), SUN_RATE_CH_MIN)
    f = 1.0 / (2.0 * ch * (1.0 + ch))
    df = -f * f * (1.0 + 2.0 * ch) / (2.0 * ch)
    k = _cross3(p_b, s_b)
    k_dot = _cross3(p_b, s_dot)
    c_dot = _dot3(p_b, s_dot)
    return tuple(-(f * k_dot[i] + df * c_dot * k[i]) for i in range(3))


def _is_jax(xp: Any) -> bool:
    return getattr(xp, "__name__", "").startswith("jax")


def _scan(xp: Any, body: Any, carry: Any, xs: tuple[Any, ...], unroll: int = 1) -> Any:
    """Scan: carry = body(carry, x) over the leading axis of every array in xs.

    ``lax.scan`` under JAX (traced once: compile time independent of the number of steps), a
    loop for numpy.
    """
    if _is_jax(xp):
        import jax

        return jax.lax.scan(lambda c, x: (body(c, x), None), carry, xs, unroll=unroll)[0]
    for k in range(len(xs[0])):
        carry = body(carry, tuple(a[k] for a in xs))
    return carry


def _map_samples(
    xp: Any, fn: Any, consts: tuple[Any, ...], per_sample: Sequence[np.ndarray]
) -> tuple[Any, ...]:
    """Map fn(consts, x_k) over the samples k, stacked as (K, N) arrays.

    x_k = tuple(a[k] for a in per_sample) (numpy (K,) arrays of sample constants).

    Under JAX a ``lax.scan`` over the samples: XLA's CPU fusion otherwise re-evaluates the
    per-spacecraft sin/cos/sqrt inside every per-sample kernel that broadcasts them (several
    times slower); loop operands and outputs are materialised. numpy broadcasts as (K, 1).
    """
    if _is_jax(xp):
        import jax

        xs = tuple(xp.asarray(a) for a in per_sample)
        return jax.lax.scan(lambda c, x: (c, fn(c, x)), consts, xs)[1]
    return fn(consts, tuple(np.asarray(a, dtype=float)[:, None] for a in per_sample))


# Kepler's equation is solved exactly (Newton) at KEPLER_KNOTS evenly spaced times of a decision
# and d = E - M is interpolated between them by cubic Hermite polynomials (d' is exact at the
# knots). The interpolation error is below h^4 / 384 max|d''''| ~ e n^4 h^4 / 384: for LEO
# (n = 1.1e-3 rad/s), e = 0.05 and knots 90 s apart, 1.3e-8 rad (9 cm along track).
KEPLER_KNOTS = 3


def _hermite_weights(tau: np.ndarray, knots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(alpha, beta), each (K, J): d(tau_k) = sum_j alpha_kj d_j + beta_kj d'_j."""
    alpha = np.zeros((len(tau), len(knots)))
    beta = np.zeros((len(tau), len(knots)))
    for k, t in enumerate(tau):
        j = int(np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(knots) - 2))
        h = knots[j + 1] - knots[j]
        s = (t - knots[j]) / h
        alpha[k, j] = 2 * s**3 - 3 * s**2 + 1
        beta[k, j] = h * (s**3 - 2 * s**2 + s)
        alpha[k, j + 1] = -2 * s**3 + 3 * s**2
        beta[k, j + 1] = h * (s**3 - s**2)
    return alpha, beta


def _orbit_soa(
    xp: Any, elements: Any, t0: Any, tau: np.ndarray, params: LEOParams, s_n: Sequence[Any]
) -> tuple[Any, ...]:
    """Orbit at times t0 + tau (tau (K,) numpy, relative to the decision start), (K, N) arrays.

    Returns the Hill-frame Euler parameters b_HN (4-tuple), the signed distance to the shadow
    cylinder (sun direction s_n) and the Hill-frame rate f' h_hat (3-tuple, inertial). Same
    model as :func:`_orbit` (Kepler + secular J2); the angles at t0 use sin/cos once per
    spacecraft, the offsets over the decision are small-angle polynomials, and Kepler's equation
    is solved for d = E - M (|d| <= e) by Newton's method with polynomial sin/cos of d.
    """
    mu = params.mu_earth_m3_s2
    radius_m = params.earth_radius_km * 1e3
    a, e, inc, raan0, argp0, m0 = (elements[:, i] for i in range(6))
    n = xp.sqrt(mu / a**3)
    p_m = a * (1 - e * e)
    ci = xp.cos(inc)
    j2 = params.earth_j2 * (radius_m / p_m) ** 2 * n
    raan_rate = -1.5 * j2 * ci
    argp_rate = 0.75 * j2 * (5 * ci * ci - 1)
    m_rate = n + 0.75 * j2 * xp.sqrt(1 - e * e) * (3 * ci * ci - 1)
    per_sc = (
        a, e, raan_rate, argp_rate, m_rate,
        xp.cos(0.5 * (raan0 + raan_rate * t0)), xp.sin(0.5 * (raan0 + raan_rate * t0)),
        xp.cos(0.5 * (argp0 + argp_rate * t0)), xp.sin(0.5 * (argp0 + argp_rate * t0)),
        xp.cos(0.5 * (m0 + m_rate * t0)), xp.sin(0.5 * (m0 + m_rate * t0)),
        xp.sqrt(1.0 - e), xp.sqrt(1.0 + e), xp.cos(0.5 * inc), xp.sin(0.5 * inc),
        xp.sqrt(mu * p_m), *s_n,
    )  # fmt: skip
    # Half-angle offsets over the decision are polynomials, sized by static bounds on the
    # rates: mean motion < 0.0013 rad/s (any orbit above the Earth's surface), J2 drift of
    # RAAN and argp < 1e-4 rad/s (LEO: ~2e-6).
    span = 0.5 * float(np.max(np.abs(tau))) if len(tau) else 0.0
    m_tay, j2_tay = _taylor_terms(0.0013 * span), _taylor_terms(1e-4 * span)

    def mean_half(c: tuple[Any, ...], t: Any) -> tuple[Any, Any]:
        return _rotate(c[9:11], _cos_sin(0.5 * c[4] * t, *m_tay))  # (cos, sin) of M / 2

    # Kepler's equation at the knots (Newton on d - e sin(M + d) = 0, d = E - M, |d| <= e):
    # d and d' = M' e cos E / (1 - e cos E).
    knots = np.linspace(float(np.min(tau)), float(np.max(tau)), KEPLER_KNOTS)
    ek, m_rate = per_sc[1], per_sc[4]
    d_knots, dd_knots = [], []
    for t_j in knots:
        mm2 = mean_half(per_sc, float(t_j))
        cos_m = (mm2[0] - mm2[1]) * (mm2[0] + mm2[1])
        sin_m = 2.0 * mm2[0] * mm2[1]
        d = ek * sin_m / (1.0 - ek * cos_m)
        for _ in range(3):  # < 1e-17 for e <= 0.3
            cd, sd = _cos_sin(d, 1)  # |d| <= e < 1
            sin_e = sin_m * cd + cos_m * sd
            cos_e = cos_m * cd - sin_m * sd
            d = d - (d - ek * sin_e) / (1.0 - ek * cos_e)
        cd, sd = _cos_sin(d, 1)
        ecos = ek * (cos_m * cd - sin_m * sd)
        d_knots.append(d)
        dd_knots.append(m_rate * ecos / (1.0 - ecos))
    n_k = len(knots)
    per_sc = (*per_sc, *d_knots, *dd_knots)
    alpha, beta = _hermite_weights(np.asarray(tau, dtype=float), knots)

    def sample(c: tuple[Any, ...], x: tuple[Any, ...]) -> tuple[Any, ...]:
        t, w_a, w_b = x[0], x[1 : 1 + n_k], x[1 + n_k :]
        a, ek, raan_rate, argp_rate, _ = c[0:5]
        sq_1me, sq_1pe, ci2, si2, sq_mup = c[11:16]
        dk, ddk = c[19 : 19 + n_k], c[19 + n_k :]
        om2 = _rotate(c[5:7], _cos_sin(0.5 * raan_rate * t, *j2_tay))  # RAAN / 2
        w2 = _rotate(c[7:9], _cos_sin(0.5 * argp_rate * t, *j2_tay))  # argp / 2
        mm2 = mean_half(c, t)
        d = w_a[0] * dk[0] + w_b[0] * ddk[0]
        for j in range(1, n_k):
            d = d + w_a[j] * dk[j] + w_b[j] * ddk[j]
        e2 = _rotate(mm2, _cos_sin(0.5 * d, 1))  # (cos, sin) of E / 2
        cos_e = (e2[0] - e2[1]) * (e2[0] + e2[1])
        r = a * (1.0 - ek * cos_e)
        # true anomaly: tan(f / 2) = sqrt((1 + e) / (1 - e)) tan(E / 2).
        fa = sq_1me * e2[0]
        fb = sq_1pe * e2[1]
        inv = 1.0 / xp.sqrt(fa * fa + fb * fb)
        u2 = _rotate(w2, (fa * inv, fb * inv))  # argument of latitude u = argp + f, halved
        cp = om2[0] * u2[0] - om2[1] * u2[1]  # cos((RAAN + u) / 2)
        sp = om2[1] * u2[0] + om2[0] * u2[1]
        cm = om2[0] * u2[0] + om2[1] * u2[1]  # cos((RAAN - u) / 2)
        sm = om2[1] * u2[0] - om2[0] * u2[1]
        b_hn = (ci2 * cp, si2 * cm, si2 * sm, ci2 * sp)  # 3-1-3 (RAAN, inc, u)
        c_hn = _qdcm(b_hn)
        f_dot = sq_mup / (r * r)
        along = _dot3(c_hn[0:3], c[16:19])  # i_r . s
        perp = r * xp.sqrt(xp.maximum(1.0 - along * along, 0.0))
        dist = xp.where(along >= 0, r, perp) - radius_m
        return (*b_hn, dist, f_dot * c_hn[6], f_dot * c_hn[7], f_dot * c_hn[8])

    out = _map_samples(xp, sample, per_sc, (tau, *alpha.T, *beta.T))
    return out[0:4], out[4], out[5:8]


# -- one decision, in stages ------------------------------------------------------------------
class StepContext(NamedTuple):
    """Constants of one decision step, from LEOParams and SurrogateConstants.

    Plain floats and numpy arrays: static under JAX.

    Attributes:
        inertia: hub inertia [kg m^2], row-major 9-tuple.
        js: wheel spin inertia J_s [kg m^2]; inv_js its inverse.
        p_b: unit panel normal, body frame; perp: a unit vector normal to it (the sun error's
            axis at 180 deg).
        torque_b: disturbance torque, body frame [N m].
        times: sample times within the decision (K + 1,) [s]; dts their intervals (K,) [s].
        n_ode: attitude steps of a decision; dt: their length fsw_dt_s [s].
        fired: seconds each thruster couple may have fired by each sample (K + 1,) [s].
        tail_idx: indices of the tail samples into ``times``.
        roll_rate: sun-pointing roll rate about the panel normal, (L_B . p_B) / P [rad/s].
        epoch_jd: Julian date of t = 0.
        cap: battery capacity [W h]; load: power load [W].
        u_max: wheel torque limit torque_scale * 0.2 N m [N m].
        k_gain, p_gain: mrpFeedback's K [N m] and P [N m s].
    """

    inertia: tuple[float, ...]
    js: float
    inv_js: float
    p_b: tuple[float, float, float]
    perp: tuple[float, float, float]
    torque_b: tuple[float, float, float]
    times: np.ndarray
    dts: np.ndarray
    n_ode: int
    dt: float
    fired: np.ndarray
    tail_idx: np.ndarray
    roll_rate: float
    epoch_jd: float
    cap: float
    load: float
    u_max: float
    k_gain: float
    p_gain: float


def step_context(params: LEOParams, consts: SurrogateConstants) -> StepContext:
    """The :class:`StepContext` of ``params`` and ``consts``."""
    js = wheel_inertia_kg_m2(params)
    p_raw = np.array(params.panel_normal_b, dtype=float)
    perp_np = np.cross(p_raw, [0.3, 0.5, 0.81])
    times = sample_times_s(params)
    return StepContext(
        inertia=tuple(float(x) for x in np.asarray(params.inertia_kg_m2, dtype=float).ravel()),
        js=js,
        inv_js=1.0 / js,
        p_b=cast(Any, tuple(float(x) for x in p_raw / np.linalg.norm(p_raw))),
        perp=cast(Any, tuple(float(x) for x in perp_np / np.linalg.norm(perp_np))),
        torque_b=cast(Any, tuple(float(x) for x in params.disturbance_torque_nm)),
        times=times,
        dts=times[1:] - times[:-1],
        n_ode=len(times) - 1,
        dt=float(params.fsw_dt_s),
        fired=dump_pulse_counts(times, params) * params.fsw_dt_s,
        tail_idx=tail_indices(params),
        roll_rate=float(np.dot(params.disturbance_torque_nm, p_raw / np.linalg.norm(p_raw)))
        / params.mrp_p_nms,
        epoch_jd=julian_date(datetime.fromisoformat(params.epoch_utc)),
        cap=params.battery_capacity_wh,
        load=params.load_w,
        u_max=consts.torque_scale * WHEEL_TORQUE_MAX_NM,
        k_gain=params.mrp_k_nm,
        p_gain=params.mrp_p_nms,
    )


class SunOrbit(NamedTuple):
    """Output of :func:`sun_orbit`: the Sun at the decision start, the orbit at every sample.

    Attributes:
        s_n: unit vector to the Sun, inertial, 3-tuple of (N,).
        p_max: panel power at normal incidence, eta A S (1 AU / r_sun)^2, (N,) [W].
        b_hn: Euler parameters of the Hill frame [HN], 4-tuple of (K + 1, N).
        dist: signed distance to the shadow cylinder, < 0 inside, (K + 1, N) [m].
        omega_rn_n: the Hill frame's rate f' h_hat, inertial, 3-tuple of (K + 1, N) [rad/s].
        lit: sunlit fraction of each sample interval, (K, N).
    """

    s_n: tuple[Any, Any, Any]
    p_max: Any
    b_hn: tuple[Any, ...]
    dist: Any
    omega_rn_n: tuple[Any, ...]
    lit: Any


class DumpRequest(NamedTuple):
    """Output of :func:`dump_request`.

    Attributes:
        total_nms: delivered |Delta H|, dump_efficiency (|h_s| - hs_min), (N,) [N m s].
        on_times_s: thruster on-time per couple, 4-tuple of (N,) [s].
        impulse_b: body-frame dump impulse of each sample interval, 3-tuple of (K, N) [N m s].
    """

    total_nms: Any
    on_times_s: tuple[Any, ...]
    impulse_b: tuple[Any, Any, Any]


class Carry(NamedTuple):
    """What the attitude and power samples of a decision carry from one to the next.

    Attributes:
        quat_bn: Euler parameters of [BN], 4-tuple of (N,).
        omega_bn: body rate, body frame, 3-tuple [rad/s].
        h_total_n: hub + wheel momentum, inertial, 3-tuple [N m s].
        charge_wh: battery charge [W h]; min_charge_wh: its minimum over the samples so far.
        max_wheel: max |wheel speed| so far: [rad/s] in the slew window, [rpm] in the tail.
        peak_rate2: max |omega|^2 over the slew window [rad^2/s^2].
        energy_j: generated panel energy so far [J].
        cos_prev: panel-Sun cosine (clipped at 0) at the previous sample.
        dcm_prev: [BN] at the previous sample, row-major 9-tuple (the tail's trapezoid).
        wheel_rpm: wheel speeds at the last tail sample, 3-tuple [rpm].
        lit_s: sunlit seconds integrated so far [s].
        active: True until the spacecraft settles (its slew steps stop).
        t_settle: time of settling within the decision (decision_dt_s if never) [s].
        hill_prev, dist_prev: Hill frame quaternion and shadow distance at the last sample.
        u_prev: the torque command held over the last step [N m].
        sig_old: locationPointing's error at the last step (its rate differences it).
    """

    quat_bn: tuple[Any, Any, Any, Any]
    omega_bn: tuple[Any, Any, Any]
    h_total_n: tuple[Any, Any, Any]
    charge_wh: Any
    min_charge_wh: Any
    max_wheel: Any
    peak_rate2: Any
    energy_j: Any
    cos_prev: Any
    dcm_prev: tuple[Any, ...]
    wheel_rpm: tuple[Any, Any, Any]
    lit_s: Any
    active: Any
    t_settle: Any
    hill_prev: tuple[Any, Any, Any, Any]
    dist_prev: Any
    u_prev: tuple[Any, Any, Any]
    sig_old: tuple[Any, Any, Any]


def sun_orbit(state: SurrogateState, ctx: StepContext, params: LEOParams, xp: Any) -> SunOrbit:
    """Stage 1 (prologue).

    The Sun at the decision start (as the Basilisk backend writes it), the orbit and the
    cylindrical shadow at every sample, each interval's sunlit fraction.
    """
    r_sun = sun_position_m(ctx.epoch_jd + state.time_s / 86400.0, xp)
    sun_dist = xp.sqrt(xp.sum(r_sun * r_sun, axis=-1))
    s_n = (r_sun[:, 0] / sun_dist, r_sun[:, 1] / sun_dist, r_sun[:, 2] / sun_dist)
    p_max = (
        params.panel_efficiency
        * params.panel_area_m2
        * SOLAR_FLUX_1AU_W_M2
        * (AU_M / sun_dist) ** 2
    )
    b_hn, dist, omega_rn_n = _orbit_soa(xp, state.elements, state.time_s, ctx.times, params, s_n)
    return SunOrbit(s_n, p_max, b_hn, dist, omega_rn_n, _lit_fraction(xp, dist[:-1], dist[1:]))


def _lit_fraction(xp: Any, d0: Any, d1: Any) -> Any:
    """Sunlit fraction of an interval from the shadow distances at its ends (linear)."""
    cross = xp.abs(d0) / xp.maximum(xp.abs(d0 - d1), 1e-9)
    lit = xp.where(
        (d0 > 0) & (d1 > 0),
        1.0,
        xp.where((d0 <= 0) & (d1 <= 0), 0.0, xp.where(d0 > 0, cross, 1.0 - cross)),
    )
    return xp.clip(lit, 0.0, 1.0)


def dump_request(
    state: SurrogateState,
    desat: Any,
    ctx: StepContext,
    params: LEOParams,
    consts: SurrogateConstants,
    xp: Any,
) -> DumpRequest:
    """Stage 2.

    ``thrMomentumManagement``'s request at the decision start (wheel momentum only),
    ``thrForceMapping``'s on-times and ``thrMomentumDumping``'s pulses: at most one FSW period
    each, every (desat_wait_periods + 1) periods. Zero where ``desat`` is False.
    """
    wheel0 = state.wheel_speed_rpm * (ctx.js * RPM_TO_RAD_S)
    h_s = (wheel0[:, 0], wheel0[:, 1], wheel0[:, 2])
    h_s_mag = xp.sqrt(_dot3(h_s, h_s))
    excess = xp.where(desat & (h_s_mag > params.hs_min_nms), h_s_mag - params.hs_min_nms, 0.0)
    total = consts.dump_efficiency * excess
    inv_hs = -1.0 / xp.where(h_s_mag > 0, h_s_mag, 1.0)
    on_t = dump_on_times_s(xp, tuple(total * (h * inv_hs) for h in h_s), params)
    return DumpRequest(total, on_t, dump_impulses(xp, on_t, ctx.times, params))


def _power_battery(
    xp: Any, carry: Carry, c_bn: Sequence[Any], so: SunOrbit, lit_k: Any, dt_k: Any,
    ctx: StepContext,
) -> tuple[Any, Any, Any, Any]:  # fmt: skip
    """Panel power over one sample interval into the battery.

    The trapezoid of the panel-Sun cosine, times the sunlit fraction [W], clipped to
    [0, capacity] as ``simpleBattery`` does.

    Returns (cos_now, charge_wh, min_charge_wh, energy_j) after the interval.
    """
    cos_now = xp.maximum(_dot3(ctx.p_b, _cv(c_bn, so.s_n)), 0.0)
    power = so.p_max * 0.5 * (carry.cos_prev + cos_now) * lit_k
    energy = carry.energy_j + power * dt_k
    q = xp.clip(carry.charge_wh + (power - ctx.load) * (dt_k / 3600.0), 0.0, ctx.cap)
    return cos_now, q, xp.minimum(carry.min_charge_wh, q), energy


def _slew_substep(
    xp: Any, ctx: StepContext, sci: Any, so: SunOrbit, on_max: Any, carry: Carry,
    x: tuple[Any, ...],
) -> Carry:  # fmt: skip
    """One fsw_dt_s attitude step of the slew (see :func:`slew`), masked once settled."""
    ii, p_b, dt, u_max = ctx.inertia, ctx.p_b, ctx.dt, ctx.u_max
    quat, w, h_n = carry.quat_bn, carry.omega_bn, carry.h_total_n
    c_bn = _qdcm(quat)
    (hq0, hq1, hq2, hq3, om0, om1, om2, lit_k, ip0, ip1, ip2, dist1, hn0, hn1, hn2, hn3, t_k,
     fired_k, first) = x  # fmt: skip
    # Errors at t_k: nadir (Hill frame) and locationPointing's sun error, selected per mode.
    err = _qcompose(quat, _qconj((hq0, hq1, hq2, hq3)))
    sig_nadir = _q_to_mrp(xp, err)
    s_b = _cv(c_bn, so.s_n)
    sig_sun = _sun_error_soa(xp, p_b, ctx.perp, s_b)
    w_rn_hill = _cv(c_bn, (om0, om1, om2))
    sig = tuple(xp.where(sci, sig_nadir[i], sig_sun[i]) for i in range(3))
    # Settled (no further step needed): error and rate w.r.t. the reference below the
    # SETTLE_* thresholds and the dump finished; the tail takes over from t_k.
    r_err = tuple(w[i] - xp.where(sci, w_rn_hill[i], 0.0) for i in range(3))
    settled = (
        (_dot3(sig, sig) < SETTLE_SIGMA**2)
        & (_dot3(r_err, r_err) < SETTLE_RATE_RAD_S**2)
        & (fired_k >= on_max)
    )
    act = carry.active & ~settled
    # Guidance rates (omega_BR, omega_RN in body). hillPoint + attTrackingError: omega_RN is
    # the Hill frame's rate. locationPointing: omega_BR = 4 B(sigma)^-1 (sigma - sigma_old) /
    # fsw_dt (its error differenced over the FSW period) plus the rate about the Sun line
    # (boresight rate damping); omega_RN = omega_BN - omega_BR.
    d_sig = tuple(4.0 * (sig_sun[i] - carry.sig_old[i]) / dt for i in range(3))
    w_br_sun = _binv_mrp(sig_sun, d_sig)
    w_bore = _dot3(w, s_b)
    w_br = tuple(xp.where(sci, w[i] - w_rn_hill[i], w_br_sun[i] + w_bore * s_b[i])
                 for i in range(3))  # fmt: skip
    w_rn = tuple(w[i] - w_br[i] for i in range(3))
    h_b = _cv(c_bn, h_n)  # total momentum in body: I w + h_w
    wxh = _cross3(w, h_b)
    # mrpFeedback (control law 0, integral off, domega_RN = 0), computed once per FSW period
    # and held (zero-order hold, as rwMotorTorque's command is): u = -K sigma - P omega_BR +
    # omega_RN x H - I (omega x omega_RN), each axis clipped to u_max. In the first period of
    # a decision the previous command still acts (Basilisk's FSW tick at the decision start
    # belongs to the previous decision): u_last.
    rnxh = _cross3(w_rn, h_b)
    i_wxrn = _cv(ii, _cross3(w, w_rn))
    u_cmd = tuple(
        xp.clip(-ctx.k_gain * sig[i] - ctx.p_gain * w_br[i] + rnxh[i] - i_wxrn[i], -u_max, u_max)
        for i in range(3)
    )  # torque on the hub, taken from the wheels
    u = tuple(xp.where(first, carry.u_prev[i], u_cmd[i]) for i in range(3))
    # External momentum: disturbance and thruster dump (body-fixed impulses).
    tq = ctx.torque_b
    dh_b = (tq[0] * dt + ip0, tq[1] * dt + ip1, tq[2] * dt + ip2)
    # Euler's equation I w' = H x w + u + L with the gyroscopic term at the midpoint:
    # (I - dt/2 [h_b x]) w+ = I w + dt/2 h_b x w + u dt + dh_b, solved by the adjugate.
    iw = _cv(ii, w)
    rhs = tuple(iw[i] - 0.5 * dt * wxh[i] + u[i] * dt + dh_b[i] for i in range(3))
    g = 0.5 * dt
    m = (
        ii[0], ii[1] + g * h_b[2], ii[2] - g * h_b[1],
        ii[3] - g * h_b[2], ii[4], ii[5] + g * h_b[0],
        ii[6] + g * h_b[1], ii[7] - g * h_b[0], ii[8],
    )  # fmt: skip
    r0, r1, r2 = m[0:3], m[3:6], m[6:9]
    a0, a1, a2 = _cross3(r1, r2), _cross3(r2, r0), _cross3(r0, r1)
    inv_det = 1.0 / _dot3(r0, a0)
    w_new = tuple((a0[i] * rhs[0] + a1[i] * rhs[1] + a2[i] * rhs[2]) * inv_det
                  for i in range(3))  # fmt: skip
    dh_n = _ctv(c_bn, dh_b)
    h_new = (h_n[0] + dh_n[0], h_n[1] + dh_n[1], h_n[2] + dh_n[2])
    # Exact Euler-parameter update for the rate held over dt (polynomial cos / sinc).
    wn2 = _dot3(w_new, w_new)
    ch, sc = _cos_sinc(wn2 * (0.25 * dt * dt), 2)  # exact for |omega| dt / 2 <= 2 rad
    sc = sc * (0.5 * dt)
    b0, b1, b2, b3 = quat
    v0, v1, v2 = w_new
    nq = (
        ch * b0 + sc * (-b1 * v0 - b2 * v1 - b3 * v2),
        ch * b1 + sc * (b0 * v0 - b3 * v1 + b2 * v2),
        ch * b2 + sc * (b3 * v0 + b0 * v1 - b1 * v2),
        ch * b3 + sc * (-b2 * v0 + b1 * v1 + b0 * v2),
    )
    inv_n = 1.0 / xp.sqrt(nq[0] * nq[0] + nq[1] * nq[1] + nq[2] * nq[2] + nq[3] * nq[3])
    q_new = (nq[0] * inv_n, nq[1] * inv_n, nq[2] * inv_n, nq[3] * inv_n)
    c_new = _qdcm(q_new)
    h_bn = _cv(c_new, h_new)
    iw = _cv(ii, w_new)
    spd = tuple(xp.abs((h_bn[i] - iw[i]) * ctx.inv_js - w_new[i]) for i in range(3))
    spd_max = xp.maximum(spd[0], xp.maximum(spd[1], spd[2]))
    cos_now, q, q_min, energy = _power_battery(xp, carry, c_new, so, lit_k, dt, ctx)

    def sel(new: Any, old: Any) -> Any:
        return xp.where(act, new, old)

    def sel3(new: Sequence[Any], old: Sequence[Any]) -> Any:
        return tuple(xp.where(act, a, b) for a, b in zip(new, old, strict=True))

    return carry._replace(
        quat_bn=sel3(q_new, quat),
        omega_bn=sel3(w_new, w),
        h_total_n=sel3(h_new, h_n),
        charge_wh=sel(q, carry.charge_wh),
        min_charge_wh=sel(q_min, carry.min_charge_wh),
        max_wheel=sel(xp.maximum(carry.max_wheel, spd_max), carry.max_wheel),
        peak_rate2=sel(xp.maximum(carry.peak_rate2, wn2), carry.peak_rate2),
        energy_j=sel(energy, carry.energy_j),
        cos_prev=sel(cos_now, carry.cos_prev),
        lit_s=sel(carry.lit_s + lit_k * dt, carry.lit_s),
        active=act,
        t_settle=xp.where(carry.active & settled, t_k, carry.t_settle),
        hill_prev=sel3((hn0, hn1, hn2, hn3), carry.hill_prev),
        dist_prev=sel(dist1, carry.dist_prev),
        u_prev=sel3(u, carry.u_prev),
        sig_old=sel3(sig_sun, carry.sig_old),
    )


def slew(
    state: SurrogateState,
    sci: Any,
    so: SunOrbit,
    dump: DumpRequest,
    ctx: StepContext,
    xp: Any,
) -> Carry:
    """Stage 3.

    The slew, one step per FSW period over the decision, each spacecraft until it settles (one
    traced body; a settled spacecraft's carry is held by ``where``).

    The rigid hub under ``mrpFeedback`` (K, P, gyroscopic feed-forward) with the guidance
    rates of ``hillPoint`` (``sci``) or ``locationPointing``, the command held over the FSW
    period and clipped to the wheel torque limit, the disturbance and the dump impulses; wheel
    speeds from momentum conservation and the battery at every step. Returns the carry at the
    settling time ``t_settle`` (the decision end if it never settles; ``max_wheel`` in
    rad/s).
    """
    quat0 = tuple(state.quat_bn[:, i] for i in range(4))
    c0 = _qdcm(quat0)
    zero = xp.zeros_like(state.time_s)
    n = ctx.n_ode
    carry0 = Carry(
        quat_bn=cast(Any, quat0),
        omega_bn=cast(Any, tuple(state.omega_bn_rad_s[:, i] for i in range(3))),
        h_total_n=cast(Any, tuple(state.h_total_n_nms[:, i] for i in range(3))),
        charge_wh=state.stored_charge_wh,
        min_charge_wh=state.stored_charge_wh,
        max_wheel=zero,
        peak_rate2=zero,
        energy_j=zero,
        cos_prev=xp.maximum(_dot3(ctx.p_b, _cv(c0, so.s_n)), 0.0),
        dcm_prev=c0,
        wheel_rpm=(zero, zero, zero),
        lit_s=zero,
        active=xp.ones_like(state.time_s, dtype=bool),
        t_settle=zero + float(ctx.times[n]),
        hill_prev=cast(Any, tuple(a[0] for a in so.b_hn)),
        dist_prev=so.dist[0],
        u_prev=cast(Any, tuple(state.u_last[:, i] for i in range(3))),
        sig_old=(zero, zero, zero),
    )
    on = dump.on_times_s
    on_max = xp.maximum(xp.maximum(on[0], on[1]), xp.maximum(on[2], on[3]))
    first = np.zeros(n)
    first[0] = 1.0
    fired = ctx.fired
    xs = (*(a[:n] for a in so.b_hn), *(a[:n] for a in so.omega_rn_n), so.lit[:n],
          *(a[:n] for a in dump.impulse_b), so.dist[1 : n + 1], *(a[1 : n + 1] for a in so.b_hn),
          xp.asarray(ctx.times[:n]), xp.asarray(fired[:n]), xp.asarray(first > 0.5))  # fmt: skip
    return _scan(xp, lambda c, x: _slew_substep(xp, ctx, sci, so, on_max, c, x), carry0, xs)


class _Settling(NamedTuple):
    """The error left at the settling time and how the tail removes it."""

    axis: tuple[Any, Any, Any]  # eigen-axis of the error (body)
    theta_w: Any  # its angle at the settling time [rad]
    decay: Any  # closed-loop decay rate [1/s]
    b_rn_sun: tuple[Any, Any, Any, Any]  # [RN] of the sun-pointing attitude reached
    roll: Any  # roll rate about the panel normal: L.p / P in sun pointing, else 0 [rad/s]


def _tail_sample(
    xp: Any, ctx: StepContext, sci: Any, so: SunOrbit, st: _Settling, carry: Carry,
    x: tuple[Any, ...],
) -> Carry:  # fmt: skip
    """One sample of the settled tail (see :func:`settled_tail`), held before t_settle."""
    ii, axis, p_b = ctx.inertia, st.axis, ctx.p_b
    t_a, t_b, hq0, hq1, hq2, hq3, om0, om1, om2, dist1 = x
    act = t_b > carry.t_settle
    dt_k = xp.maximum(t_b - xp.maximum(t_a, carry.t_settle), 0.0)
    tau = xp.maximum(t_b - carry.t_settle, 0.0)
    theta = st.theta_w * xp.exp(-st.decay * tau)
    cth, sth = _cos_sin(0.5 * theta, 2)  # theta / 2 <= pi / 2
    e_t = (cth, sth * axis[0], sth * axis[1], sth * axis[2])
    # Sun pointing: the roll about the panel normal at the damping-equilibrium rate.
    cph, sph = _cos_sin(0.5 * st.roll * tau, 2)  # exact for |roll tau| <= 4 rad
    b_sun = _qcompose((cph, sph * p_b[0], sph * p_b[1], sph * p_b[2]), st.b_rn_sun)
    b_rn = tuple(xp.where(sci, h_, s_) for h_, s_ in zip((hq0, hq1, hq2, hq3), b_sun,
                                                         strict=True))  # fmt: skip
    quat_t = _qcompose(e_t, b_rn)  # [BN] = [BR] [RN]
    c_t = _qdcm(quat_t)
    w_rn = _cv(c_t, (om0, om1, om2))
    w_t = tuple(-(st.decay * theta) * axis[i] + xp.where(sci, w_rn[i], st.roll * p_b[i])
                for i in range(3))  # fmt: skip
    # H_N: trapezoidal disturbance impulse (the dump has finished before settling).
    c_prev, h_cur = carry.dcm_prev, carry.h_total_n
    tq_prev, tq_now = _ctv(c_prev, ctx.torque_b), _ctv(c_t, ctx.torque_b)
    h_cur = tuple(h_cur[i] + 0.5 * (tq_now[i] + tq_prev[i]) * dt_k for i in range(3))
    hb = _cv(c_t, h_cur)
    iw = _cv(ii, w_t)
    wt = tuple(((hb[i] - iw[i]) * ctx.inv_js - w_t[i]) * (1.0 / RPM_TO_RAD_S) for i in range(3))
    wheel_max = xp.maximum(
        carry.max_wheel, xp.maximum(xp.abs(wt[0]), xp.maximum(xp.abs(wt[1]), xp.abs(wt[2])))
    )
    lit_k = _lit_fraction(xp, carry.dist_prev, dist1)
    cos_now, q, q_min, energy = _power_battery(xp, carry, c_t, so, lit_k, dt_k, ctx)

    def sel(new: Any, old: Any) -> Any:
        return xp.where(act, new, old)

    def sel3(new: Sequence[Any], old: Sequence[Any]) -> Any:
        return tuple(xp.where(act, a, b) for a, b in zip(new, old, strict=True))

    return carry._replace(
        quat_bn=sel3(quat_t, carry.quat_bn),
        omega_bn=sel3(w_t, carry.omega_bn),
        h_total_n=sel3(h_cur, carry.h_total_n),
        charge_wh=sel(q, carry.charge_wh),
        min_charge_wh=sel(q_min, carry.min_charge_wh),
        max_wheel=sel(wheel_max, carry.max_wheel),
        energy_j=sel(energy, carry.energy_j),
        cos_prev=sel(cos_now, carry.cos_prev),
        dcm_prev=sel3(c_t, carry.dcm_prev),
        wheel_rpm=sel3(wt, carry.wheel_rpm),
        lit_s=sel(carry.lit_s + lit_k * dt_k, carry.lit_s),
        dist_prev=sel(dist1, carry.dist_prev),
    )


def settled_tail(
    carry: Carry,
    sci: Any,
    so: SunOrbit,
    dump: DumpRequest,
    ctx: StepContext,
    consts: SurrogateConstants,
    xp: Any,
) -> Carry:
    """Stage 4.

    The settled tail in closed form, from ``t_settle`` to the decision end, at the TAIL_SAMPLES
    evenly spaced sample times after it (the first interval partial).

    The error left at the settling time decays about its eigen-axis at decay_scale times the
    slow root of s^2 + (P/I_e) s + K/(4 I_e); the reference is the Hill frame (``sci``) or the
    sun-pointing attitude reached, rolling about the panel normal at L.p / P (issue 10:
    ``locationPointing`` has no roll stiffness, so the roll component of the disturbance is
    balanced by the rate damping alone). Returns the carry at the decision end (``max_wheel``
    in rpm, ``wheel_rpm`` set).
    """
    del dump  # finished before settling (see _slew_substep)
    ii, p_b, quat = ctx.inertia, ctx.p_b, carry.quat_bn
    c_bn = _qdcm(quat)
    sig_nadir = _q_to_mrp(xp, _qcompose(quat, _qconj(carry.hill_prev)))
    sig_sun = _sun_error_soa(xp, p_b, ctx.perp, _cv(c_bn, so.s_n))
    sig_w = tuple(xp.where(sci, sig_nadir[i], sig_sun[i]) for i in range(3))
    axis_norm = xp.sqrt(_dot3(sig_w, sig_w))
    ok = axis_norm > 1e-15
    inv_ax = 1.0 / xp.where(ok, axis_norm, 1.0)
    axis = tuple(xp.where(ok, sig_w[i] * inv_ax, p_b[i]) for i in range(3))
    i_e = _dot3(axis, _cv(ii, axis))
    b_, k_ = ctx.p_gain / i_e, ctx.k_gain / (4.0 * i_e)
    settling = _Settling(
        axis=cast(Any, axis),
        theta_w=4.0 * xp.arctan(axis_norm),
        decay=consts.decay_scale * 0.5 * (b_ - xp.sqrt(xp.maximum(b_ * b_ - 4 * k_, 0.0))),
        b_rn_sun=_qcompose(_qconj(_mrp_to_q(sig_sun)), quat),  # [RN] = [BR]^T [BN]
        roll=xp.where(sci, 0.0, ctx.roll_rate),
    )
    # Wheel speeds at the settling time (the end, for a spacecraft that never settles).
    hb = _cv(c_bn, carry.h_total_n)
    iw = _cv(ii, carry.omega_bn)
    wheel0 = tuple(((hb[i] - iw[i]) * ctx.inv_js - carry.omega_bn[i]) * (1.0 / RPM_TO_RAD_S)
                   for i in range(3))  # fmt: skip
    kt = ctx.tail_idx  # tail samples (indices into times)
    ka = np.concatenate([[0], kt[:-1]])
    xs = (
        xp.asarray(ctx.times[ka]),
        xp.asarray(ctx.times[kt]),
        *(a[kt] for a in so.b_hn),
        *(a[kt] for a in so.omega_rn_n),
        so.dist[kt],
    )
    carry = carry._replace(max_wheel=carry.max_wheel / RPM_TO_RAD_S, dcm_prev=c_bn,
                           wheel_rpm=wheel0)  # fmt: skip
    return _scan(xp, lambda c, x: _tail_sample(xp, ctx, sci, so, settling, c, x), carry, xs)


def outcome(
    carry: Carry, sci: Any, so: SunOrbit, params: LEOParams, xp: Any
) -> tuple[tuple[Any, Any, Any], Any, Any]:
    """Stage 5.

    Nadir error at the decision end, reward (Eq. 18) and failure code (battery first, as in
    Basilisk; codes index :data:`FAILURE_REASONS`): (sigma_end, reward, failure).
    """
    overspeed = carry.max_wheel > params.wheel_speed_limit_rpm
    failure = xp.where(carry.min_charge_wh <= 0.0, 1, xp.where(overspeed, 2, 0)).astype(xp.int64)
    hill_end = tuple(a[-1] for a in so.b_hn)
    sigma_end = _q_to_mrp(xp, _qcompose(carry.quat_bn, _qconj(hill_end)))
    r_sci = 1.0 / (1.0 + _dot3(sigma_end, sigma_end)) / params.n_decisions
    reward = xp.where(failure > 0, -1.0, xp.where(sci, r_sci, 0.0))
    return sigma_end, reward, failure


def step(
    state: SurrogateState,
    modes: Any,
    params: LEOParams,
    consts: SurrogateConstants,
    xp: Any = np,
) -> tuple[SurrogateState, Any, Any, dict[str, Any]]:
    """Advance every spacecraft one decision under its mode (0 science, 1 charge, 2 desat).

    The stages :func:`sun_orbit`, :func:`dump_request`, :func:`slew`, :func:`settled_tail`
    and :func:`outcome`, in that order. Returns ``(new_state, reward (N,), failure (N,) int64,
    info)``; failure codes index :data:`FAILURE_REASONS`. ``info`` holds per-spacecraft
    ``power_generated_w`` (mean over the decision) [W], ``sunlit_fraction``,
    ``max_wheel_speed_rpm``, ``min_stored_charge_wh``, ``dumped_nms`` and ``peak_rate_rad_s``.
    """
    ctx = step_context(params, consts)
    modes = xp.asarray(modes)
    sci = modes == SCIENCE
    so = sun_orbit(state, ctx, params, xp)
    dump = dump_request(state, modes == DESATURATION, ctx, params, consts, xp)
    carry = slew(state, sci, so, dump, ctx, xp)
    peak_rate = xp.sqrt(carry.peak_rate2)
    carry = settled_tail(carry, sci, so, dump, ctx, consts, xp)
    sigma_end, reward, failure = outcome(carry, sci, so, params, xp)
    new_state = SurrogateState(
        time_s=state.time_s + float(ctx.times[-1]),
        elements=state.elements,
        quat_bn=xp.stack(carry.quat_bn, axis=-1),
        omega_bn_rad_s=xp.stack(carry.omega_bn, axis=-1),
        h_total_n_nms=xp.stack(carry.h_total_n, axis=-1),
        stored_charge_wh=carry.charge_wh,
        wheel_speed_rpm=xp.stack(carry.wheel_rpm, axis=-1),
        sigma_br_nadir=xp.stack(sigma_end, axis=-1),
        # strongly typed, as the input state: a weak-typed output made jit trace step twice
        eclipse=xp.where(so.dist[-1] < 0, 1.0, 0.0).astype(xp.float64),
        u_last=xp.stack(carry.u_prev, axis=-1),
    )
    total = float(params.decision_dt_s)
    info = {
        "power_generated_w": carry.energy_j / total,
        "sunlit_fraction": carry.lit_s / total,
        "max_wheel_speed_rpm": carry.max_wheel,
        "min_stored_charge_wh": carry.min_charge_wh,
        "dumped_nms": dump.total_nms,
        "peak_rate_rad_s": peak_rate,
    }
    return new_state, reward, failure, info


def summary(state: SurrogateState, xp: Any = np) -> dict[str, Any]:
    """State summary with BasiliskLEOSim's keys, units and meaning (values at the boundary)."""
    return {
        "sigma_BR_nadir": state.sigma_br_nadir,
        "sigma_BN": xp.stack(
            _q_to_mrp(xp, tuple(state.quat_bn[..., i] for i in range(4))), axis=-1
        ),
        "omega_BN_rad_s": state.omega_bn_rad_s,
        "wheel_speed_rpm": state.wheel_speed_rpm,
        "stored_charge_wh": state.stored_charge_wh,
        "eclipse": state.eclipse,
    }

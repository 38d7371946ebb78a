"""Batched, pure dynamics of the Mars stationkeeping task (paper Eqs. 10-15).

Every function takes the array namespace ``xp`` (numpy or jax.numpy) and arrays shaped
``(N, ...)``; nothing is mutated in place, mode branches are ``where`` selections, and the
sensor noise is an argument. The same code therefore runs under numpy and, jitted, under JAX.

Per decision interval T (one mode for all of it):

* reference x* and (outside control) estimate x_hat: two-body, Eq. 11 / Eq. 14;
* truth x: two-body + J2 (Eq. 10 with a_p the J2 acceleration, scaled by ``j2_scale``);
* control mode (Eq. 13) applied to the *estimate*: x_hat'' = f(x*) - K1 e_c - K2 e_c', so the
  control error e_c = x_hat - x* obeys e_c'' = -K1 e_c - K2 e_c' exactly; its matrix
  exponential is tabulated once. The truth receives the same burn u, which cancels in the
  estimation error: e_est'' = f(x) + a_J2(x) - f(x_hat). Integrating e_est instead of x keeps
  the 10 s control transient out of the integrator;
* orbit determination (Eq. 15): e_est(T) = exp(a T) e_est(0) + w, w ~ N(0, (1 - exp(2 a T)) P+),
  the exact discretisation of e_est' = a e_est + q with white q of intensity 2|a| P+;
  P collapses to P+ (post-OD covariance). Otherwise P <- P + Q T (Eq. 14).

The nonlinear parts are integrated by fixed-step RK4 with all three bodies stacked in one
``(N, 3, 6)`` array so that each stage costs one gravity evaluation.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from opsrl.tasks.observation import Feature, ObservationModels, Quantity, Readout
from opsrl.tasks.stationkeep.params import StationkeepParams

FAILURE_REASONS = ("none", "state_error", "control_error")
SCIENCE, ORBIT_DETERMINATION, ORBIT_CONTROL = 0, 1, 2
_VEL_SCALE = ("mean_motion_rad_s", "obs_length_km")  # n L_obs: velocity-like observations


class StationkeepState(NamedTuple):
    """Batched state; all arrays (N, 6) in km and km/s (p_diag in km^2, km^2/s^2)."""

    x_true: Any
    x_ref: Any
    x_est: Any
    p_diag: Any


class Consts(NamedTuple):
    """Per-parameter-set constants closed over by the (jitted) step."""

    mu: float
    j2_mu_r2: float  # j2_scale * J2 * mu * R^2
    h: float
    n_sub: int
    n_decisions: int
    control_table: np.ndarray  # (2 n_sub + 1, 2, 2) e_c transition at half steps
    od_decay: float
    od_noise_std: np.ndarray  # (6,)
    p_post: np.ndarray
    q_t: np.ndarray  # Q * T
    ctrl_limit: float
    od_limit: float
    crit_s: float
    crit_c: float
    sci_len: float


def second_order_transition(k1: float, k2: float, t: np.ndarray) -> np.ndarray:
    """exp(A t) for A = [[0, 1], [-k1, -k2]] in closed form, shaped t.shape + (2, 2).

    Eigenvalues l1, l2 of A; for l1 != l2 (Sylvester):
    exp(A t) = ((l1 exp(l2 t) - l2 exp(l1 t)) I + (exp(l1 t) - exp(l2 t)) A) / (l1 - l2);
    for the repeated root exp(A t) = exp(l t) ((1 - l t) I + t A).
    """
    t = np.asarray(t, dtype=float)
    a = np.array([[0.0, 1.0], [-k1, -k2]])
    eye = np.eye(2)
    disc = complex(k2 * k2 - 4.0 * k1)
    if abs(disc) < 1e-14 * max(1.0, k2 * k2):
        lam = -k2 / 2.0
        el = np.exp(lam * t)[..., None, None]
        return el * ((1 - lam * t)[..., None, None] * eye + t[..., None, None] * a)
    sq = np.sqrt(disc)
    l1, l2 = (-k2 + sq) / 2.0, (-k2 - sq) / 2.0
    e1, e2 = np.exp(l1 * t), np.exp(l2 * t)
    c0 = ((l1 * e2 - l2 * e1) / (l1 - l2)).real
    c1 = ((e1 - e2) / (l1 - l2)).real
    return c0[..., None, None] * eye + c1[..., None, None] * a


def make_consts(p: StationkeepParams) -> Consts:
    """The constants one step needs, precomputed once per parameter set.

    The control mode's closed-loop transition matrices at every half sub-step (Eq. 13), the
    orbit-determination decay exp(a T) and noise 1-sigma (Eq. 15) [km, km/s], the covariance
    growth Q T per decision (Eq. 14) [km^2, km^2/s^2] and the failure and science limits [km].
    """
    n = p.n_substeps
    h = p.integrator_dt_s
    T = p.decision_dt_s
    table = second_order_transition(p.k1_per_s2, p.k2_per_s, np.arange(2 * n + 1) * (h / 2))
    decay = float(np.exp(p.a_est_per_s * T))
    noise_var = (1.0 - np.exp(2 * p.a_est_per_s * T)) * p.p_post_od_diag
    return Consts(
        mu=p.mu_km3_s2,
        j2_mu_r2=p.j2_scale * p.j2 * p.mu_km3_s2 * p.radius_km**2,
        h=h,
        n_sub=n,
        n_decisions=p.n_decisions,
        control_table=table,
        od_decay=decay,
        od_noise_std=np.sqrt(noise_var),
        p_post=p.p_post_od_diag,
        q_t=p.q_diag * T,
        ctrl_limit=p.control_linear_limit_km,
        od_limit=p.od_linear_limit_km,
        crit_s=p.state_error_crit_km,
        crit_c=p.control_error_crit_km,
        sci_len=p.science_length_km,
    )


def two_body_acceleration(r: Any, mu: float, xp: Any) -> Any:
    """Eq. 11: f*(r) = -mu r / |r|^3 for r shaped (..., 3)."""
    r2 = xp.sum(r * r, axis=-1, keepdims=True)
    return -mu * r / (r2 * xp.sqrt(r2))


def j2_acceleration(r: Any, j2_mu_r2: float, xp: Any) -> Any:
    """Zonal J2 acceleration (the perturbation a_p of Eq. 10); j2_mu_r2 = J2 mu R^2."""
    r2 = xp.sum(r * r, axis=-1, keepdims=True)
    z2_r2 = r[..., 2:3] ** 2 / r2
    k = -1.5 * j2_mu_r2 / (r2 * r2 * xp.sqrt(r2))
    factor = xp.concatenate([1.0 - 5.0 * z2_r2, 1.0 - 5.0 * z2_r2, 3.0 - 5.0 * z2_r2], axis=-1)
    return k * r * factor


def norm3(v: Any, xp: Any) -> Any:
    """Norm of the position part of (..., 6) states."""
    return xp.sqrt(xp.sum(v[..., :3] ** 2, axis=-1))


def _rhs_vectorised(y: Any, ec: Any, ctrl: Any, c: Consts, xp: Any) -> Any:
    """:func:`_rhs` on (N, 3, 3) position blocks: fewer, larger array calls (numpy)."""
    r = y[..., :3]
    cm = ctrl[:, None]
    xhat_r = r[:, 0] + ec[:, :3]  # the estimate's position in control mode (analytic e_c)
    p_est = xp.where(cm, xhat_r, r[:, 1])
    p_true = xp.where(cm, xhat_r + r[:, 2], r[:, 2])
    g = two_body_acceleration(xp.stack([r[:, 0], p_est, p_true], axis=1), c.mu, xp)
    a_true = g[:, 2] + j2_acceleration(p_true, c.j2_mu_r2, xp)
    a_third = a_true - xp.where(cm, g[:, 1], 0.0)  # e_est'' in control, x'' otherwise
    acc = xp.stack([g[:, 0], g[:, 1], a_third], axis=1)
    return xp.concatenate([y[..., 3:], acc], axis=-1)


def _rhs(y: Any, ec: Any, ctrl: Any, c: Consts, xp: Any, fused: bool = False) -> Any:
    """d/dt of the stacked (N, 3, 6) state [reference, estimate, truth-or-e_est].

    Two forms of the same operations in the same order (equal bit for bit under numpy,
    tested): :func:`_rhs_vectorised` (default: fewer array calls, 2.2x faster eagerly at
    N = 24) and, with ``fused`` under jit, :func:`_rhs_components`, which XLA fuses (the jax
    trainer's environment, :mod:`.functional`). Compiled, the fused form's last
    bits depend on the batch size (XLA's fused loops differ for N = 1 and N = 3), so the
    Gymnasium path keeps the vectorised form: a batch of N equals N single runs bit for bit
    (tests/conformance).
    """
    form = _rhs_components if fused and xp is not np else _rhs_vectorised
    return form(y, ec, ctrl, c, xp)


def _rhs_components(y: Any, ec: Any, ctrl: Any, c: Consts, xp: Any) -> Any:
    """:func:`_rhs` per Cartesian component on (N,) arrays (for XLA).

    The accelerations of :func:`two_body_acceleration` (Eq. 11) and :func:`j2_acceleration`
    with the same operations in the same order, but no sums over the size-3 axis and no
    broadcasts, so that XLA fuses a stage into a few loops (jitted, 64 steps of 24
    spacecraft ran 2.5x faster than the vectorised form).
    """
    r = y[..., :3]
    # positions per component j: reference, estimate (analytic e_c in control mode), truth
    ref, est, true = [], [], []
    for j in range(3):
        xhat_j = r[:, 0, j] + ec[:, j]
        ref.append(r[:, 0, j])
        est.append(xp.where(ctrl, xhat_j, r[:, 1, j]))
        true.append(xp.where(ctrl, xhat_j + r[:, 2, j], r[:, 2, j]))

    def r2(p: list[Any]) -> Any:
        return p[0] * p[0] + p[1] * p[1] + p[2] * p[2]

    def two_body(p: list[Any]) -> list[Any]:
        q = r2(p)
        den = q * xp.sqrt(q)
        return [-c.mu * pj / den for pj in p]

    g_ref, g_est, g_true = two_body(ref), two_body(est), two_body(true)
    q = r2(true)  # J2 at the truth's position, as j2_acceleration
    z2_r2 = true[2] ** 2 / q
    k = -1.5 * c.j2_mu_r2 / (q * q * xp.sqrt(q))
    factor = (1.0 - 5.0 * z2_r2, 1.0 - 5.0 * z2_r2, 3.0 - 5.0 * z2_r2)
    a_third = [  # e_est'' in control, x'' otherwise
        g_true[j] + k * true[j] * factor[j] - xp.where(ctrl, g_est[j], 0.0) for j in range(3)
    ]
    acc = xp.stack([xp.stack(a, axis=-1) for a in (g_ref, g_est, a_third)], axis=1)
    return xp.concatenate([y[..., 3:], acc], axis=-1)


def _control_error_at(ec0: Any, m: np.ndarray, xp: Any) -> Any:
    """e_c(t) = exp(A t) e_c(0) per axis, for a (2, 2) transition m."""
    pos = m[0, 0] * ec0[:, :3] + m[0, 1] * ec0[:, 3:]
    vel = m[1, 0] * ec0[:, :3] + m[1, 1] * ec0[:, 3:]
    return xp.concatenate([pos, vel], axis=-1)


def propagate(y: Any, ec0: Any, ctrl: Any, c: Consts, xp: Any, fused: bool = False) -> Any:
    """RK4 over one decision interval of the stacked state; returns y(T) (``fused``: _rhs)."""
    h = c.h
    tab = c.control_table
    for k in range(c.n_sub):
        e0 = _control_error_at(ec0, tab[2 * k], xp)
        e1 = _control_error_at(ec0, tab[2 * k + 1], xp)
        e2 = _control_error_at(ec0, tab[2 * k + 2], xp)
        k1 = _rhs(y, e0, ctrl, c, xp, fused)
        k2 = _rhs(y + (0.5 * h) * k1, e1, ctrl, c, xp, fused)
        k3 = _rhs(y + (0.5 * h) * k2, e1, ctrl, c, xp, fused)
        k4 = _rhs(y + h * k3, e2, ctrl, c, xp, fused)
        y = y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return y


def step(
    state: StationkeepState, modes: Any, noise: Any, c: Consts, xp: Any, fused: bool = False
) -> tuple[StationkeepState, Any, Any, dict[str, Any]]:
    """Advance every spacecraft one decision interval under its mode.

    Args:
        state: batched state.
        modes: (N,) ints, 0 science, 1 orbit determination, 2 orbit control.
        noise: (N, 6) standard normals (used by orbit determination only).
        c: constants from :func:`make_consts`.
        xp: numpy or jax.numpy.
        fused: under jit, the per-component right-hand side (:func:`_rhs`; the jax trainer).

    Returns:
        (new state, reward (N,), failure code (N,), info dict of (N,) arrays).
    """
    x, xr, xh, pd = state
    ec0 = xh - xr
    eest0 = x - xh
    want_ctrl = modes == ORBIT_CONTROL
    want_od = modes == ORBIT_DETERMINATION
    ctrl = want_ctrl & (norm3(ec0, xp) <= c.ctrl_limit)
    od = want_od & (norm3(eest0, xp) <= c.od_limit)

    third = xp.where(ctrl[:, None], eest0, x)
    y = propagate(xp.stack([xr, xh, third], axis=1), ec0, ctrl, c, xp, fused)
    xr_t = y[:, 0]
    xh_ctrl = xr_t + _control_error_at(ec0, c.control_table[-1], xp)
    x_t = xp.where(ctrl[:, None], xh_ctrl + y[:, 2], y[:, 2])
    xh_coast = xp.where(ctrl[:, None], xh_ctrl, y[:, 1])
    eest_t = c.od_decay * eest0 + c.od_noise_std * noise
    xh_t = xp.where(od[:, None], x_t - eest_t, xh_coast)
    pd_t = xp.where(od[:, None], c.p_post, pd + c.q_t)

    es = norm3(x_t - xr_t, xp)
    ec = norm3(xh_t - xr_t, xp)
    failure = xp.where(es > c.crit_s, 1, xp.where(ec > c.crit_c, 2, 0))
    science = (modes == SCIENCE) / (c.n_decisions * (1.0 + (es / c.sci_len) ** 2))
    reward = xp.where(failure > 0, -1.0, science)
    info = {
        "state_error_km": es,
        "control_error_km": ec,
        "estimation_error_km": norm3(x_t - xh_t, xp),
        "mode_inoperative": (want_ctrl & ~ctrl) | (want_od & ~od),
        "sigma_pos_km": xp.sqrt(xp.sum(pd_t[:, :3], axis=-1)),
    }
    return StationkeepState(x_t, xr_t, xh_t, pd_t), reward, failure, info


OBSERVATIONS = ObservationModels(
    quantities=(
        Quantity("x_est", 6, "km, km/s"),
        Quantity("x_ref", 6, "km, km/s"),
        Quantity("sigma", 6, "km, km/s"),
        Quantity("control_error", 6, "km, km/s", terms=(("x_est", 1.0), ("x_ref", -1.0))),
    ),
    models={
        # estimate and reference over a_ref (positions) and a_ref n (velocities); sigma
        "full": (
            Feature("x_est", scale="ref_sma_km", components=(0, 3)),
            Feature("x_est", scale=("ref_sma_km", "mean_motion_rad_s"), components=(3, 6)),
            Feature("x_ref", scale="ref_sma_km", components=(0, 3)),
            Feature("x_ref", scale=("ref_sma_km", "mean_motion_rad_s"), components=(3, 6)),
            Feature("sigma", scale="obs_length_km", components=(0, 3)),
            Feature("sigma", scale=("mean_motion_rad_s", "obs_length_km"), components=(3, 6)),
        ),
        # control error e_c = x_hat - x* and sigma over L_obs and n L_obs
        "error_vector": (
            Feature("control_error", scale="obs_length_km", components=(0, 3)),
            Feature("control_error", scale=_VEL_SCALE, components=(3, 6)),
            Feature("sigma", scale="obs_length_km", components=(0, 3)),
            Feature("sigma", scale=_VEL_SCALE, components=(3, 6)),
        ),
        # the Lyapunov-style reduction: norms of the same four blocks
        "ldr": (
            Feature("control_error", "norm", "obs_length_km", (0, 3)),
            Feature("control_error", "norm", _VEL_SCALE, (3, 6)),
            Feature("sigma", "norm", "obs_length_km", (0, 3)),
            Feature("sigma", "norm", _VEL_SCALE, (3, 6)),
        ),
    },
    readouts=(
        Readout("control_error_km", "control_error", "norm", (0, 3)),
        Readout("sigma_pos_km", "sigma", "norm", (0, 3)),
    ),
)
"""Observation models (paper Sec. III.A.1, Fig. 14): ``full`` 18, ``error_vector`` 12,
``ldr`` 4 values; the readouts are what the shield's abstraction classifies."""


def observe(state: StationkeepState, obs_model: str, p: StationkeepParams, xp: Any) -> Any:
    """Observation of the named model (:data:`OBSERVATIONS`); the truth is never observed.

    sigma = sqrt(diag P), the estimator's 1-sigma (Eq. 16's sigma); float64, callers cast.
    """
    if obs_model not in OBSERVATIONS.models:
        raise ValueError(f"obs_model={obs_model!r}: expected one of {sorted(OBSERVATIONS.models)}")
    values = {"x_est": state.x_est, "x_ref": state.x_ref, "sigma": xp.sqrt(state.p_diag)}
    return OBSERVATIONS.observe(values, obs_model, p, xp)

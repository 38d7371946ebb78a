"""Stationkeeping dynamics against analytic solutions and independent integrators."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from opsrl.astro import elements_to_rv, kepler_propagate, rv_to_elements
from opsrl.tasks.stationkeep import dynamics as d
from opsrl.tasks.stationkeep.params import StationkeepParams

P = StationkeepParams()
C = d.make_consts(P)
X0 = elements_to_rv(P.mu_km3_s2, 7100.0, 0.02, 0.7, 0.3, 0.2, 0.1)
ORBIT_DECISIONS = 61  # 61 x 300 s = 18,300 s, just over one 18,110 s orbit


def _state(x_true, x_ref=None, x_est=None, p_diag=None, n=1):
    x_ref = X0 if x_ref is None else x_ref
    x_est = x_true if x_est is None else x_est
    p_diag = P.p0_diag if p_diag is None else p_diag
    b = lambda v: np.broadcast_to(v, (n, 6)).copy()  # noqa: E731
    return d.StationkeepState(b(x_true), b(x_ref), b(x_est), b(p_diag))


def _run(state, modes, n_steps, consts=C):
    infos = []
    for _ in range(n_steps):
        state, r, f, info = d.step(state, np.asarray(modes), np.zeros((len(modes), 6)), consts, np)
        infos.append((r, f, info))
    return state, infos


def test_elements_round_trip():
    a, e, i, om, w, f = rv_to_elements(P.mu_km3_s2, X0)
    np.testing.assert_allclose(
        [a, e, i, om, w, f], [7100.0, 0.02, 0.7, 0.3, 0.2, 0.1], rtol=1e-12, atol=1e-12
    )


def test_two_body_reference_matches_kepler_to_a_metre_per_orbit():
    state, _ = _run(_state(X0), [0], ORBIT_DECISIONS)
    exact = kepler_propagate(P.mu_km3_s2, X0, ORBIT_DECISIONS * P.decision_dt_s)
    # x_ref and x_est both follow two-body (Eq. 11, Eq. 14).
    assert np.linalg.norm(state.x_ref[0, :3] - exact[:3]) < 1e-3  # km
    assert np.linalg.norm(state.x_est[0, :3] - exact[:3]) < 1e-3
    assert np.linalg.norm(state.x_ref[0, 3:] - exact[3:]) < 1e-6  # km/s


def _j2_rhs(t, y):
    r = y[None, :3]
    a = d.two_body_acceleration(r, P.mu_km3_s2, np) + d.j2_acceleration(r, C.j2_mu_r2, np)
    return np.concatenate([y[3:], a[0]])


def test_j2_truth_matches_solve_ivp_to_a_metre_per_orbit():
    state, _ = _run(_state(X0), [0], ORBIT_DECISIONS)
    t_end = ORBIT_DECISIONS * P.decision_dt_s
    sol = solve_ivp(_j2_rhs, (0.0, t_end), X0, method="DOP853", rtol=1e-10, atol=1e-10)
    assert np.linalg.norm(state.x_true[0, :3] - sol.y[:3, -1]) < 1e-3  # km
    # and J2 matters: the two-body reference has drifted by kilometres
    assert np.linalg.norm(state.x_true[0, :3] - state.x_ref[0, :3]) > 10.0


def test_j2_truth_in_control_mode_matches_solve_ivp():
    """Control (Eq. 13) steers the estimate; the truth gets the same burn, integrated as e_est."""
    x_ref = elements_to_rv(P.mu_km3_s2, 7105.0, 0.02, 0.7, 0.3, 0.2, 0.105)
    x_est = X0 + np.array([2.0, -1.0, 0.5, 1e-3, 0.0, -5e-4])
    k1, k2 = P.k1_per_s2, P.k2_per_s

    def rhs(t, y):  # truth, estimate, reference stacked; burn computed from the estimate
        r = y.reshape(3, 6)
        g = d.two_body_acceleration(r[:, :3], P.mu_km3_s2, np)
        ec = r[1] - r[2]
        u = -(g[1] - g[2]) - k1 * ec[:3] - k2 * ec[3:]
        aj2 = d.j2_acceleration(r[0:1, :3], C.j2_mu_r2, np)[0]
        acc = [g[0] + aj2 + u, g[1] + u, g[2]]
        return np.concatenate([np.concatenate([r[i, 3:], acc[i]]) for i in range(3)])

    y0 = np.concatenate([X0, x_est, x_ref])
    sol = solve_ivp(rhs, (0.0, P.decision_dt_s), y0, method="DOP853", rtol=1e-10, atol=1e-12)
    state, _ = _run(_state(X0, x_ref, x_est), [d.ORBIT_CONTROL], 1)
    ref = sol.y[:, -1].reshape(3, 6)
    assert np.linalg.norm(state.x_true[0, :3] - ref[0, :3]) < 1e-4  # km, i.e. 10 cm
    assert np.linalg.norm(state.x_est[0, :3] - ref[1, :3]) < 1e-4


def _energy_j2(x):
    r = np.linalg.norm(x[:3])
    u_j2 = C.j2_mu_r2 / (2 * r**3) * (3 * x[2] ** 2 / r**2 - 1)
    return 0.5 * x[3:] @ x[3:] - P.mu_km3_s2 / r + u_j2


def test_energy_and_angular_momentum():
    state, _ = _run(_state(X0), [0], ORBIT_DECISIONS)
    e0 = _energy_j2(X0)
    # J2 is conservative and axisymmetric: energy (with the J2 potential) and h_z are conserved.
    assert abs(_energy_j2(state.x_true[0]) - e0) < 1e-9 * abs(e0)
    hz0 = np.cross(X0[:3], X0[3:])[2]
    assert abs(np.cross(state.x_true[0, :3], state.x_true[0, 3:])[2] - hz0) < 1e-9 * abs(hz0)
    # ...but the orbit plane precesses, so h_x, h_y change (by more than 1e-4 relative)
    h0 = np.cross(X0[:3], X0[3:])
    h1 = np.cross(state.x_true[0, :3], state.x_true[0, 3:])
    assert np.linalg.norm(h1[:2] - h0[:2]) > 1e-4 * np.linalg.norm(h0)
    # the two-body reference conserves the full angular momentum vector and Kepler energy
    hr = np.cross(state.x_ref[0, :3], state.x_ref[0, 3:])
    assert np.linalg.norm(hr - h0) < 1e-9 * np.linalg.norm(h0)


@pytest.mark.parametrize("k1,k2", [(0.01, 0.1), (0.01, 0.2), (0.01, 0.5), (0.04, 0.05)])
def test_control_transition_matches_expm(k1, k2):
    t = np.array([0.0, 1.0, 30.0, 300.0])
    a = np.array([[0.0, 1.0], [-k1, -k2]])
    got = d.second_order_transition(k1, k2, t)
    for ti, g in zip(t, got, strict=True):
        np.testing.assert_allclose(g, scipy.linalg.expm(a * ti), rtol=1e-10, atol=1e-13)


def test_control_mode_error_follows_matrix_exponential_and_vanishes():
    x_ref = X0
    ec0 = np.array([1.0, -0.5, 0.2, 1e-3, 2e-3, -1e-3])
    state, [(r, f, info)] = _run(_state(X0 + ec0, x_ref, X0 + ec0), [d.ORBIT_CONTROL], 1)
    ec = state.x_est[0] - state.x_ref[0]
    a6 = np.block(
        [[np.zeros((3, 3)), np.eye(3)], [-P.k1_per_s2 * np.eye(3), -P.k2_per_s * np.eye(3)]]
    )
    np.testing.assert_allclose(ec, scipy.linalg.expm(a6 * P.decision_dt_s) @ ec0, atol=1e-12)
    assert np.linalg.norm(ec[:3]) < 1e-5  # km: the control law drives e_c to zero
    assert f[0] == 0 and r[0] == 0.0  # no science reward outside science mode


def test_orbit_determination_error_statistics():
    n = 4000
    e0 = np.array([3.0, -2.0, 1.0, 1e-3, 0.0, 0.0])
    state = _state(X0, X0, X0 - e0, n=n)
    rng = np.random.default_rng(1)
    new, _, _, _ = d.step(state, np.ones(n, dtype=int), rng.standard_normal((n, 6)), C, np)
    err = new.x_true - new.x_est
    # exp(a T) = exp(-30): the prior error is gone; what remains is N(0, P+) (Eq. 15)
    sd = np.sqrt(P.p_post_od_diag)
    np.testing.assert_allclose(err.mean(0) / sd, 0.0, atol=4 / np.sqrt(n))
    np.testing.assert_allclose(err.std(0) / sd, 1.0, atol=0.05)
    np.testing.assert_allclose(new.p_diag, np.broadcast_to(P.p_post_od_diag, (n, 6)))


def test_covariance_grows_by_q_outside_estimation():
    state, _ = _run(_state(X0, p_diag=P.p_post_od_diag), [0], 3)
    np.testing.assert_allclose(state.p_diag[0], P.p_post_od_diag + 3 * P.q_diag * 300.0)
    p10 = P.replace(q_scale=10.0)
    state, _ = _run(_state(X0, p_diag=P.p_post_od_diag), [0], 1, d.make_consts(p10))
    np.testing.assert_allclose(state.p_diag[0], P.p_post_od_diag + 10 * P.q_diag * 300.0)


def test_science_reward_and_failure_bounds():
    # on the reference (and without J2 to pull the truth off it) science earns 1/n_decisions
    c0 = d.make_consts(P.replace(j2_scale=0.0))
    _, [(r, f, _)] = _run(_state(X0, X0, X0), [0], 1, c0)
    assert f[0] == 0 and r[0] == pytest.approx(1 / P.n_decisions, rel=1e-12)
    # 1 km off (radially): reward halves (L = 1 km)
    x = X0 * (1 + 1.0 / np.linalg.norm(X0[:3]))
    x[3:] = X0[3:] * np.sqrt(np.linalg.norm(X0[:3]) / np.linalg.norm(x[:3]))
    _, [(r, f, info)] = _run(_state(x, X0, X0), [0], 1)
    es = info["state_error_km"][0]
    assert r[0] == pytest.approx(1 / (P.n_decisions * (1 + es**2)))
    # beyond the critical state error: failure code 1 and reward -1
    far = elements_to_rv(P.mu_km3_s2, 7100.0, 0.02, 0.7, 0.3, 0.2, 0.1 + 0.02)  # ~140 km
    _, [(r, f, _)] = _run(_state(far, X0, X0), [0], 1)
    assert f[0] == 1 and r[0] == -1.0
    # estimate far from the reference: control-error failure
    _, [(r, f, _)] = _run(_state(X0, X0, far), [1 - 1], 1)
    assert f[0] == 2 and r[0] == -1.0


def test_modes_fail_outside_linear_regime():
    off = elements_to_rv(P.mu_km3_s2, 7100.0, 0.02, 0.7, 0.3, 0.2, 0.1 + 0.0125)  # ~88 km
    # control error 88 km > 80 km linear limit: no burn, error unchanged to first order
    s, [(_, _, info)] = _run(_state(X0, off, X0), [d.ORBIT_CONTROL], 1)
    assert bool(info["mode_inoperative"][0])
    assert info["control_error_km"][0] > 80.0
    # estimation error 88 km > 50 km: OD does not converge, P keeps growing
    s, [(_, _, info)] = _run(_state(X0, X0, off, p_diag=P.p_post_od_diag), [1], 1)
    assert bool(info["mode_inoperative"][0])
    assert info["estimation_error_km"][0] > 50.0
    np.testing.assert_allclose(s.p_diag[0], P.p_post_od_diag + P.q_diag * 300.0)


def test_jax_and_numpy_agree():
    jnp = pytest.importorskip("jax.numpy")
    from opsrl.xp import jax_numpy

    jnp = jax_numpy()
    rng = np.random.default_rng(3)
    ics = [P.sample(rng) for _ in range(6)]
    state = d.StationkeepState(
        np.stack([i.x_true for i in ics]),
        np.stack([i.x_ref for i in ics]),
        np.stack([i.x_est for i in ics]),
        np.tile(P.p0_diag, (6, 1)),
    )
    modes = np.array([0, 1, 2, 0, 1, 2])
    noise = rng.standard_normal((6, 6))
    a = d.step(state, modes, noise, C, np)
    b = d.step(state, modes, noise, C, jnp)
    for x, y in zip(a[0], b[0], strict=True):
        np.testing.assert_allclose(np.asarray(y), x, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(np.asarray(b[1]), a[1], rtol=1e-12)


def test_component_rhs_equals_vectorised_rhs_bit_for_bit():
    # the jitted form (per component, for XLA) does the numpy form's operations in its order
    rng = np.random.default_rng(5)
    ics = [P.sample(rng) for _ in range(6)]
    x, xr, xe = (np.stack([getattr(i, k) for i in ics]) for k in ("x_true", "x_ref", "x_est"))
    ctrl = np.array([True, False, True, False, True, False])
    y = np.stack([xr, xe, np.where(ctrl[:, None], x - xe, x)], axis=1)
    y = y + 1e-3 * rng.standard_normal(y.shape)  # not on any special orbit
    ec = xe - xr
    a = d._rhs_vectorised(y, ec, ctrl, C, np)
    b = d._rhs_components(y, ec, ctrl, C, np)
    assert a.shape == b.shape == (6, 3, 6)
    np.testing.assert_array_equal(b, a)
    mu_r2 = P.mu_km3_s2 / 7100.0**2  # the reference and estimate accelerate at ~mu / r^2
    np.testing.assert_allclose(np.linalg.norm(a[:, :2, 3:], axis=-1), mu_r2, rtol=0.05)


def test_params_validation_names_field():
    from opsrl.tasks.base import ConfigError

    with pytest.raises(ConfigError, match="j2_scale"):
        StationkeepParams(j2_scale=float("nan"))
    with pytest.raises(ConfigError, match="mu_km3_s2"):
        StationkeepParams(mu_km3_s2=-1.0)
    with pytest.raises(ConfigError, match="integrator_dt_s"):
        StationkeepParams(integrator_dt_s=7.0)
    with pytest.raises(ConfigError, match="not_a_field"):
        StationkeepParams().replace(not_a_field=1)

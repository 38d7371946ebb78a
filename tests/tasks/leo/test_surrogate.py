"""Physics checks of the LEO surrogate (paper Sec. IV.B) with stated bounds, and numpy/JAX parity.

No Basilisk here: the references are analytic (power balance of panel and load, the
cylindrical-shadow eclipse fraction, momentum conservation) or the surrogate's own structure.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from opsrl.tasks.leo import surrogate as sur
from opsrl.tasks.leo.ephemeris import julian_date, sun_position_m
from opsrl.tasks.leo.params import LEOParams
from tests.tasks.leo import oracles

CONSTS = sur.SurrogateConstants.load()


def _run(params, ics, modes_seq):
    state = sur.initial_state(ics, params, CONSTS)
    out = []
    for m in modes_seq:
        modes = np.broadcast_to(np.asarray(m), (len(ics),)).astype(np.int64)
        state, reward, failure, info = sur.step(state, modes, params, CONSTS, np)
        out.append((state, reward, failure, info))
    return out


def _wheel_momentum(state, params):
    return sur.wheel_inertia_kg_m2(params) * np.linalg.norm(
        state.wheel_speed_rpm * sur.RPM_TO_RAD_S, axis=-1
    )


def test_nadir_settles_within_one_decision() -> None:
    # Demo IC: static attitude 62 deg off nadir; random ICs: up to 180 deg.
    p = LEOParams()
    rng = np.random.default_rng(1)
    ics = [p.demonstration_ic()] + [p.sample(rng) for _ in range(20)]
    s0 = sur.initial_state(ics, p, CONSTS)
    assert np.linalg.norm(s0.sigma_br_nadir[0]) == pytest.approx(0.2808, abs=1e-3)
    ((state, reward, failure, _),) = _run(p, ics, [0])
    err = np.linalg.norm(state.sigma_br_nadir, axis=-1)
    assert err[0] < 1e-4  # demo IC: |sigma_BR| < 1e-4 after 180 s
    # Any slew up to 180 deg: |sigma_BR| < 1.5e-2 after 180 s (Basilisk, same 21 ICs: worst
    # 1.07e-2, surrogate 7.6e-3: slews against large wheel momentum take longer).
    assert err.max() < 1.5e-2
    assert np.all(failure == 0)
    np.testing.assert_allclose(reward, 1.0 / p.n_decisions, rtol=2.5e-4)  # sigma^2 < 2.25e-4
    # Settled nadir: body rate = orbit rate about the orbit normal (body z).
    n = math.sqrt(p.mu_earth_m3_s2 / (p.sma_km * 1e3) ** 3)
    np.testing.assert_allclose(state.omega_bn_rad_s[0], [0.0, 0.0, n], atol=1e-5)


def test_heavier_spacecraft_settles_slower() -> None:
    ics = [LEOParams().demonstration_ic()]
    errs = []
    for mass in (200.0, 400.0):
        p = LEOParams(mass_kg=mass)
        ((_, _, _, info),) = _run(p, ics, [0])
        errs.append(info["peak_rate_rad_s"][0])
    assert errs[1] < errs[0]  # torque-limited: lower peak rate for the heavier body


def test_sun_pointing_charges_in_sunlight_only() -> None:
    p = LEOParams()
    ic = p.demonstration_ic()
    steps = _run(p, [ic], [1] * 32)
    q = [ic.stored_charge_wh] + [s.stored_charge_wh[0] for s, *_ in steps]
    lit = np.array([info["sunlit_fraction"][0] for *_, info in steps])
    p_max = steps[1][3]["power_generated_w"][0]
    # Settled and sunlit: the full panel power eta A S (S = 1361 W/m^2 at ~1.008 AU).
    assert p_max == pytest.approx(0.2 * 0.06 * 1361.0 / 1.0082**2, rel=2e-3)
    dq_sun = (p_max - p.load_w) * p.decision_dt_s / 3600.0
    assert q[2] - q[1] == pytest.approx(dq_sun, abs=1e-6)
    k = int(np.flatnonzero(lit == 0.0)[1])  # a decision wholly in eclipse
    assert q[k + 1] - q[k] == pytest.approx(-p.load_w * p.decision_dt_s / 3600.0, abs=1e-9)
    assert max(q) <= p.battery_capacity_wh


def test_desaturation_near_rest_lowers_wheel_momentum() -> None:
    p = LEOParams()
    ic = dataclasses.replace(p.demonstration_ic(), wheel_speed_rpm=(1500.0, -1200.0, 900.0))
    steps = _run(p, [ic], [1, 2])
    before, after = steps[0][0], steps[1][0]
    # near rest in sun pointing (the 180 s slew against 25 N m s of wheel momentum ends at
    # ~1e-4 rad/s, stepped per FSW period as in Basilisk)
    assert np.linalg.norm(before.omega_bn_rad_s) < 2e-4
    h0, h1 = _wheel_momentum(before, p)[0], _wheel_momentum(after, p)[0]
    assert h0 > 15.0
    # thrMomentumManagement requests the dump to hs_min = 4 N m s; the pulses take ~60 s, over
    # which the free roll about the Sun line turns the body-fixed impulses a little, so the
    # wheels end above hs_min. Basilisk (0.1 s desaturation dynamics) ends at 5.31 N m s from
    # this IC, passing 4.0 at ~70 s.
    assert h1 == pytest.approx(5.31, abs=0.3)
    assert h1 > p.hs_min_nms


def test_desaturation_while_tumbling_can_increase_wheel_momentum() -> None:
    # Paper Sec. IV.B.2: the dump ignores hub momentum, and body-fixed impulses are smeared.
    p = LEOParams()
    base = dataclasses.replace(p.demonstration_ic(), wheel_speed_rpm=(700.0, 700.0, 0.0))
    tumble = dataclasses.replace(base, omega_bn_rad_s=(0.0, 0.0, 0.15))
    rest = _run(p, [base], [2])[0][0]
    fast = _run(p, [tumble], [2])[0][0]
    h0 = _wheel_momentum(sur.initial_state([base], p, CONSTS), p)[0]
    assert _wheel_momentum(rest, p)[0] < h0
    assert _wheel_momentum(fast, p)[0] > h0


def test_eclipse_fraction_matches_cylindrical_shadow() -> None:
    # Orbit period exactly 32 decisions; eclipse fraction = acos(sqrt(1 - (R/r)^2) / cos beta)/pi.
    period = 32 * 180.0
    sma_km = (LEOParams().mu_earth_m3_s2 * (period / (2 * math.pi)) ** 2) ** (1 / 3) / 1e3
    p = LEOParams(sma_km=sma_km, demo_ecc=0.0, demo_inc_deg=30.0, demo_raan_deg=200.0)
    state = sur.initial_state([p.demonstration_ic()], p, CONSTS)
    steps = _run(p, [p.demonstration_ic()], [0] * 32)
    dark = 1.0 - np.mean([info["sunlit_fraction"][0] for *_, info in steps])
    s_n = sun_position_m(
        julian_date(__import__("datetime").datetime.fromisoformat(p.epoch_utc))
        + period / 2 / 86400.0
    )
    s_n = s_n / np.linalg.norm(s_n)
    _, h_hat, _, _ = sur._orbit(np, state.elements, np.zeros((1, 1)), p)
    beta = math.asin(float(h_hat[0, 0] @ s_n))
    ratio = p.earth_radius_km / sma_km
    expect = math.acos(math.sqrt(1 - ratio**2) / math.cos(beta)) / math.pi
    assert 0.25 < expect < 0.45
    assert dark == pytest.approx(expect, abs=0.003)


def test_failures_battery_then_wheels() -> None:
    p = LEOParams()
    ic = p.demonstration_ic()
    # Battery: 0.1 W h and the 5 W load in nadir pointing empties it within the decision.
    empty = dataclasses.replace(ic, stored_charge_wh=0.1)
    _, reward, failure, _ = _run(p, [empty], [0])[0]
    assert failure[0] == 1 and reward[0] == -1.0
    fast = dataclasses.replace(ic, wheel_speed_rpm=(3100.0, 0.0, 0.0))
    _, reward, failure, _ = _run(p, [fast], [1])[0]
    assert failure[0] == 2 and reward[0] == -1.0
    both = dataclasses.replace(fast, stored_charge_wh=0.1)
    assert _run(p, [both], [0])[0][2][0] == 1  # battery reported first, as in Basilisk
    ok = _run(p, [ic], [0])[0][2]
    assert ok[0] == 0


def test_summary_keys_and_momentum_conservation() -> None:
    p = LEOParams()
    rng = np.random.default_rng(3)
    ics = [p.sample(rng) for _ in range(4)]
    state = sur.initial_state(ics, p, CONSTS)
    summ = sur.summary(state, np)
    assert set(summ) == {
        "sigma_BR_nadir",
        "sigma_BN",
        "omega_BN_rad_s",
        "wheel_speed_rpm",
        "stored_charge_wh",
        "eclipse",
    }
    np.testing.assert_allclose(summ["sigma_BN"], [ic.sigma_bn for ic in ics], atol=1e-12)
    np.testing.assert_allclose(summ["wheel_speed_rpm"], [ic.wheel_speed_rpm for ic in ics])
    # Science and charge: H_N changes only by the disturbance torque impulse (<= 2e-4 * 180).
    for m in (0, 1):
        new, *_ = sur.step(state, np.full(4, m), p, CONSTS, np)
        dh = np.linalg.norm(new.h_total_n_nms - state.h_total_n_nms, axis=-1)
        assert np.all(dh <= 2e-4 * 180.0 + 1e-9)


def test_constants_roundtrip(tmp_path) -> None:
    c = dataclasses.replace(CONSTS, torque_scale=0.95)
    path = tmp_path / "cal.json"
    c.save(path, report={"note": "test"})
    assert sur.SurrogateConstants.load(path) == c
    hash(c)


def test_numpy_and_jax_agree() -> None:
    from opsrl.xp import jax_numpy

    jnp = jax_numpy()
    if jnp is None:
        pytest.skip("jax not installed")
    import functools

    import jax

    p = LEOParams()
    rng = np.random.default_rng(7)
    ics = [p.demonstration_ic()] + [p.sample(rng) for _ in range(15)]
    s_np = sur.initial_state(ics, p, CONSTS)
    s_jx = jax.tree_util.tree_map(jnp.asarray, s_np)
    f = jax.jit(functools.partial(sur.step, params=p, consts=CONSTS, xp=jnp))
    for _ in range(6):
        modes = rng.integers(0, 3, len(ics))
        s_np, r_np, f_np, i_np = sur.step(s_np, modes, p, CONSTS, np)
        s_jx, r_jx, f_jx, i_jx = f(s_jx, jnp.asarray(modes))
        for a, b in zip(s_np, s_jx, strict=True):
            np.testing.assert_allclose(np.asarray(b), a, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.asarray(r_jx), r_np, rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(np.asarray(f_jx), f_np)
        for key in i_np:
            np.testing.assert_allclose(np.asarray(i_jx[key]), i_np[key], rtol=1e-9, atol=1e-9)


# -- the fast kernels against their reference forms --------------------------------------------
def test_polynomial_trig_is_exact_to_rounding() -> None:
    x = np.linspace(-2.0, 2.0, 401)
    c, s = sur._cos_sin(x, 2)
    np.testing.assert_allclose(c, np.cos(x), rtol=0, atol=2e-15)
    np.testing.assert_allclose(s, np.sin(x), rtol=0, atol=2e-15)
    c, sc = sur._cos_sinc(x * x, 2)
    np.testing.assert_allclose(sc * x, np.sin(x), rtol=0, atol=2e-15)
    for x_max in (1e-3, 0.117, 0.5, 3.0):
        dbl, terms = sur._taylor_terms(x_max)
        xs = np.linspace(-x_max, x_max, 101)
        c, s = sur._cos_sin(xs, dbl, terms)
        np.testing.assert_allclose(c, np.cos(xs), rtol=0, atol=1e-14)
        np.testing.assert_allclose(s, np.sin(xs), rtol=0, atol=1e-14)


def test_quaternion_helpers_match_dcm_forms() -> None:
    rng = np.random.default_rng(11)
    qa, qb = (rng.standard_normal((4, 50)) for _ in range(2))
    qa, qb = qa / np.linalg.norm(qa, axis=0), qb / np.linalg.norm(qb, axis=0)
    a, b = oracles.quat_to_dcm(np, qa.T), oracles.quat_to_dcm(np, qb.T)
    ab = oracles.quat_to_dcm(np, np.stack(sur._qcompose(tuple(qa), tuple(qb)), axis=-1))
    np.testing.assert_allclose(ab, a @ b, atol=1e-14)
    np.testing.assert_allclose(np.stack(sur._q_to_mrp(np, tuple(qa)), -1), sur.dcm_to_mrp(np, a),
                               atol=1e-13)  # fmt: skip
    sig = rng.uniform(-0.6, 0.6, (50, 3))
    np.testing.assert_allclose(
        oracles.quat_to_dcm(np, np.stack(sur._mrp_to_q(tuple(sig.T)), -1)),
        sur.mrp_to_dcm(np, sig),
        atol=1e-14,
    )
    # locationPointing error: generic, nearly aligned and nearly opposite sun directions.
    p_b = np.array(LEOParams().panel_normal_b, dtype=float)
    perp = np.cross(p_b, [0.3, 0.5, 0.81])
    perp /= np.linalg.norm(perp)
    s_b = rng.standard_normal((50, 3))
    s_b[0], s_b[1] = p_b + 1e-9 * perp, -p_b + 1e-7 * perp
    s_b /= np.linalg.norm(s_b, axis=-1, keepdims=True)
    fast = np.stack(sur._sun_error_soa(np, tuple(p_b), tuple(perp), tuple(s_b.T)), -1)
    np.testing.assert_allclose(fast, oracles.sun_error(np, p_b, s_b), atol=1e-12)


def test_fast_orbit_matches_reference_orbit() -> None:
    p = LEOParams(ecc_max=0.05, sma_km=9000.0)  # and e = 0.2 below
    rng = np.random.default_rng(12)
    ics = [p.demonstration_ic()] + [p.sample(rng) for _ in range(40)]
    ics += [dataclasses.replace(ics[-1], ecc=0.2, true_anomaly_deg=f) for f in (10.0, 200.0)]
    el = sur.initial_state(ics, p, CONSTS).elements
    t0 = rng.uniform(0.0, 2e5, len(ics))
    times = sur.sample_times_s(p)
    s_n = rng.standard_normal((len(ics), 3))
    s_n /= np.linalg.norm(s_n, axis=-1, keepdims=True)
    b_hn, dist, omega_rn = sur._orbit_soa(np, el, t0, times, p, tuple(s_n.T))
    r_n, h_hat, hill, f_dot = sur._orbit(np, el, t0[:, None] + times[None, :], p)
    hill_fast = oracles.quat_to_dcm(np, np.stack(b_hn, axis=-1)).swapaxes(0, 1)
    # Kepler's equation is interpolated between knots (cubic Hermite): the error bound is
    # e n^4 h^4 / 384 to leading order in e; allow 5x for e = 0.2 (measured 4.1x).
    n = math.sqrt(p.mu_earth_m3_s2 / (p.sma_km * 1e3) ** 3)
    h = float(times[-1] - times[0]) / (sur.KEPLER_KNOTS - 1)
    bound = 5.0 * 0.2 * n**4 * h**4 / 384  # rad
    assert bound < 1e-7  # 60 cm at 9,000 km
    np.testing.assert_allclose(hill_fast, hill, atol=bound)
    ref = sur._shadow_distance_m(np, r_n, s_n[:, None, :], p.earth_radius_km * 1e3)
    np.testing.assert_allclose(dist.T, ref, rtol=0, atol=p.sma_km * 1e3 * bound)  # metres
    np.testing.assert_allclose(np.stack(omega_rn, -1).swapaxes(0, 1), f_dot[..., None] * h_hat,
                               rtol=0, atol=n * bound)  # fmt: skip


def test_hermite_weights_reproduce_cubics() -> None:
    knots = np.array([0.0, 90.0, 180.0])
    tau = sur.sample_times_s(LEOParams())
    alpha, beta = sur._hermite_weights(tau, knots)
    for coeffs in ((1.0, 0.0, 0.0, 0.0), (0.3, -2.0, 0.01, 1e-4), (0.0, 0.0, 0.0, -3e-6)):
        f = np.polynomial.Polynomial(coeffs)
        df = f.deriv()
        np.testing.assert_allclose(alpha @ f(knots) + beta @ df(knots), f(tau), rtol=1e-12,
                                   atol=1e-12)  # fmt: skip


def test_jax_step_traces_each_loop_once() -> None:
    # The sub-steps are one lax.scan body, not Python-unrolled: small program, fast compile.
    from opsrl.xp import jax_numpy

    jnp = jax_numpy()
    if jnp is None:
        pytest.skip("jax not installed")
    import functools

    import jax

    p = LEOParams()
    state = jax.tree_util.tree_map(
        jnp.asarray, sur.initial_state([p.demonstration_ic()] * 3, p, CONSTS)
    )
    f = functools.partial(sur.step, params=p, consts=CONSTS, xp=jnp)
    jaxpr = jax.make_jaxpr(f)(state, jnp.zeros(3, dtype=jnp.int64))
    names = [e.primitive.name for e in jaxpr.eqns]
    assert names.count("scan") >= 2  # samples of the orbit, attitude sub-steps (and the tail)
    assert len(jaxpr.eqns) < 2000  # unrolled: ~19,000


def test_jax_step_returns_the_state_types_it_takes() -> None:
    # Same shapes, dtypes and weak types in and out: a jitted step fed its own output is not
    # traced again (a weak-typed eclipse flag made every caller compile the step twice).
    from opsrl.xp import jax_numpy

    jnp = jax_numpy()
    if jnp is None:
        pytest.skip("jax not installed")
    import functools

    import jax

    p = LEOParams()
    state = jax.tree_util.tree_map(
        jnp.asarray, sur.initial_state([p.demonstration_ic()] * 3, p, CONSTS)
    )
    f = functools.partial(sur.step, params=p, consts=CONSTS, xp=jnp)
    out = jax.eval_shape(f, state, jnp.zeros(3, dtype=jnp.int64))[0]
    for name, a, b in zip(state._fields, state, out, strict=True):
        assert (b.shape, b.dtype, b.weak_type) == (a.shape, a.dtype, a.weak_type), name


@pytest.mark.parametrize(
    "mass_kg",  # the default run keeps the light end (the largest slew rates)
    [200.0, *(pytest.param(m, marks=pytest.mark.slow) for m in (330.0, 400.0))],
)
def test_attitude_integration_is_stable_over_the_mass_range(mass_kg) -> None:
    # Table 5's 200-400 kg. With explicit rate damping, P dt / I = 2.8 for the 200 kg box at
    # dt = 4 s: the loop chattered against the torque limit and a 1e-12 rad/s perturbation grew
    # to ~60 rpm of wheel speed in 30 decisions. The trapezoidal damping keeps it at rounding.
    p = dataclasses.replace(LEOParams(), mass_kg=mass_kg)
    rng = np.random.default_rng(4)
    ics = [p.sample(rng) for _ in range(16)]
    sa = sur.initial_state(ics, p, CONSTS)
    sb = sa._replace(omega_bn_rad_s=sa.omega_bn_rad_s + 1e-12)
    for _ in range(30):
        modes = rng.integers(0, 3, len(ics))
        sa, *_ = sur.step(sa, modes, p, CONSTS, np)
        sb, *_ = sur.step(sb, modes, p, CONSTS, np)
    assert np.abs(sa.wheel_speed_rpm - sb.wheel_speed_rpm).max() < 1e-6


def test_dump_pulses_deliver_the_request_on_the_flight_software_schedule() -> None:
    # thrForceMapping's min-norm forces on the thruster couples reproduce the torque request
    # exactly (the couples' torques sum to zero, so subtracting min(F) changes nothing), and
    # thrMomentumDumping fires at most one FSW period per pulse, first at t = 1 s, then every
    # 5 s (desat_wait_periods = 4).
    p = LEOParams()
    req = (np.array([2.164, 0.0]), np.array([-1.03, 0.3]), np.array([-1.287, 0.0]))
    on = sur.dump_on_times_s(np, req, p)
    assert min(float(np.min(o)) for o in on) == 0.0  # one couple idle, as Basilisk's mapping
    np.testing.assert_allclose([float(o[0]) for o in on], [1.556, 2.413, 0.0, 2.413], atol=2e-3)
    times = np.array([0.0, 1.0, 1.5, 6.0, 6.5, 11.5, 100.0, 180.0])
    np.testing.assert_array_equal(sur.dump_pulse_counts(times, p), [0, 0, 1, 1, 2, 3, 20, 36])
    imp = sur.dump_impulses(np, on, times, p)
    total = np.array([np.sum(c, axis=0) for c in imp])  # (3, 2)
    np.testing.assert_allclose(total, np.stack(req), atol=1e-12)
    first = np.array([c[1, 0] for c in imp])  # the first pulse: every active couple fires 1 s
    a, _ = sur.dump_couples()
    np.testing.assert_allclose(first, 0.9 * (a[0] + a[1] + a[3]), atol=1e-12)


def test_sun_pointing_roll_drift_matches_damping_equilibrium() -> None:
    # Issue 10: locationPointing has no roll stiffness, so the disturbance's component along
    # the panel normal is balanced by the rate damping alone: the body rolls about the Sun
    # line at omega_p = (L_B . p_B) / P (3.2991e-6 rad/s nominal), as Basilisk does.
    p = LEOParams()
    steps = _run(p, [p.demonstration_ic()], [1] * 6)
    pb = np.asarray(p.panel_normal_b, dtype=float)
    pb /= np.linalg.norm(pb)
    analytic = float(np.dot(p.disturbance_torque_nm, pb)) / p.mrp_p_nms
    q1, q2 = steps[-2][0].quat_bn[0], steps[-1][0].quat_bn[0]
    rel = sur._qcompose(tuple(q2), sur._qconj(tuple(q1)))  # [B2 B1]
    roll = 2.0 * np.arctan2(np.dot(rel[1:], pb), rel[0]) / p.decision_dt_s
    assert roll == pytest.approx(analytic, rel=0.05)
    assert float(np.dot(steps[-1][0].omega_bn_rad_s[0], pb)) == pytest.approx(analytic, rel=0.05)

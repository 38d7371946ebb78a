"""Basilisk backend of the LEO task checked against analytic references (paper Sec. IV.B).

Every check states its initial condition, its bound and where the reference comes from:
rigid-body kinematics and the Hill frame recomputed with numpy, cylindrical-shadow geometry,
the power balance of the panel and load, the disturbance torque's momentum build-up, and the
Sun's position at the 2021 equinox and solstice.
"""

from __future__ import annotations

import dataclasses
import math
from datetime import datetime

import numpy as np
import pytest

pytest.importorskip("Basilisk")

from opsrl.tasks.leo.basilisk import (
    FAILURE_BATTERY,
    FAILURE_WHEEL,
    BasiliskLEOSim,
    julian_date,
    sun_position_m,
)
from opsrl.tasks.leo.params import EARTH_J2, LEOInitialCondition, LEOParams

pytestmark = pytest.mark.basilisk

WHEEL_JS_KG_M2 = 50.0 / (6000.0 * 2 * math.pi / 60)  # HR16 50 N m s at 6000 rpm
SOLAR_FLUX_1AU_W_M2 = 1361.0
AU_M = 1.495978707e11


# -- independent references ----------------------------------------------------------------
def dcm_to_mrp(c: np.ndarray) -> np.ndarray:
    """Short-rotation MRP of a DCM via the quaternion (Shepperd's method)."""
    tr = np.trace(c)
    b = np.empty(4)
    b2 = np.array([1 + tr, 1 + 2 * c[0, 0] - tr, 1 + 2 * c[1, 1] - tr, 1 + 2 * c[2, 2] - tr]) / 4
    k = int(np.argmax(b2))
    b[k] = math.sqrt(b2[k])
    if k == 0:
        b[1:] = np.array([c[1, 2] - c[2, 1], c[2, 0] - c[0, 2], c[0, 1] - c[1, 0]]) / (4 * b[0])
    elif k == 1:
        b[0] = (c[1, 2] - c[2, 1]) / (4 * b[1])
        b[2] = (c[0, 1] + c[1, 0]) / (4 * b[1])
        b[3] = (c[2, 0] + c[0, 2]) / (4 * b[1])
    elif k == 2:
        b[0] = (c[2, 0] - c[0, 2]) / (4 * b[2])
        b[1] = (c[0, 1] + c[1, 0]) / (4 * b[2])
        b[3] = (c[1, 2] + c[2, 1]) / (4 * b[2])
    else:
        b[0] = (c[0, 1] - c[1, 0]) / (4 * b[3])
        b[1] = (c[2, 0] + c[0, 2]) / (4 * b[3])
        b[2] = (c[1, 2] + c[2, 1]) / (4 * b[3])
    if b[0] < 0:
        b = -b
    return b[1:] / (1 + b[0])


def mrp_to_dcm(s: np.ndarray) -> np.ndarray:
    s = np.asarray(s, dtype=float)
    s2 = s @ s
    sk = np.array([[0, -s[2], s[1]], [s[2], 0, -s[0]], [-s[1], s[0], 0]])
    return np.eye(3) + (8 * sk @ sk - 4 * (1 - s2) * sk) / (1 + s2) ** 2


def hill_dcm(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """[HN]: rows are radial, along-track and orbit-normal unit vectors."""
    ir = r / np.linalg.norm(r)
    ih = np.cross(r, v)
    ih /= np.linalg.norm(ih)
    return np.array([ir, np.cross(ih, ir), ih])


def inertial_momentum(summary: dict, params: LEOParams) -> np.ndarray:
    """Hub plus wheel angular momentum about the centre of mass, inertial frame [N m s]."""
    h_b = params.inertia_kg_m2 @ summary["omega_BN_rad_s"]
    h_b = h_b + WHEEL_JS_KG_M2 * (
        summary["wheel_speed_rpm"] * math.pi / 30 + summary["omega_BN_rad_s"]
    )
    return mrp_to_dcm(summary["sigma_BN"]).T @ h_b


def cylindrical_eclipse_fraction(radius_km: float, sma_km: float, beta_rad: float) -> float:
    """Fraction of a circular orbit inside a cylindrical Earth shadow at Sun beta angle."""
    c = math.sqrt(1.0 - (radius_km / sma_km) ** 2) / math.cos(beta_rad)
    return math.acos(c) / math.pi if c < 1.0 else 0.0


def polar_orbit_for_beta(sun_dir: np.ndarray, beta_rad: float) -> float:
    """RAAN [deg] of the i = 90 deg orbit whose normal makes sin(beta) with the Sun line."""
    a = math.hypot(sun_dir[0], sun_dir[1])
    phi = math.atan2(sun_dir[1], sun_dir[0])
    return math.degrees(phi + math.asin(math.sin(beta_rad) / a)) % 360.0


def antisolar_true_anomaly(raan_deg: float, inc_deg: float, sun_dir: np.ndarray) -> float:
    """True anomaly [deg] (argp = 0) of the orbit point farthest behind the Earth."""
    om, inc = math.radians(raan_deg), math.radians(inc_deg)
    n_hat = np.array([math.cos(om), math.sin(om), 0.0])
    h_hat = np.array([math.sin(inc) * math.sin(om), -math.sin(inc) * math.cos(om), math.cos(inc)])
    return math.degrees(math.atan2(-sun_dir @ np.cross(h_hat, n_hat), -sun_dir @ n_hat)) % 360.0


# -- fixtures ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def params() -> LEOParams:
    return LEOParams.demonstration()


@pytest.fixture(scope="module")
def sim(params: LEOParams) -> BasiliskLEOSim:
    return BasiliskLEOSim(params)


@pytest.fixture(scope="module")
def sun_dir(sim: BasiliskLEOSim, params: LEOParams) -> np.ndarray:
    return np.asarray(sim.reset(params.demonstration_ic())["sun_direction_N"])


def polar_ic(
    params: LEOParams, sun_dir: np.ndarray, beta_deg: float, **changes: object
) -> LEOInitialCondition:
    raan = polar_orbit_for_beta(sun_dir, math.radians(beta_deg))
    ic = LEOInitialCondition(
        sma_km=params.sma_km,
        ecc=0.0,
        inc_deg=90.0,
        raan_deg=raan,
        argp_deg=0.0,
        true_anomaly_deg=0.0,
        wheel_speed_rpm=(400.0, 400.0, 400.0),
        stored_charge_wh=10.0,
    )
    return dataclasses.replace(ic, **changes)


# -- parameters ---------------------------------------------------------------------------
def test_params_validation_names_field_and_value() -> None:
    with pytest.raises(ValueError, match="mass_kg"):
        LEOParams(mass_kg=-1.0)
    with pytest.raises(ValueError, match="load_w=nan"):
        LEOParams(load_w=float("nan"))
    with pytest.raises(ValueError, match="dynamics_dt_s"):
        LEOParams(dynamics_dt_s=0.7)
    with pytest.raises(ValueError, match="ic"):
        LEOParams(ic="sometimes")  # type: ignore[arg-type]


def test_sample_demo_and_random_ranges() -> None:
    demo = LEOParams.demonstration().sample(np.random.default_rng(0))
    assert (demo.ecc, demo.inc_deg, demo.raan_deg) == (1e-4, 45.0, 45.0)
    assert demo.wheel_speed_rpm == (400.0, 400.0, 400.0) and demo.stored_charge_wh == 15.0
    assert demo.sigma_bn == (0.0, 0.0, 0.0) and demo.omega_bn_rad_s == (0.0, 0.0, 0.0)
    rng = np.random.default_rng(1)
    ics = [LEOParams.nominal().sample(rng) for _ in range(200)]
    assert all(0 <= ic.ecc <= 0.05 and -90 <= ic.inc_deg <= 90 for ic in ics)
    assert all(max(abs(w) for w in ic.wheel_speed_rpm) <= 800 for ic in ics)
    assert all(8 <= ic.stored_charge_wh <= 20 for ic in ics)
    assert all(np.linalg.norm(ic.sigma_bn) <= 1 + 1e-12 for ic in ics)
    assert all(np.linalg.norm(ic.omega_bn_rad_s) <= 1e-4 for ic in ics)


def test_sun_ephemeris_at_2021_equinox_and_solstice() -> None:
    # 2021 March equinox 09:37 UTC, June solstice 03:32 UTC (apparent longitudes 0 and 90 deg).
    eq = sun_position_m(julian_date(datetime(2021, 3, 20, 9, 37)))
    so = sun_position_m(julian_date(datetime(2021, 6, 21, 3, 32)))
    eps = math.radians(23.4365)
    assert np.degrees(np.arccos(eq[0] / np.linalg.norm(eq))) < 0.02
    expected = np.array([0.0, math.cos(eps), math.sin(eps)])
    assert np.degrees(np.arccos(so @ expected / np.linalg.norm(so))) < 0.02
    assert abs(np.linalg.norm(eq) / AU_M - 0.9960) < 1e-3  # Earth-Sun distance in March


# -- attitude -----------------------------------------------------------------------------
@pytest.mark.parametrize("dynamics_dt_s", [1.0, 0.1])
def test_nadir_pointing_settles(params: LEOParams, dynamics_dt_s: float) -> None:
    """Demonstration IC (sigma_BN = 0 at rest; 62.4 deg from nadir): |sigma_BR| < 0.01
    (4.6 deg) within 90 s and < 1e-3 (0.46 deg) within 150 s; the end-of-decision error
    matches a numpy recomputation from the Hill frame to 1e-9."""
    p = params.replace(dynamics_dt_s=dynamics_dt_s)
    s = BasiliskLEOSim(p)
    start = s.reset(p.demonstration_ic())
    angle0 = 4 * math.degrees(math.atan(np.linalg.norm(start["sigma_BR_nadir"])))
    assert 62.0 < angle0 < 63.0
    out = s.step(0)
    tr = out["trace"]
    t = tr["time_s"]
    err = tr["sigma_BR_norm"]
    assert err[t <= 5].max() > 0.2  # it starts far from nadir
    assert err[t >= 90].max() < 0.01
    assert err[t >= 150].max() < 1e-3
    sigma_ref = dcm_to_mrp(
        mrp_to_dcm(out["sigma_BN"]) @ hill_dcm(out["r_BN_N_m"], out["v_BN_N_m_s"]).T
    )
    np.testing.assert_allclose(out["sigma_BR_nadir"], sigma_ref, atol=1e-9)
    np.testing.assert_array_equal(out["sigma_BR"], out["sigma_BR_nadir"])
    # Eq. 18: science reward of a settled decision is (1/n) / (1 + |sigma|^2) ~ 1/540.
    assert out["reward"] == pytest.approx(
        1 / (1 + out["sigma_BR_nadir"] @ out["sigma_BR_nadir"]) / p.n_decisions, rel=1e-12
    )
    assert out["reward"] > 0.999999 / p.n_decisions
    assert not out["failed"] and out["failure_reason"] == ""


def test_sun_pointing_charges_in_sun_and_not_in_eclipse(
    params: LEOParams, sun_dir: np.ndarray
) -> None:
    """One orbit (32 decisions) of sun pointing on a beta = 0 polar orbit from 5 Wh:
    sunlit samples (after the 120 s slew) generate eta A S (AU/r)^2 to 0.5 %, eclipsed ones
    nothing, and the charge changes by (P - load) dt each second."""
    s = BasiliskLEOSim(params)
    s.reset(polar_ic(params, sun_dir, 0.0, stored_charge_wh=5.0))
    traces = [s.step(1)["trace"] for _ in range(32)]
    t = np.concatenate([tr["time_s"] for tr in traces])
    power = np.concatenate([tr["power_generated_w"] for tr in traces])
    shadow = np.concatenate([tr["shadow_factor"] for tr in traces])
    charge = np.concatenate([tr["stored_charge_wh"] for tr in traces])
    r_sun = np.linalg.norm(sun_position_m(julian_date(datetime(2021, 5, 4, 7, 47, 49))))
    p_max = (
        params.panel_efficiency * params.panel_area_m2 * SOLAR_FLUX_1AU_W_M2 * (AU_M / r_sun) ** 2
    )
    sunlit = (shadow == 1.0) & (t > 120)
    dark = shadow == 0.0
    assert sunlit.sum() > 3000 and dark.sum() > 1800
    np.testing.assert_allclose(power[sunlit], p_max, rtol=5e-3)
    assert np.all(power[dark] == 0.0)
    dq = np.diff(charge)
    net_wh = (power[1:] - params.load_w) * params.fsw_dt_s / 3600.0
    np.testing.assert_allclose(dq, net_wh, atol=1e-9)  # battery integrates the new sample
    assert dq[sunlit[1:]].min() > 0 and dq[dark[1:]].max() < 0
    assert 5.0 < charge[-1] < params.battery_capacity_wh


def test_desaturation_dumps_momentum_near_rest(params: LEOParams) -> None:
    """Wheels (1500, -1200, 900) rpm = 17.7 N m s, settled in sun pointing (|omega| ~ 1e-5
    rad/s): two desaturation decisions bring |h| below hs_min + 0.5 = 4.5 N m s, while sun
    pointing alone only adds the disturbance torque's tau dt (to 5 %)."""
    s = BasiliskLEOSim(params)
    ic = dataclasses.replace(params.demonstration_ic(), wheel_speed_rpm=(1500.0, -1200.0, 900.0))
    s.reset(ic)
    s.step(1)
    settled = s.step(1)
    assert np.linalg.norm(settled["omega_BN_rad_s"]) < 1e-4
    h0 = settled["wheel_speed_rpm"] * (math.pi / 30) * WHEEL_JS_KG_M2
    assert np.linalg.norm(h0) == pytest.approx(17.7, abs=0.1)
    # Control: without thrusters the system's inertial angular momentum changes only by the
    # disturbance impulse (the body barely turns, so [NB] tau dt).
    drift = s.step(1)
    dh_n = inertial_momentum(drift, params) - inertial_momentum(settled, params)
    nb = mrp_to_dcm(settled["sigma_BN"]).T
    np.testing.assert_allclose(
        dh_n, nb @ np.asarray(params.disturbance_torque_nm) * params.decision_dt_s, rtol=0.01
    )
    for _ in range(2):
        out = s.step(2)
    h = np.linalg.norm(out["wheel_speed_rpm"] * (math.pi / 30) * WHEEL_JS_KG_M2)
    assert h < params.hs_min_nms + 0.5
    assert np.linalg.norm(out["sigma_BR"]) < 0.01  # still sun pointing after the dump
    assert not out["failed"]


# -- environment --------------------------------------------------------------------------
@pytest.mark.parametrize("desat_dt_s", [0.1, 1.0])
def test_dump_delivers_the_thrMomentumManagement_request(params: LEOParams, desat_dt_s: float):
    """From rest in sun pointing, a small dump (0.57 N m s: sub-second pulses) changes the
    inertial momentum by the requested Delta H (body frame at the start) plus the disturbance
    impulse. At the 1 s dynamics step the thruster effector sees on-times only at RK4
    sub-steps (a pulse is 1/6 or 5/6 s of thrust), which is why desaturation decisions are
    integrated at desat_dynamics_dt_s = 0.1 s; the 1 s case documents the error (measured:
    2.8 % at 0.1 s, 68 % at 1 s)."""
    p = dataclasses.replace(params, desat_dynamics_dt_s=desat_dt_s)
    s = BasiliskLEOSim(p, record_trace=False)
    ic = dataclasses.replace(p.demonstration_ic(), wheel_speed_rpm=(318.7, -318.7, 318.7))
    s.reset(ic)
    s.step(1)
    settled = s.step(1)
    out = s.step(2)
    request_b = np.asarray(s.momentum_mgmt.deltaHOutMsg.read().torqueRequestBody)
    assert 0.5 < np.linalg.norm(request_b) < 0.7
    nb = mrp_to_dcm(settled["sigma_BN"]).T
    expect = nb @ (request_b + np.asarray(p.disturbance_torque_nm) * p.decision_dt_s)
    dh_n = inertial_momentum(out, p) - inertial_momentum(settled, p)
    err = np.linalg.norm(dh_n - expect) / np.linalg.norm(request_b)
    if desat_dt_s == 0.1:
        assert err < 0.1
    else:
        assert err > 0.4  # the quantised pulses: what 0.1 s avoids


@pytest.mark.parametrize("beta_deg", [0.0, 40.0, 60.0])
def test_eclipse_fraction_matches_cylindrical_shadow(
    params: LEOParams, sun_dir: np.ndarray, beta_deg: float
) -> None:
    """Circular polar orbit at Sun beta angle beta: the fraction of one orbital period with
    shadow factor < 0.5 (Basilisk's conical umbra + penumbra) equals the cylindrical-shadow
    fraction acos(sqrt(1 - (R/a)^2) / cos beta) / pi within 0.001 (6 s per orbit; measured
    differences 1e-4 at beta = 0 and 4e-4 at 60 deg, from the 16-46 s of penumbra)."""
    s = BasiliskLEOSim(params)
    s.reset(polar_ic(params, sun_dir, beta_deg))
    n_steps = math.ceil(params.orbit_period_s / params.decision_dt_s)
    shadow = np.concatenate([s.step(1)["trace"]["shadow_factor"] for _ in range(n_steps)])
    per_orbit = shadow[: round(params.orbit_period_s / params.fsw_dt_s)]
    fraction = float(np.mean(per_orbit < 0.5))
    expected = cylindrical_eclipse_fraction(
        params.earth_radius_km, params.sma_km, math.radians(beta_deg)
    )
    assert expected > 0.2
    assert fraction == pytest.approx(expected, abs=1e-3)


@pytest.mark.parametrize("j2", [0.0, EARTH_J2])
def test_orbit_matches_independent_propagation(params: LEOParams, j2: float) -> None:
    """Ten decisions (1800 s) on a random orbit: Basilisk's position agrees with scipy's
    DOP853 (rtol 1e-12) of two-body (+ J2) gravity to 1 cm (measured: 3 micrometres with the
    1 s RK4 step); J2 moves it by kilometres."""
    from scipy.integrate import solve_ivp

    p = params.replace(earth_j2=j2)
    ic = LEOParams.nominal().sample(np.random.default_rng(11))
    s = BasiliskLEOSim(p, record_trace=False)
    start = s.reset(ic)
    for _ in range(10):
        out = s.step(0)
    mu, re = p.mu_earth_m3_s2, p.earth_radius_km * 1e3

    def accel(_t: float, y: np.ndarray) -> np.ndarray:
        r = y[:3]
        rn = np.linalg.norm(r)
        a = -mu * r / rn**3
        if j2:
            k = 1.5 * j2 * mu * re**2 / rn**5
            z2 = 5 * r[2] ** 2 / rn**2
            a = a + k * r * np.array([z2 - 1, z2 - 1, z2 - 3])
        return np.concatenate([y[3:], a])

    y0 = np.concatenate([start["r_BN_N_m"], start["v_BN_N_m_s"]])
    ref = solve_ivp(accel, (0.0, out["time_s"]), y0, method="DOP853", rtol=1e-12, atol=1e-6)
    assert np.linalg.norm(out["r_BN_N_m"] - ref.y[:3, -1]) < 1e-2
    assert np.linalg.norm(out["v_BN_N_m_s"] - ref.y[3:, -1]) < 1e-5
    if j2:
        s0 = BasiliskLEOSim(params, record_trace=False)
        s0.reset(ic)
        for _ in range(10):
            point_mass = s0.step(0)
        assert np.linalg.norm(out["r_BN_N_m"] - point_mass["r_BN_N_m"]) > 1e3


# -- failures -----------------------------------------------------------------------------
def test_empty_battery_fails(params: LEOParams, sun_dir: np.ndarray) -> None:
    """0.05 Wh at the shadow's centre (beta = 0) with the 5 W load lasts 36 s: failure."""
    s = BasiliskLEOSim(params)
    raan = polar_orbit_for_beta(sun_dir, 0.0)
    f = antisolar_true_anomaly(raan, 90.0, sun_dir)
    start = s.reset(polar_ic(params, sun_dir, 0.0, true_anomaly_deg=f, stored_charge_wh=0.05))
    assert start["eclipse"] == 1.0 and start["shadow_factor"] == 0.0
    out = s.step(1)
    assert out["failed"] and out["failure_reason"] == FAILURE_BATTERY and out["reward"] == -1.0
    assert out["eclipse"] == 1.0 and out["stored_charge_wh"] == 0.0
    # Control: 2 Wh survives the same decision with 2 - 5 * 180 / 3600 = 1.75 Wh left.
    s.reset(polar_ic(params, sun_dir, 0.0, true_anomaly_deg=f, stored_charge_wh=2.0))
    out = s.step(1)
    assert not out["failed"]
    assert out["stored_charge_wh"] == pytest.approx(1.75, abs=1e-6)


def test_wheel_overspeed_fails(params: LEOParams) -> None:
    """Wheels at 490 rpm with a 500 rpm limit: the 62 deg slew to nadir exceeds it."""
    p = params.replace(wheel_speed_limit_rpm=500.0)
    ic = dataclasses.replace(p.demonstration_ic(), wheel_speed_rpm=(490.0, 490.0, 490.0))
    s = BasiliskLEOSim(p)
    s.reset(ic)
    out = s.step(0)
    assert out["failed"] and out["failure_reason"] == FAILURE_WHEEL and out["reward"] == -1.0
    assert np.abs(out["trace"]["wheel_speed_rpm"]).max() > 500.0
    # Control: the nominal 3000 rpm limit is not reached by the same decision.
    s_nominal = BasiliskLEOSim(params)
    s_nominal.reset(ic)
    assert not s_nominal.step(0)["failed"]


# -- determinism and reuse ---------------------------------------------------------------------
def _run(sim: BasiliskLEOSim, ic: LEOInitialCondition, modes: list[int]) -> list[dict]:
    return [sim.reset(ic)] + [sim.step(m) for m in modes]


def test_reset_is_deterministic(params: LEOParams) -> None:
    """Same IC, same modes, same simulator object: bit-identical summaries and traces, even
    after an unrelated episode in between."""
    s = BasiliskLEOSim(params)
    ic = LEOParams.nominal().sample(np.random.default_rng(7))
    modes = [0, 2, 1, 0, 2, 2, 1, 0]
    first = _run(s, ic, modes)
    _run(s, LEOParams.nominal().sample(np.random.default_rng(8)), [2, 1, 0])
    second = _run(s, ic, modes)
    for a, b in zip(first, second, strict=True):
        assert a.keys() == b.keys()
        for key in a:
            if key == "trace":
                for name in a[key]:
                    np.testing.assert_array_equal(a[key][name], b[key][name], err_msg=name)
            else:
                np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert first[-1]["time_s"] == pytest.approx(len(modes) * params.decision_dt_s)


def test_step_before_reset_bad_mode_and_overfull_battery(params: LEOParams) -> None:
    s = BasiliskLEOSim(params)
    with pytest.raises(RuntimeError):
        s.step(0)
    with pytest.raises(ValueError, match="stored_charge_wh"):
        s.reset(dataclasses.replace(params.demonstration_ic(), stored_charge_wh=25.0))
    s.reset(params.demonstration_ic())
    with pytest.raises(ValueError, match="mode"):
        s.step(3)


def test_full_demonstration_episode_with_a_greedy_rule(params: LEOParams) -> None:
    """540 decisions (97,200 s) from the demonstration IC under "charge below 6 Wh, dump above
    1000 rpm, else science": no failure, and an episode reward in [0.85, 1] (paper Table 4's
    heuristic scored 0.85 on this IC; 1 is the maximum by Eq. 18's scaling)."""
    s = BasiliskLEOSim(params, record_trace=False)
    out = s.reset(params.demonstration_ic())
    total = 0.0
    for _ in range(params.n_decisions):
        if out["stored_charge_wh"] < 6.0:
            mode = 1
        elif np.abs(out["wheel_speed_rpm"]).max() > 1000.0:
            mode = 2
        else:
            mode = 0
        out = s.step(mode)
        assert not out["failed"], out["failure_reason"]
        assert "trace" not in out
        total += out["reward"]
    assert out["time_s"] == pytest.approx(params.episode_duration_s)
    assert 0.85 <= total <= 1.0


def test_reused_simulation_dumps_again_after_reset():
    """Regression: a desaturation starting at the time stamp of the previous episode's last
    dump request was skipped by thrMomentumDumping after a reset."""
    p = LEOParams.demonstration()
    ic = dataclasses.replace(p.demonstration_ic(), wheel_speed_rpm=(1500.0, -1200.0, 900.0))
    sim = BasiliskLEOSim(p, record_trace=False)
    ends = []
    for _ in range(2):
        sim.reset(ic)
        for mode in (1, 1, 2):
            out = sim.step(mode)
        ends.append(np.asarray(out["wheel_speed_rpm"]))
    np.testing.assert_array_equal(ends[0], ends[1])
    assert np.linalg.norm(ends[1]) < 0.5 * np.linalg.norm([1500.0, -1200.0, 900.0])


@pytest.mark.slow  # the default run keeps Basilisk episodes in processes (procedures, shields)
def test_ppo_trains_on_basilisk_through_subprocesses(tmp_path):
    """``opsrl train --task leo --backend basilisk``: one simulation per worker process."""
    from opsrl.agents import ppo
    from opsrl.config import TrainConfig

    cfg = TrainConfig(
        task="leo", backend="basilisk", n_envs=2, n_steps=64, timesteps=256, checkpoint_every=0
    )
    res = ppo.train(cfg, tmp_path / "run", progress=False)
    assert res["status"] == "done" and res["num_timesteps"] >= 256
    assert (tmp_path / "run" / "checkpoint.safetensors").exists()

"""Basilisk attitude equilibria the surrogate must reproduce (issue 10), checked analytically.

* Sun-pointing roll drift: ``locationPointing`` constrains only the panel normal p to the Sun
  line, so the error has no roll component and the disturbance's roll torque L.p is balanced
  by the boresight rate damping alone: -P omega.p + L.p = 0, the body rolls about the Sun line
  at omega.p = L.p / P (mrpFeedback's gyroscopic feed-forward cancels omega x H). With the
  default torque L = 2e-4 N m (1, -1, 1)/sqrt(3) and p = -y: 1.1547e-4 / 35 = 3.299e-6 rad/s,
  independent of the inertia (so of the mass).
* Gravity-gradient torque (``gravity_gradient=True``): Basilisk's effector against
  3 mu / r^5 r_B x (I r_B), and the roll rate it drives, (L_gg . p) / P.
* Initial conditions beyond a failure limit are refused by both backends.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

pytest.importorskip("Basilisk")

from opsrl.tasks.base import ConfigError, get_task
from opsrl.tasks.leo.basilisk import BasiliskLEOSim
from opsrl.tasks.leo.params import LEOParams

pytestmark = pytest.mark.basilisk


def mrp_to_dcm(s: np.ndarray) -> np.ndarray:
    """[BN] of an MRP set (Schaub and Junkins, Eq. 3.153), independent of the package's."""
    s = np.asarray(s, dtype=float)
    s2 = s @ s
    sk = np.array([[0, -s[2], s[1]], [s[2], 0, -s[0]], [-s[1], s[0], 0]])
    return np.eye(3) + (8 * sk @ sk - 4 * (1 - s2) * sk) / (1 + s2) ** 2


def rotation_about(c_rel: np.ndarray, axis: np.ndarray) -> float:
    """Signed angle [rad] of a small rotation c_rel = [B2 B1] about the unit ``axis``."""
    # [B2 B1] = I - [phi x] for small phi: phi_i from the skew part.
    skew = 0.5 * (c_rel.T - c_rel)
    phi = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
    return float(phi @ axis)


@pytest.mark.parametrize("mass_kg", [330.0, 200.0])
@pytest.mark.parametrize("ic_seed", [None, 5])
def test_sun_pointing_roll_drift_is_L_dot_p_over_P(mass_kg: float, ic_seed: int | None) -> None:
    """After the slew settles (2 charge decisions), the third decision rolls about the Sun
    line at L.p / P within 5 %, as a rate and as the angle accumulated over 180 s."""
    p = LEOParams(mass_kg=mass_kg)
    ic = p.demonstration_ic() if ic_seed is None else p.sample(np.random.default_rng(ic_seed))
    p_b = np.asarray(p.panel_normal_b)
    rate = float(np.asarray(p.disturbance_torque_nm) @ p_b) / p.mrp_p_nms
    assert rate == pytest.approx(2e-4 / math.sqrt(3) / 35.0, rel=1e-12)  # 3.299e-6 rad/s
    sim = BasiliskLEOSim(p, record_trace=False)
    sim.reset(ic)
    sim.step(1)
    before = sim.step(1)
    after = sim.step(1)
    w = np.asarray(after["omega_BN_rad_s"])
    assert w @ p_b == pytest.approx(rate, rel=0.05)
    assert np.linalg.norm(w - (w @ p_b) * p_b) < 0.05 * rate  # a pure roll about the normal
    c1, c2 = mrp_to_dcm(before["sigma_BN"]), mrp_to_dcm(after["sigma_BN"])
    angle = rotation_about(c2 @ c1.T, p_b)
    assert angle == pytest.approx(rate * p.decision_dt_s, rel=0.05)  # 5.9e-4 rad
    # The Sun stays on the normal while it rolls: the pointing error is the small
    # K sigma = L_perp balance (|L_perp| / K ~ 2e-5), not a drift.
    assert np.linalg.norm(after["sigma_BR"]) < 1e-4


def test_gravity_gradient_torque_matches_analytic() -> None:
    """Effector output vs 3 mu / r^5 r_B x (I r_B) at the summary's state (within 2 %: the
    message is from the last integration step, 1 s old); with no other torque, the settled
    sun-pointing roll rate is (L_gg . p) / P."""
    p = LEOParams(gravity_gradient=True, disturbance_torque_nm=(0.0, 0.0, 0.0))
    sim = BasiliskLEOSim(p, record_trace=False)
    sim.reset(p.demonstration_ic())
    p_b = np.asarray(p.panel_normal_b)
    seen = []
    for k in range(4):
        out = sim.step(1)
        r_b = mrp_to_dcm(out["sigma_BN"]) @ np.asarray(out["r_BN_N_m"])
        r = np.linalg.norm(r_b)
        expect = 3.0 * p.mu_earth_m3_s2 / r**5 * np.cross(r_b, p.inertia_kg_m2 @ r_b)
        got = np.asarray(sim.gravity_gradient.gravityGradientOutMsg.read().gravityGradientTorque_B)
        assert np.linalg.norm(got - expect) < 0.02 * np.linalg.norm(expect)
        seen.append(np.linalg.norm(expect))
        if k >= 2:  # settled
            w_p = float(np.asarray(out["omega_BN_rad_s"]) @ p_b)
            assert w_p == pytest.approx(float(expect @ p_b) / p.mrp_p_nms, rel=0.05)
    n2 = p.mu_earth_m3_s2 / (p.sma_km * 1e3 * (1 - p.demo_ecc)) ** 3
    inertia = np.diag(p.inertia_kg_m2)
    bound = 1.5 * n2 * (inertia.max() - inertia.min())  # 7.2e-5 N m, at a 45 deg tilt
    assert 1e-6 < max(seen) <= bound
    # Off by default (params.py argues why): no effector is built.
    assert BasiliskLEOSim(LEOParams(), record_trace=False).gravity_gradient is None


def test_gravity_gradient_is_refused_by_the_surrogate() -> None:
    task = get_task("leo")
    with pytest.raises(ConfigError, match="gravity_gradient"):
        task.make_backend(LEOParams(gravity_gradient=True), 1, "surrogate")
    with pytest.raises(ConfigError, match="gravity_gradient"):
        LEOParams(gravity_gradient=1)  # type: ignore[arg-type]


@pytest.mark.parametrize("backend", ["basilisk", "surrogate", "numpy"])
@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"wheel_speed_rpm": (3100.0, 0.0, 0.0)}, "wheel_speed_rpm"),
        ({"wheel_speed_rpm": (0.0, 0.0, -3000.5)}, "wheel_speed_rpm"),
        ({"stored_charge_wh": 0.0}, "stored_charge_wh"),
        ({"stored_charge_wh": 25.0}, "stored_charge_wh"),
    ],
)
def test_initial_condition_beyond_a_failure_limit_is_refused(
    backend: str, change: dict, field: str
) -> None:
    """Today's alternative, failing the first sample at t = 1 s, would hand the agent an
    episode it cannot act in; both backends refuse it naming the field and the limit."""
    p = LEOParams()
    be = get_task("leo").make_backend(p, 1, backend)
    bad = dataclasses.replace(p.demonstration_ic(), **change)
    with pytest.raises(ConfigError, match=field) as err:
        be.initial_state([bad])
    assert str(err.value.value) in str(err.value)
    # At the limit itself (3000 rpm, a little charge) the IC is accepted.
    edge = dataclasses.replace(
        p.demonstration_ic(), wheel_speed_rpm=(3000.0, 0.0, 0.0), stored_charge_wh=0.01
    )
    be.initial_state([edge])

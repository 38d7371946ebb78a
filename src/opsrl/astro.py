"""Orbital-mechanics helpers shared by the tasks (numpy, vectorised over leading axes).

Units: km, s, rad. Everything broadcasts over leading dimensions, so ``a`` may be a scalar or
an ``(N,)`` array and the Cartesian state comes back shaped ``(..., 6)`` as
``[x, y, z, vx, vy, vz]``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def elements_to_rv(
    mu_km3_s2: float,
    sma_km: ArrayLike,
    ecc: ArrayLike,
    inc_rad: ArrayLike,
    raan_rad: ArrayLike,
    argp_rad: ArrayLike,
    true_anomaly_rad: ArrayLike,
    xp: Any = np,
) -> Array:
    """Classical orbital elements -> inertial Cartesian state (..., 6) in km and km/s.

    ``xp`` is the array namespace (numpy, or jax.numpy for the jitted trainer: the elements
    are then arrays of one shape, not broadcast).
    """
    els: Any = (sma_km, ecc, inc_rad, raan_rad, argp_rad, true_anomaly_rad)
    if xp is np:
        els = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in els))
    a, e, i, om, w, f = els
    p = a * (1.0 - e**2)
    r = p / (1.0 + e * xp.cos(f))
    # Perifocal position and velocity.
    r_pf = xp.stack([r * xp.cos(f), r * xp.sin(f), xp.zeros_like(r)], axis=-1)
    h = xp.sqrt(mu_km3_s2 / p)
    v_pf = xp.stack([-h * xp.sin(f), h * (e + xp.cos(f)), xp.zeros_like(r)], axis=-1)
    rot = _perifocal_to_inertial(om, i, w, xp)
    r_i = xp.einsum("...ij,...j->...i", rot, r_pf)
    v_i = xp.einsum("...ij,...j->...i", rot, v_pf)
    return xp.concatenate([r_i, v_i], axis=-1)


def _perifocal_to_inertial(raan: Array, inc: Array, argp: Array, xp: Any = np) -> Array:
    co, so = xp.cos(raan), xp.sin(raan)
    ci, si = xp.cos(inc), xp.sin(inc)
    cw, sw = xp.cos(argp), xp.sin(argp)
    return xp.stack(
        [
            xp.stack([co * cw - so * sw * ci, -co * sw - so * cw * ci, so * si], axis=-1),
            xp.stack([so * cw + co * sw * ci, -so * sw + co * cw * ci, -co * si], axis=-1),
            xp.stack([sw * si, cw * si, ci], axis=-1),
        ],
        axis=-2,
    )


def rv_to_elements(mu_km3_s2: float, rv: Array) -> tuple[Array, ...]:
    """Inertial state (..., 6) -> (a, e, i, raan, argp, true anomaly). Elliptic orbits only.

    Equatorial and circular cases use the usual conventions (raan = 0 for i = 0, argp = 0 for
    e = 0) so that ``elements_to_rv(rv_to_elements(x)) == x`` to rounding.
    """
    r_vec, v_vec = rv[..., :3], rv[..., 3:]
    r = np.linalg.norm(r_vec, axis=-1)
    v2 = np.sum(v_vec**2, axis=-1)
    h_vec = np.cross(r_vec, v_vec)
    h = np.linalg.norm(h_vec, axis=-1)
    e_vec = np.cross(v_vec, h_vec) / mu_km3_s2 - r_vec / r[..., None]
    e = np.linalg.norm(e_vec, axis=-1)
    a = 1.0 / (2.0 / r - v2 / mu_km3_s2)
    inc = np.arccos(np.clip(h_vec[..., 2] / h, -1.0, 1.0))
    n_vec = np.stack([-h_vec[..., 1], h_vec[..., 0], np.zeros_like(h)], axis=-1)
    n = np.linalg.norm(n_vec, axis=-1)
    eps = 1e-11
    equatorial = n < eps * h
    circular = e < 1e-10
    # Node direction (x axis for equatorial orbits).
    n_hat = np.where(
        equatorial[..., None], np.array([1.0, 0.0, 0.0]), n_vec / np.where(n > 0, n, 1.0)[..., None]
    )
    raan = np.where(equatorial, 0.0, np.arctan2(n_hat[..., 1], n_hat[..., 0]) % (2 * np.pi))
    # In-plane axes: p along the node, q = h x p.
    h_hat = h_vec / h[..., None]
    q_hat = np.cross(h_hat, n_hat)
    e_dir = np.where(circular[..., None], n_hat, e_vec / np.where(e > 0, e, 1.0)[..., None])
    argp = np.where(
        circular,
        0.0,
        np.arctan2(np.sum(e_dir * q_hat, -1), np.sum(e_dir * n_hat, -1)) % (2 * np.pi),
    )
    e_q = np.cross(h_hat, e_dir)
    f = np.arctan2(np.sum(r_vec * e_q, -1), np.sum(r_vec * e_dir, -1)) % (2 * np.pi)
    return a, e, inc, raan, argp, f


def kepler_propagate(mu_km3_s2: float, rv: Array, dt_s: float | Array) -> Array:
    """Analytic two-body propagation by Kepler's equation (paper Eq. 11's exact solution)."""
    a, e, i, om, w, f = rv_to_elements(mu_km3_s2, rv)
    n = np.sqrt(mu_km3_s2 / a**3)
    ecc_anom = 2.0 * np.arctan2(np.sqrt(1 - e) * np.sin(f / 2), np.sqrt(1 + e) * np.cos(f / 2))
    mean = ecc_anom - e * np.sin(ecc_anom) + n * dt_s
    big_e = np.array(mean, dtype=float, copy=True)
    for _ in range(50):  # Newton on Kepler's equation; converges quadratically for e < 1
        step = (big_e - e * np.sin(big_e) - mean) / (1 - e * np.cos(big_e))
        big_e = big_e - step
        if np.all(np.abs(step) < 1e-15):
            break
    f_new = 2.0 * np.arctan2(np.sqrt(1 + e) * np.sin(big_e / 2), np.sqrt(1 - e) * np.cos(big_e / 2))
    return elements_to_rv(mu_km3_s2, a, e, i, om, w, f_new)


def mean_motion_rad_s(mu_km3_s2: float, sma_km: float) -> float:
    """Mean motion n = sqrt(mu / a^3) in rad/s."""
    return float(np.sqrt(mu_km3_s2 / sma_km**3))

"""Independent forms of the surrogate's fast helpers, kept as test oracles only.

The surrogate computes with tuples of (N,) arrays (:mod:`opsrl.tasks.leo.surrogate`'s
``_qdcm``, ``_sun_error_soa``...); these are the textbook stacked-array forms they are checked
against (Schaub & Junkins: the DCM of Euler parameters; ``locationPointing``'s error as the
minimal rotation of the panel normal onto the Sun direction; the Sun's position as the
Basilisk backend computed it before the one ephemeris).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from opsrl.tasks.leo.surrogate import _cross, _unit


def quat_to_dcm(xp: Any, b: Any) -> Any:
    """DCM [BN] (..., 3, 3) of Euler parameters b = (b0, b1, b2, b3) (..., 4), scalar first."""
    b0, b1, b2, b3 = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return xp.stack(
        [
            xp.stack(
                [
                    b0 * b0 + b1 * b1 - b2 * b2 - b3 * b3,
                    2 * (b1 * b2 + b0 * b3),
                    2 * (b1 * b3 - b0 * b2),
                ],
                axis=-1,
            ),
            xp.stack(
                [
                    2 * (b1 * b2 - b0 * b3),
                    b0 * b0 - b1 * b1 + b2 * b2 - b3 * b3,
                    2 * (b2 * b3 + b0 * b1),
                ],
                axis=-1,
            ),
            xp.stack(
                [
                    2 * (b1 * b3 + b0 * b2),
                    2 * (b2 * b3 - b0 * b1),
                    b0 * b0 - b1 * b1 - b2 * b2 + b3 * b3,
                ],
                axis=-1,
            ),
        ],
        axis=-2,
    )


def sun_error(xp: Any, p_b: Any, s_b: Any) -> Any:
    """``locationPointing`` error MRP (N, 3): minimal rotation turning p_b onto s_b."""
    k_ax = _cross(xp, xp.broadcast_to(p_b, s_b.shape), s_b)
    k_norm = xp.sqrt(xp.sum(k_ax * k_ax, axis=-1))
    ang = xp.arctan2(k_norm, xp.sum(p_b * s_b, axis=-1))
    perp = _unit(xp, _cross(xp, xp.broadcast_to(p_b, s_b.shape), xp.asarray([0.3, 0.5, 0.81])))
    k_hat = xp.where(
        (k_norm > 1e-12)[:, None], k_ax / xp.where(k_norm > 0, k_norm, 1.0)[:, None], perp
    )
    return -xp.tan(ang / 4.0)[:, None] * k_hat


def sun_position_m_math(jd: float) -> np.ndarray:
    """The Basilisk backend's former scalar copy of the Astronomical Almanac formula (math
    module, Python's ``%``), the oracle of :func:`opsrl.tasks.leo.ephemeris.sun_position_m`."""
    n = jd - 2451545.0
    mean_lon = math.radians((280.460 + 0.9856474 * n) % 360.0)
    g = math.radians((357.528 + 0.9856003 * n) % 360.0)
    lam = mean_lon + math.radians(1.915) * math.sin(g) + math.radians(0.020) * math.sin(2 * g)
    eps = math.radians(23.439 - 4e-7 * n)
    r_au = 1.00014 - 0.01671 * math.cos(g) - 0.00014 * math.cos(2 * g)
    return (
        r_au
        * 1.495978707e11
        * np.array([math.cos(lam), math.cos(eps) * math.sin(lam), math.sin(eps) * math.sin(lam)])
    )

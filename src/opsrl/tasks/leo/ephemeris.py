"""The one solar ephemeris of the LEO task: Julian date and the geocentric Sun position.

Used by the Basilisk backend (written into its standalone Sun messages at the start of every
decision), the surrogate's numpy/JAX program and, compiled with the same coefficients
(:data:`SUN_COEFFS`), the numba kernel. Low-precision formula of the Astronomical Almanac
(section C: about 0.01 deg in longitude and 1e-5 AU in distance for 1950-2050), mean equator
and equinox of date (~ the J2000 frame at this accuracy). Nothing is downloaded.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime
from typing import Any

import numpy as np

AU_M = 1.495978707e11  # astronomical unit [m] (IAU 2012)
J2000_JD = 2451545.0  # Julian date of J2000.0
# (degrees, degrees per day) and (AU): mean longitude L = L0 + L1 n, mean anomaly g = G0 + G1 n,
# ecliptic longitude lambda = L + LAM1 sin g + LAM2 sin 2g, obliquity eps = EPS0 + EPS1 n,
# distance r = R0 + R1 cos g + R2 cos 2g, with n the days since J2000.0.
L0_DEG, L1_DEG = 280.460, 0.9856474
G0_DEG, G1_DEG = 357.528, 0.9856003
LAM1_DEG, LAM2_DEG = 1.915, 0.020
EPS0_DEG, EPS1_DEG = 23.439, -4e-7
R0_AU, R1_AU, R2_AU = 1.00014, -0.01671, -0.00014
SUN_COEFFS = (L0_DEG, L1_DEG, G0_DEG, G1_DEG, LAM1_DEG, LAM2_DEG, EPS0_DEG, EPS1_DEG,
              R0_AU, R1_AU, R2_AU)  # fmt: skip


def julian_date(utc: datetime) -> float:
    """Julian date of a UTC instant (UTC used as TT: the 69 s difference is negligible here)."""
    return 2440587.5 + utc.replace(tzinfo=UTC).timestamp() / 86400.0


def sun_position_m(jd: Any, xp: Any = np) -> Any:
    """Geocentric Sun position (..., 3) [m] at Julian dates ``jd`` (...,) (array namespace xp).

    A float ``jd`` gives a (3,) numpy array. The angles are reduced to [0, 360) deg before
    conversion (``remainder``, floor semantics, as Python's ``%``).
    """
    n = xp.asarray(jd, dtype=float) - J2000_JD
    mean_lon = xp.deg2rad(xp.remainder(L0_DEG + L1_DEG * n, 360.0))
    g = xp.deg2rad(xp.remainder(G0_DEG + G1_DEG * n, 360.0))
    lam = mean_lon + math.radians(LAM1_DEG) * xp.sin(g) + math.radians(LAM2_DEG) * xp.sin(2 * g)
    eps = xp.deg2rad(EPS0_DEG + EPS1_DEG * n)
    r_au = R0_AU + R1_AU * xp.cos(g) + R2_AU * xp.cos(2 * g)
    return (r_au * AU_M)[..., None] * xp.stack(
        [xp.cos(lam), xp.cos(eps) * xp.sin(lam), xp.sin(eps) * xp.sin(lam)], axis=-1
    )

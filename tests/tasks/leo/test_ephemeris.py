"""The one solar ephemeris (opsrl.tasks.leo.ephemeris) against the copy it replaced, and its
known values."""

from __future__ import annotations

from datetime import datetime

import numpy as np

from opsrl.tasks.leo.ephemeris import AU_M, J2000_JD, julian_date, sun_position_m
from tests.tasks.leo import oracles


def test_julian_date_of_j2000_and_of_the_unix_epoch() -> None:
    assert julian_date(datetime(2000, 1, 1, 12)) == J2000_JD
    assert julian_date(datetime(1970, 1, 1)) == 2440587.5


def test_equals_the_basilisk_backends_former_scalar_copy() -> None:
    # The Basilisk backend used math.sin/cos and Python's %; the shared function is numpy's
    # (the surrogate's, unchanged). Same formula: equal to a few ulp of 1 AU (1e-15 relative),
    # far below the formula's own 0.01 deg (1.7e-4 relative); measured here: bitwise equal.
    rng = np.random.default_rng(0)
    jds = np.concatenate([[J2000_JD, J2000_JD - 0.3], rng.uniform(2.44e6, 2.47e6, 200)])
    batch = sun_position_m(jds)
    assert batch.shape == (len(jds), 3)
    for jd, row in zip(jds, batch, strict=True):
        want = oracles.sun_position_m_math(float(jd))
        np.testing.assert_allclose(sun_position_m(float(jd)), want, rtol=0, atol=4e-15 * AU_M)
        np.testing.assert_allclose(row, want, rtol=0, atol=4e-15 * AU_M)


def test_equinox_and_perihelion() -> None:
    # March equinox 2021-03-20 09:37 UTC: the Sun crosses the equator (0.01 deg of the formula
    # is 2.6e7 m of 1 AU) at ~0.996 AU; perihelion 2021-01-02 14:00 UTC at
    # 0.983257 AU (the formula's distance: within 5e-5 AU).
    eq = sun_position_m(julian_date(datetime(2021, 3, 20, 9, 37)))
    assert abs(eq[2]) / np.linalg.norm(eq) < 2e-4
    assert eq[0] > 0.99 * np.linalg.norm(eq)
    peri = np.linalg.norm(sun_position_m(julian_date(datetime(2021, 1, 2, 14))))
    assert abs(peri / AU_M - 0.983257) < 5e-5

"""The random-IC bounds are StationkeepParams fields, one source for both samplers (issue 19).

``StationkeepParams.sample`` (numpy, the Gymnasium path) and the jitted trainer's sampler
(tasks/stationkeep/functional.py) read the same ``ic_*`` fields: narrowing them narrows both.
"""

from __future__ import annotations

import numpy as np
import pytest

from opsrl.astro import rv_to_elements
from opsrl.tasks.base import ConfigError, get_task
from opsrl.tasks.stationkeep.params import StationkeepParams

NARROW = {
    "ic_sma_min_km": 7080.0,
    "ic_sma_max_km": 7090.0,
    "ic_ecc_max": 0.005,
    "ic_inc_max_deg": 10.0,
    "ic_ref_sma_offset_max_km": 1.0,
}


def _sma_ecc_inc(x: np.ndarray, mu: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a, e, inc, *_ = rv_to_elements(mu, x)
    return np.asarray(a), np.asarray(e), np.degrees(inc)


def _check(x: np.ndarray, xr: np.ndarray, p: StationkeepParams) -> None:
    a, e, inc = _sma_ecc_inc(x, p.mu_km3_s2)
    assert a.min() >= p.ic_sma_min_km - 1e-6 and a.max() <= p.ic_sma_max_km + 1e-6
    assert e.max() <= p.ic_ecc_max + 1e-9 and inc.max() <= p.ic_inc_max_deg + 1e-9
    ar, _, _ = _sma_ecc_inc(xr, p.mu_km3_s2)
    assert np.abs(ar - a).max() <= p.ic_ref_sma_offset_max_km + 1e-6
    assert a.max() - a.min() > 0.5 * (p.ic_sma_max_km - p.ic_sma_min_km)  # spans the range


def test_numpy_and_jax_samplers_follow_the_same_fields():
    p = StationkeepParams(**NARROW)
    lo, hi = p.ic_bounds()
    assert lo[0] == 7080.0 and hi[:3] == (7090.0, 0.005, np.radians(10.0))
    rng = np.random.default_rng(0)
    ics = [p.sample(rng) for _ in range(200)]
    _check(np.stack([ic.x_true for ic in ics]), np.stack([ic.x_ref for ic in ics]), p)
    import jax

    env = get_task("stationkeep").functional_env(p, "ldr")
    s, _ = env.sample(jax.random.PRNGKey(0), 200)
    _check(np.asarray(s.x_true), np.asarray(s.x_ref), p)


def test_defaults_are_the_published_sampling_rule():
    p = StationkeepParams()
    lo, hi = p.ic_bounds()
    assert lo == (7050.0, 0.0, 0.0, 0.0, 0.0, 0.0, -10.0, -0.01)
    assert hi == (7150.0, 0.02, np.radians(60.0), *(3 * (2 * np.pi,)), 10.0, 0.01)


@pytest.mark.parametrize(
    "change,field",
    [
        ({"ic_sma_max_km": 7000.0}, "ic_sma_max_km"),
        ({"ic_ecc_max": 1.0}, "ic_ecc_max"),
        ({"ic_inc_max_deg": -1.0}, "ic_inc_max_deg"),
        ({"ic_ref_sma_offset_max_km": float("nan")}, "ic_ref_sma_offset_max_km"),
    ],
)
def test_bad_bounds_name_the_field(change, field):
    with pytest.raises(ConfigError, match=field):
        StationkeepParams(**change)

"""Declared observation models (opsrl.tasks.observation) against the hand-written oracle.

Every model of both built-in tasks must give bit-identical float32 observations to the
functions it replaced (tests/envs/observation_oracle.py) on random states, under numpy and
under jax.numpy inside ``jax.jit``, and its inverse must give back what the old ``obs_summary``
gave (bit for bit) and, within float32 rounding, the backend's own summary.
"""

from __future__ import annotations

import numpy as np
import pytest

from opsrl.envs.core import BatchCore
from opsrl.tasks.base import get_task
from opsrl.tasks.leo.params import LEOParams
from opsrl.tasks.leo.task import LEOSummary
from opsrl.tasks.leo.task import observe as leo_observe
from opsrl.tasks.observation import Feature, ObservationModels, Quantity, Readout
from opsrl.tasks.stationkeep.dynamics import StationkeepState
from opsrl.tasks.stationkeep.dynamics import observe as sk_observe
from opsrl.tasks.stationkeep.params import StationkeepParams
from opsrl.xp import jax_numpy
from tests.envs import observation_oracle as oracle

N = 512


def _sk_states(seed: int) -> StationkeepState:
    """Random states: rollout states of random modes plus raw random arrays (wide ranges)."""
    rng = np.random.default_rng(seed)
    core = BatchCore("stationkeep", 64, backend="numpy")
    core.seed(list(range(seed, seed + 64)))
    core.reset()
    rows = [StationkeepState(*core.state[:4])]  # the dynamics' part (not the backend's clock)
    for _ in range(6):
        core.step(rng.integers(3, size=64))
        rows.append(StationkeepState(*core.state[:4]))
    x = rng.normal(0.0, 7000.0, (N, 6)) * np.array([1, 1, 1, 1e-3, 1e-3, 1e-3])
    raw = StationkeepState(
        x,
        x + rng.normal(0.0, 30.0, (N, 6)),
        x + rng.normal(0, 50.0, (N, 6)),
        rng.uniform(1e-6, 400.0, (N, 6)),
    )
    rows.append(raw)
    return StationkeepState(*(np.concatenate(parts) for parts in zip(*rows, strict=True)))


def _leo_summaries(seed: int) -> LEOSummary:
    rng = np.random.default_rng(seed)
    return LEOSummary(
        rng.uniform(-1, 1, (N, 3)),
        rng.uniform(-1, 1, (N, 3)),
        rng.normal(0.0, 0.05, (N, 3)),
        rng.uniform(-4000, 4000, (N, 3)),
        rng.uniform(-1.0, 25.0, N),
        (rng.uniform(size=N) < 0.4).astype(float),
    )


SK_MODELS = ("full", "error_vector", "ldr")
LEO_MODELS = ("full", "ldr")
SK_PARAMS = (StationkeepParams(), StationkeepParams(obs_length_km=3.7, ref_sma_km=7200.0))
LEO_PARAMS = (LEOParams(), LEOParams(battery_capacity_wh=31.0))


@pytest.mark.parametrize("params", SK_PARAMS)
@pytest.mark.parametrize("model", SK_MODELS)
def test_stationkeep_observations_bit_identical(model, params):
    s = _sk_states(3)
    new = np.asarray(sk_observe(s, model, params, np), dtype=np.float32)
    old = np.asarray(oracle.stationkeep_observe(s, model, params, np), dtype=np.float32)
    assert new.shape == (len(s.x_est), get_task("stationkeep").obs_dims[model])
    np.testing.assert_array_equal(new, old)
    # float64 too, before the cast: the same operations in the same order
    np.testing.assert_array_equal(
        sk_observe(s, model, params, np), oracle.stationkeep_observe(s, model, params, np)
    )


@pytest.mark.parametrize("params", LEO_PARAMS)
@pytest.mark.parametrize("model", LEO_MODELS)
def test_leo_observations_bit_identical(model, params):
    s = _leo_summaries(4)
    new = leo_observe(s, model, params, np)
    np.testing.assert_array_equal(new, oracle.leo_observe(s, model, params, np))
    assert new.shape == (N, get_task("leo").obs_dims[model])


def test_stationkeep_observations_bit_identical_under_jax_jit():
    jnp = jax_numpy()
    if jnp is None:
        pytest.skip("jax not installed")
    import jax

    s = _sk_states(5)
    p = StationkeepParams()
    for model in SK_MODELS:

        def new_f(st, model=model):
            return sk_observe(st, model, p, jnp).astype(jnp.float32)

        def old_f(st, model=model):
            return oracle.stationkeep_observe(st, model, p, jnp).astype(jnp.float32)

        a = np.asarray(jax.jit(new_f)(s))
        b = np.asarray(jax.jit(old_f)(s))
        np.testing.assert_array_equal(a, b)
        # and jit agrees with numpy on these states (the float32 observation)
        np.testing.assert_allclose(
            a, np.asarray(sk_observe(s, model, p, np), dtype=np.float32), rtol=2e-7, atol=0
        )


@pytest.mark.parametrize("model", SK_MODELS)
def test_stationkeep_inverse_every_model(model):
    task, p, s = get_task("stationkeep"), StationkeepParams(), _sk_states(6)
    obs = np.asarray(sk_observe(s, model, p, np), dtype=np.float32)
    got = task.obs_summary(obs, model, p)
    want = oracle.stationkeep_obs_summary(obs, model, p)
    assert set(got) == set(want)
    for k in want:
        np.testing.assert_array_equal(got[k], want[k])
    # and the backend's summary (hand-computed norms of the float64 state), to float32
    ec = np.linalg.norm(s.x_est[:, :3] - s.x_ref[:, :3], axis=1)
    sig = np.sqrt(np.sum(s.p_diag[:, :3], axis=1))
    rtol = 1e-4 if model == "full" else 1e-6  # full: a difference of two ~1 numbers
    atol = 1e-3 if model == "full" else 0.0
    np.testing.assert_allclose(got["control_error_km"], ec, rtol=rtol, atol=atol)
    np.testing.assert_allclose(got["sigma_pos_km"], sig, rtol=1e-6)


@pytest.mark.parametrize("model", LEO_MODELS)
def test_leo_inverse_every_model(model):
    task, p, s = get_task("leo"), LEOParams(), _leo_summaries(7)
    obs = np.asarray(leo_observe(s, model, p, np), dtype=np.float32)
    got = task.obs_summary(obs, model, p)
    want = oracle.leo_obs_summary(obs, model, p)
    assert set(got) == set(want)
    for k in want:
        np.testing.assert_array_equal(got[k], want[k])
    np.testing.assert_allclose(
        got["omega_BN_norm_rad_s"], np.linalg.norm(s.omega_BN_rad_s, axis=1), rtol=1e-6
    )
    np.testing.assert_allclose(
        got["wheel_speed_max_rpm"], np.max(np.abs(s.wheel_speed_rpm), axis=1), rtol=1e-6
    )
    np.testing.assert_allclose(got["stored_charge_wh"], s.stored_charge_wh, rtol=1e-6, atol=1e-6)


def test_declared_model_hand_computed():
    """A two-quantity model, by hand: slice, scale, reduce; a derived difference; inverse."""
    models = ObservationModels(
        quantities=(
            Quantity("a", 3),
            Quantity("b", 3),
            Quantity("d", 3, terms=(("a", 1.0), ("b", -1.0))),
            Quantity("c", 1),
        ),
        models={
            "m": (
                Feature("d", "norm", 2.0, (0, 2)),
                Feature("a", "max_abs", "k"),
                Feature("c", scale=("k", 2.0)),
                Feature("a", components=(1, 3)),
            ),
        },
        readouts=(Readout("dn", "d", "norm", (0, 2)), Readout("c", "c")),
    )
    assert models.dims == {"m": 5}

    class P:
        k = 4.0

    a = np.array([[3.0, -8.0, 1.0]])
    b = np.array([[0.0, -4.0, 0.0]])
    obs = models.observe({"a": a, "b": b, "c": np.array([16.0])}, "m", P())
    # |(3, -4)| / 2 = 2.5; max|a| / 4 = 2; 16 / (4 * 2) = 2; a[1:3] = (-8, 1)
    np.testing.assert_array_equal(obs, [[2.5, 2.0, 2.0, -8.0, 1.0]])
    back = models.invert(obs, "m", P())
    np.testing.assert_array_equal(back["dn"], [5.0])
    np.testing.assert_array_equal(back["c"], [16.0])


@pytest.mark.parametrize(
    "features,readouts,match",
    [
        ((Feature("nope"),), (), "unknown quantity 'nope'"),
        ((Feature("a", components=(2, 5)),), (), "outside 'a'"),
        ((Feature("a", "mean"),), (), "reduce='mean'"),
        ((Feature("a", "norm"),), (Readout("a0", "a", "none", (0, 1)),), "component 0 of 'a'"),
        (
            (
                Feature("a", scale=1.0, components=(0, 1)),
                Feature("a", scale=2.0, components=(1, 3)),
            ),
            (Readout("an", "a", "norm"),),
            "different scales",
        ),
    ],
)
def test_bad_declarations_are_refused(features, readouts, match):
    with pytest.raises(ValueError, match=match):
        ObservationModels((Quantity("a", 3),), {"m": features}, readouts)

"""The compiled surrogate kernel (numba) against the reference numpy program, to rounding."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from opsrl.tasks.leo import surrogate as sur
from opsrl.tasks.leo.params import LEOParams

sk = pytest.importorskip("opsrl.tasks.leo.surrogate_kernel")
CONSTS = sur.SurrogateConstants.load()


# The eclipse entry/exit fraction of a sample interval divides the shadow distance (~7e6 m,
# rounded differently by the two programs) by its change over the interval (~30 km): a few
# mm of rounding become ~1e-7 of an interval's sunlight, and that much of the power and charge.
# Wheel speeds are (H - I omega) / J_s - omega with J_s ~ 0.08 kg m^2: rounding of H and of the
# attitude reached after slews grows to ~1e-8 of a speed over tens of decisions.
# (rtol, atol) where the default (1e-8, atol argument) is too strict.
LOOSE = {"power_generated_w": (1e-6, 1e-9), "sunlit_fraction": (1e-6, 1e-9),
         "stored_charge_wh": (1e-6, 1e-9), "min_stored_charge_wh": (1e-6, 1e-9),
         "wheel_speed_rpm": (1e-6, 1e-4), "max_wheel_speed_rpm": (1e-6, 1e-4)}  # fmt: skip


def _compare(params, ics, modes_seq, atol=1e-9) -> list[np.ndarray]:
    """Step both implementations in lock-step; assert every output agrees; return failures."""
    s_ref = s_k = sur.initial_state(ics, params, CONSTS)
    failures = []
    for modes in modes_seq:
        s_ref, r_ref, f_ref, i_ref = sur.step(s_ref, modes, params, CONSTS, np)
        s_k, r_k, f_k, i_k = sk.step(s_k, modes, params, CONSTS)
        for name, a, b in zip(sur.SurrogateState._fields, s_ref, s_k, strict=True):
            rtol, at = LOOSE.get(name, (1e-8, atol))
            np.testing.assert_allclose(b, a, rtol=rtol, atol=max(at, atol), err_msg=name)
        np.testing.assert_allclose(r_k, r_ref, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(f_k, f_ref)
        assert set(i_k) == set(i_ref)
        for key in i_ref:
            rtol, at = LOOSE.get(key, (1e-8, atol))
            np.testing.assert_allclose(i_k[key], i_ref[key], rtol=rtol, atol=max(at, atol),
                                       err_msg=key)  # fmt: skip
        failures.append(f_ref)
    return failures


@pytest.mark.slow  # ~70 s (a whole episode of 24 through the numpy reference); the default run
# keeps test_surrogate_golden.py's kernel-and-reference recordings and the stage tests
def test_kernel_equals_reference_over_an_episode() -> None:
    p = LEOParams()
    rng = np.random.default_rng(3)
    ics = [p.demonstration_ic()] + [p.sample(rng) for _ in range(23)]
    modes = [rng.integers(0, 3, len(ics)) for _ in range(p.n_decisions)]
    _compare(p, ics, modes, atol=1e-7)


@pytest.mark.parametrize(
    "change",
    [
        {"mass_kg": 400.0, "load_w": 7.0},
        pytest.param({"mass_kg": 200.0, "load_w": 3.0, "earth_j2": 0.0}, marks=pytest.mark.slow),
        pytest.param({"decision_dt_s": 120.0, "n_decisions": 30}, marks=pytest.mark.slow),
    ],
)
def test_kernel_follows_parameter_changes(change) -> None:
    p = dataclasses.replace(LEOParams(), **change)
    rng = np.random.default_rng(4)
    ics = [p.sample(rng) for _ in range(9)]
    _compare(p, ics, [rng.integers(0, 3, len(ics)) for _ in range(40)])


def test_kernel_across_chunk_boundaries_and_single_spacecraft() -> None:
    p = LEOParams()
    rng = np.random.default_rng(5)
    ics = [p.sample(rng) for _ in range(sk.CHUNK + 3)]
    _compare(p, ics, [rng.integers(0, 3, len(ics)) for _ in range(3)])
    _compare(p, ics[:1], [np.array([m]) for m in (0, 1, 2, 2, 0)])


def test_kernel_reproduces_both_failure_modes() -> None:
    p = LEOParams()
    demo = p.demonstration_ic()
    ics = [
        dataclasses.replace(demo, stored_charge_wh=0.2),  # science drains it: battery_empty
        dataclasses.replace(demo, wheel_speed_rpm=(2990.0, -2990.0, 2990.0)),  # overspeed
        demo,
    ]
    failures = _compare(p, ics, [np.array([0, 0, 1])] * 4)
    seen = np.max(np.stack(failures), axis=0)
    assert seen.tolist() == [1, 2, 0]


def test_kernel_rejects_unsupported_parameters_and_auto_falls_back() -> None:
    from opsrl.tasks.leo.task import SurrogateBackend

    long = dataclasses.replace(LEOParams(), decision_dt_s=7200.0, n_decisions=10)
    with pytest.raises(ValueError, match="decision_dt_s=7200"):
        sk.check_supported(long)
    with pytest.raises(ValueError, match="decision_dt_s=7200"):
        SurrogateBackend(long, 1, array="numba")
    assert SurrogateBackend(long, 1).array in ("jax", "numpy")
    assert SurrogateBackend(LEOParams(), 1).array == "numba"


def test_compaction_moves_active_columns_first_and_restores_the_order() -> None:
    """The slew's compaction (sk._compact, sk._restore) on a work array whose moved rows hold
    their column's index: the active columns come first, each column's moved rows travel
    together, and the restore puts every column back; unmoved rows are never touched."""
    w = np.zeros(sk.N_ROWS * sk.C)
    rows = w.reshape(sk.N_ROWS, sk.C)
    m = 10
    rows[:, :m] = np.arange(m) + 100.0 * np.arange(sk.N_ROWS)[:, None]
    active = np.array([0, 1, 1, 0, 0, 1, 0, 1, 1, 0], dtype=float)
    rows[sk.R_ACT, :m] = active
    before = rows.copy()
    perm = np.arange(sk.C)
    n_act = sk._compact(w, perm, m)
    assert n_act == 5
    assert set(perm[:n_act]) == {1, 2, 5, 7, 8}  # the active columns, in front
    moved = sk.MOVED_ROWS[sk.MOVED_ROWS != sk.R_ACT]
    np.testing.assert_array_equal(rows[moved, :m], before[moved][:, perm[:m]])
    np.testing.assert_array_equal(rows[sk.R_ACT, :n_act], 1.0)
    unmoved = np.setdiff1d(np.arange(sk.N_ROWS), sk.MOVED_ROWS)
    np.testing.assert_array_equal(rows[unmoved], before[unmoved])
    rows[sk.R_ACT, :n_act] = [1, 0, 0, 1, 0]  # two still active: a second compaction
    assert sk._compact(w, perm, n_act) == 2
    sk._restore(w, perm, m)
    np.testing.assert_array_equal(perm[:m], np.arange(m))
    np.testing.assert_array_equal(rows[moved], before[moved])


def test_kernel_equals_reference_with_runs_of_one_mode() -> None:
    """Policy-like modes (held, switching with probability 1/5): most spacecraft start a
    decision settled, a few slew long, in one chunk and a partial one (the compaction's case)."""
    p = LEOParams()
    rng = np.random.default_rng(6)
    ics = [p.sample(rng) for _ in range(sk.CHUNK + 5)]
    cur, seq = rng.integers(0, 3, len(ics)), []
    for _ in range(8):
        cur = np.where(rng.random(len(ics)) < 0.2, rng.integers(0, 3, len(ics)), cur)
        seq.append(cur)
    _compare(p, ics, seq, atol=1e-8)


def _exact(name: str, x: np.ndarray) -> np.ndarray:
    """numpy function ``name`` ("exp", "arctan") at x to ~1e-19 relative: numpy's long double
    (x87 extended) where it has 64 mantissa bits, else mpmath (long double = float64)."""
    if np.finfo(np.longdouble).nmant >= 63:
        return getattr(np, name)(x.astype(np.longdouble))
    mpmath = pytest.importorskip("mpmath")
    mpmath.mp.prec = 113
    f = getattr(mpmath, {"exp": "exp", "arctan": "atan"}[name])
    return np.array([float(f(mpmath.mpf(float(v)))) for v in x])


def test_polynomial_exp_and_atan_match_the_exact_functions() -> None:
    """exp_neg and atan_pos (the settled tail's vectorisable exp and atan) against the exact
    functions, over the ranges the tail uses: decay * tau in [0, 80] (clamped beyond) and
    |sigma| from 0 to beyond 1.

    The reference is the exact value, not numpy's float64 exp: that differs by CPU (on AVX-512
    numpy's own SIMD exp gives exp(-80) one ulp below glibc's, which is correctly rounded), so
    "equals libm's exp(-80)" held on one CPU and failed on another (issue 20). The kernel's
    polynomials are the same bits on every target (test_surrogate_kernel_bits.py). Measured
    (2026-12-21): exp_neg within 1.13 ulp, 1.72e-16 relative; atan_pos within 5.9 ulp (four
    argument halvings, each a division and a sqrt), 8.9e-16 relative."""
    import numba

    @numba.njit
    def both(x, a):
        e, t = np.empty_like(x), np.empty_like(a)
        for i in range(x.shape[0]):
            e[i] = sk.exp_neg(x[i])
        for i in range(a.shape[0]):
            t[i] = sk.atan_pos(a[i])
        return e, t

    x = -np.concatenate([np.linspace(0.0, 80.0, 100_001), [1e-300, 5e-324, 100.0, 745.0]])
    a = np.concatenate([np.linspace(0.0, 1.0, 100_001), np.logspace(-300, 3, 1000)])
    e, t = both(x, a)
    inside = x >= -80.0
    exp_exact = _exact("exp", x[inside])
    atan_exact = _exact("arctan", a)
    rel_e = np.abs((e[inside] - exp_exact) / exp_exact).astype(float)
    rel_t = np.abs((t[1:] - atan_exact[1:]) / atan_exact[1:]).astype(float)
    assert rel_e.max() <= 2.5e-16 and rel_t.max() <= 1.0e-15
    clamp = both(np.array([-80.0]), np.zeros(1))[0][0]
    assert np.all(e[~inside] == clamp)  # clamped at -80: exp_neg(-80) = 1.8e-35, far below use
    exact_80 = _exact("exp", np.array([-80.0]))[0]
    assert abs((clamp - exact_80) / exact_80) <= 2.5e-16
    assert e[0] == 1.0 and t[0] == 0.0


def test_vectorising_compile_restores_numba_settings() -> None:
    """The opt=max switch is scoped: numba's codegen settings come back after the context,
    also when the compilation inside raises."""
    from numba.core.registry import cpu_target

    cg = cpu_target.target_context.codegen()
    before = (cg._loopvect, cg._opt_level)
    with sk._vectorising_compile():
        assert (cg._loopvect, cg._opt_level) == (True, 3)
    assert (cg._loopvect, cg._opt_level) == before
    with pytest.raises(RuntimeError), sk._vectorising_compile():
        raise RuntimeError("compile failed")
    assert (cg._loopvect, cg._opt_level) == before


def test_work_array_is_cache_line_aligned() -> None:
    for _ in range(20):
        w = sk._work()
        assert w.ctypes.data % 64 == 0 and w.shape == (sk.N_ROWS * sk.C,)

"""Stationkeeping as pure JAX functions: the jitted trainer's environment (``--trainer jax``).

The task's :attr:`~opsrl.tasks.base.Task.functional` factory. The dynamics are
:mod:`.dynamics` run with ``xp = jax.numpy`` in float64 (the fused per-component RHS), so they
equal the numpy backend to rounding for the same initial conditions, modes and noise (tested);
the fix clock and the summary are :mod:`.task`'s own (:func:`~.task.advance_clock`,
:func:`~.task.state_summary`), so the ``od_clock`` abstraction's labels (robust shield files)
are computed too.

Initial conditions are :meth:`StationkeepParams.sample` re-expressed with ``jax.random`` (same
distributions, the same bounds: :meth:`StationkeepParams.ic_bounds`; estimate error
N(0, P0)); orbit-determination noise is drawn for every spacecraft each step (only OD uses
it). The streams are ``jax.random``'s, not numpy's: a jax-trained run sees different
(identically distributed) episodes than an SB3 run of the same seed.
"""

from __future__ import annotations

from typing import Any

from opsrl.astro import elements_to_rv as _elements_to_rv
from opsrl.errors import ConfigError
from opsrl.tasks.base import FunctionalEnv
from opsrl.tasks.stationkeep import dynamics
from opsrl.tasks.stationkeep.params import StationkeepParams
from opsrl.tasks.stationkeep.task import BatchState, advance_clock, start_clock, state_summary
from opsrl.xp import jax_numpy


def _jnp() -> Any:
    jnp = jax_numpy()
    if jnp is None:  # pragma: no cover - jax is a pinned dependency
        raise ConfigError("trainer", "jax", "needs jax installed")
    return jnp


def elements_to_rv(mu: float, a: Any, e: Any, i: Any, om: Any, w: Any, f: Any) -> Any:
    """:func:`opsrl.astro.elements_to_rv` in jax.numpy: elements (km, rad) -> (N, 6) km, km/s."""
    return _elements_to_rv(mu, a, e, i, om, w, f, xp=_jnp())


def make_functional(
    params: StationkeepParams, obs_model: str, backend: str | None, seed: int, ic_pool: int
) -> FunctionalEnv:
    """The task's episode functions (see the module docstring); ``seed``, ``ic_pool`` unused.

    ConfigError (field ``backend``) for a backend other than the jax one (``default``,
    ``jax``, ``numpy`` all name the same dynamics).
    """
    if backend not in (None, "default", "jax", "numpy"):
        raise ConfigError("backend", backend, "stationkeep under --trainer jax runs jax")
    import jax

    jnp = _jnp()
    consts = dynamics.make_consts(params)
    p0_std = jnp.sqrt(jnp.asarray(params.p0_diag))
    p0 = jnp.asarray(params.p0_diag)
    demo = params.demonstration_ic()
    mu = params.mu_km3_s2
    lo_b, hi_b = params.ic_bounds()

    def observe(s: Any) -> Any:
        return dynamics.observe(s, obs_model, params, jnp).astype(jnp.float32)

    def sample(key: Any, n: int) -> tuple[Any, Any]:
        if params.ic == "demo":
            x, xr, xe = (
                jnp.broadcast_to(jnp.asarray(v), (n, 6))
                for v in (demo.x_true, demo.x_ref, demo.x_est)
            )
        else:  # StationkeepParams.sample, drawn with jax.random
            ku, kz = jax.random.split(key)
            lo, hi = jnp.array(lo_b), jnp.array(hi_b)
            u = lo + (hi - lo) * jax.random.uniform(ku, (n, 8), dtype=jnp.float64)
            a, e, inc, raan, argp, f, da, df = (u[:, k] for k in range(8))
            x = elements_to_rv(mu, a, e, inc, raan, argp, f)
            xr = elements_to_rv(mu, a + da, e, inc, raan, argp, f + df)
            xe = x + jax.random.normal(kz, (n, 6), dtype=jnp.float64) * p0_std
        s = start_clock(x, xr, xe, jnp.broadcast_to(p0, (n, 6)), jnp)
        return s, observe(s)

    def noise(key: Any, n: int) -> Any:
        return jax.random.normal(key, (n, 6), dtype=jnp.float64)

    def step(s: Any, modes: Any, nz: Any) -> tuple[Any, Any, Any, Any]:
        dyn = dynamics.StationkeepState(*s[:4])
        new, reward, failure, info = dynamics.step(dyn, modes, nz, consts, jnp, fused=True)
        nxt = BatchState(*new, *advance_clock(s.od_age, s.fix_sigma, modes, info, jnp))
        return nxt, observe(nxt), reward, failure

    def summary(s: Any) -> dict[str, Any]:
        return state_summary(s, jnp)

    dim = dynamics.OBSERVATIONS.dims[obs_model]
    return FunctionalEnv(dim, params.n_decisions, sample, noise, step, summary)

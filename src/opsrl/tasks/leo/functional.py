"""The LEO surrogate as pure JAX functions: the jitted trainer's environment (``--trainer jax``).

The task's :attr:`~opsrl.tasks.base.Task.functional` factory. Initial conditions are drawn
uniformly from a pool of ``ic_pool`` states sampled once with :meth:`LEOParams.sample` and
:func:`.surrogate.initial_state` (numpy, seeded by the run's first seed; all seeds of a run
share it), an empirical approximation of the IC distribution. The step is either the jitted
JAX surrogate (backend ``jax``) or the numba kernel called from the jitted program (backend
``numba`` / ``surrogate`` / None, one call per batched step for all environments and all
seeds): on XLA:CPU as a foreign function (:mod:`.ffi`, no Python or GIL in the call),
elsewhere (or with :data:`LEO_KERNEL_CALL` = ``"callback"``) through ``jax.pure_callback``,
which cost ~0.4 ms a call on this machine class under load, even for a no-op: up to 10x the
kernel's work for 24 environments (0.04-0.4 ms, settled to random modes).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from opsrl.errors import ConfigError
from opsrl.tasks.base import FunctionalEnv
from opsrl.tasks.leo import surrogate
from opsrl.tasks.leo import task as leo_task
from opsrl.tasks.leo.params import LEOParams
from opsrl.xp import jax_numpy

# How a jitted program calls the LEO kernel on XLA:CPU: "ffi" (an XLA custom call, default) or
# "callback" (jax.pure_callback; always on other backends). For A/B timings (bench/).
LEO_KERNEL_CALL = "ffi"
# backend name of a config -> how the step runs ("numba": the compiled kernel, measured faster
# end to end, see bench/jax_ppo_throughput.py)
_ARRAYS = {None: "numba", "surrogate": "numba", "numba": "numba", "jax": "jax"}


def _jnp() -> Any:
    jnp = jax_numpy()
    if jnp is None:  # pragma: no cover - jax is a pinned dependency
        raise ConfigError("trainer", "jax", "needs jax installed")
    return jnp


def make_functional(
    params: LEOParams, obs_model: str, backend: str | None, seed: int, ic_pool: int
) -> FunctionalEnv:
    """The task's episode functions (module docstring); ConfigError for another backend."""
    array = _ARRAYS.get(backend)
    if array is None:
        raise ConfigError("backend", backend, "--trainer jax runs the LEO surrogate only")
    import jax

    jnp = _jnp()
    consts = surrogate.SurrogateConstants.load()
    rng = np.random.default_rng(seed)
    n_pool = 1 if params.ic == "demo" else ic_pool
    pool_np = surrogate.initial_state([params.sample(rng) for _ in range(n_pool)], params, consts)
    pool = type(pool_np)(*(jnp.asarray(a) for a in pool_np))

    def observe(s: Any) -> Any:
        d = surrogate.summary(s, jnp)
        summ = leo_task.LEOSummary(*(d[k] for k in leo_task.LEOSummary._fields))
        return leo_task.observe(summ, obs_model, params, jnp).astype(jnp.float32)

    pool_obs = observe(pool)

    def sample(key: Any, n: int) -> tuple[Any, Any]:
        idx = jax.random.randint(key, (n,), 0, n_pool)
        return jax.tree_util.tree_map(lambda a: a[idx], pool), pool_obs[idx]

    def noise(key: Any, n: int) -> Any:
        return jnp.zeros((n, 0))

    advance = _advance(array, params, consts)

    def step(s: Any, modes: Any, nz: Any) -> tuple[Any, Any, Any, Any]:
        new, reward, failure = advance(s, modes)
        return new, observe(new), reward, failure

    def summary(s: Any) -> dict[str, Any]:
        return shield_summary(s, jnp)

    dim = leo_task.OBSERVATIONS.dims[obs_model]
    return FunctionalEnv(dim, params.n_decisions, sample, noise, step, summary)


def shield_summary(s: surrogate.SurrogateState, xp: Any) -> dict[str, Any]:
    """The summary keys the LEO shield reads (:func:`.task.summary_dict`'s, as reductions)."""
    return {
        "omega_BN_norm_rad_s": xp.sqrt(xp.sum(s.omega_bn_rad_s**2, axis=-1)),
        "wheel_speed_max_rpm": xp.max(xp.abs(s.wheel_speed_rpm), axis=-1),
        "stored_charge_wh": s.stored_charge_wh,
    }


def _advance(
    array: str, params: LEOParams, consts: surrogate.SurrogateConstants
) -> Callable[[Any, Any], tuple[Any, Any, Any]]:
    """``advance(state, modes) -> (state, reward, failure)`` of the chosen implementation."""
    import jax

    if array == "jax":
        jnp = _jnp()

        def advance(s: Any, modes: Any) -> tuple[Any, Any, Any]:
            new, reward, failure, _ = surrogate.step(s, modes, params, consts, jnp)
            return new, reward, failure

        return advance
    from opsrl.tasks.leo import surrogate_kernel

    surrogate_kernel.check_supported(params)
    if jax.default_backend() == "cpu" and LEO_KERNEL_CALL == "ffi":  # XLA calls it itself
        from opsrl.tasks.leo import ffi

        return ffi.make_advance(params, consts)
    # an accelerator (or the A/B switch): the kernel runs on the host by callback
    return _kernel_callback(params, consts)


def _kernel_callback(params: Any, consts: Any) -> Callable[[Any, Any], tuple[Any, Any, Any]]:
    """The numba surrogate kernel as a JAX function (``jax.pure_callback``).

    Every batch dimension (environments, and seeds under ``vmap``) is flattened into one
    kernel call. Used where XLA cannot call the kernel itself (:mod:`.ffi`: XLA:CPU only).
    """
    import jax

    from opsrl.tasks.leo import surrogate_kernel

    jnp = _jnp()

    def host(state: Any, modes: Any) -> tuple[Any, ...]:
        lead = np.shape(modes)
        flat = surrogate.SurrogateState(
            *(np.asarray(a).reshape(-1, *np.shape(a)[len(lead) :]) for a in state)
        )
        new, reward, failure, _ = surrogate_kernel.step(
            flat, np.asarray(modes).reshape(-1), params, consts
        )
        out = (np.asarray(a, np.float64).reshape(*lead, *np.shape(a)[1:]) for a in new)
        return (
            surrogate.SurrogateState(*out),
            np.asarray(reward, np.float64).reshape(lead),
            np.asarray(failure, np.int64).reshape(lead),
        )

    def advance(s: Any, modes: Any) -> tuple[Any, Any, Any]:
        shapes = (
            jax.tree_util.tree_map(lambda a: jax.ShapeDtypeStruct(a.shape, jnp.float64), s),
            jax.ShapeDtypeStruct(modes.shape, jnp.float64),
            jax.ShapeDtypeStruct(modes.shape, jnp.int64),
        )
        return tuple(jax.pure_callback(host, shapes, s, modes, vmap_method="broadcast_all"))

    return advance

"""Task environments as pure JAX functions, for the jitted PPO trainer (:mod:`.jax_ppo`).

A :class:`JaxEnv` is the functional form of :class:`opsrl.envs.core.BatchCore` for one task:
``sample(key, n) -> (state, obs)`` draws n initial conditions, ``noise(key, n)`` the sensor
noise of one step, ``step(state, modes, noise) -> (state, obs, reward, failure)`` advances a
batch one decision interval (paper Eqs. 10-15 for stationkeeping, the LEO surrogate for
Eqs. 17-18), and ``summary(state)`` gives the keys the shield's abstraction classifies. The
auto-reset loop around them is in :mod:`.jax_ppo` (inside ``lax.scan``).

The dynamics are the task's own pure functions (``tasks/stationkeep/dynamics.py``,
``tasks/leo/surrogate.py``) run with ``xp = jax.numpy`` in float64, so they equal the numpy
backend to rounding for the same initial conditions, modes and noise (tested). The random
streams are not the numpy ones: initial conditions and orbit-determination noise come from
``jax.random`` keys, not from one ``numpy.random.Generator`` per spacecraft, so a jax-trained
run sees different (identically distributed) episodes than an SB3 run of the same seed.

* stationkeeping: :meth:`StationkeepParams.sample` re-expressed with ``jax.random`` (same
  distributions: a, e, i, RAAN, argp, f uniform; reference offsets uniform; estimate error
  N(0, P0)); OD noise is drawn for every spacecraft each step (only OD uses it). The state
  is the backend's :class:`~opsrl.tasks.stationkeep.task.BatchState`, fix clock included, so
  the summary also gives the ``od_clock`` abstraction's labels (robust shield files).
* LEO surrogate: initial conditions are drawn uniformly from a pool of ``ic_pool`` states
  sampled once with :meth:`LEOParams.sample` and :func:`surrogate.initial_state` (numpy,
  seeded by the run's first seed; all seeds of a run share it), an empirical approximation
  of the IC distribution. The step
  is either the jitted JAX surrogate (``array="jax"``) or the numba kernel called from the
  jitted program (``array="numba"``, one call per batched step for all environments and all
  seeds): on XLA:CPU as a foreign function (:mod:`.leo_ffi`, no Python or GIL in the call),
  elsewhere (or with :data:`LEO_KERNEL_CALL` = ``"callback"``) through ``jax.pure_callback``,
  which cost ~0.4 ms a call on this machine class under load, even for a no-op: up to 10x
  the kernel's work for 24 environments (0.04-0.4 ms, settled to random modes).

The shield (:class:`JaxShield`) is the synthesised lambda-shield as arrays: thresholds per
abstraction variable -> level index (``searchsorted``, side left, as
:meth:`Variable.level`) -> discrete state (the abstraction's dense lookup) -> allowed table
and fallback strategy (paper Fig. 2, post-posed).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from opsrl.tasks.base import ConfigError, Params, get_task
from opsrl.xp import jax_numpy

JAX_TASKS = ("stationkeep", "leo")
# How a jitted program calls the LEO kernel on XLA:CPU: "ffi" (an XLA custom call, default) or
# "callback" (jax.pure_callback; always on other backends). For A/B timings (bench/).
LEO_KERNEL_CALL = "ffi"


@dataclass(frozen=True)
class JaxEnv:
    """One task's batched episode functions over JAX arrays (see the module docstring)."""

    task: str
    n_modes: int
    obs_dim: int
    max_steps: int
    sample: Callable[[Any, int], tuple[Any, Any]]
    noise: Callable[[Any, int], Any]
    step: Callable[[Any, Any, Any], tuple[Any, Any, Any, Any]]
    summary: Callable[[Any], dict[str, Any]]


@dataclass(frozen=True)
class JaxShield:
    """A :class:`~opsrl.shields.synthesis.Shield` as lookup arrays usable under ``jit``."""

    keys: tuple[str, ...]
    thresholds: tuple[Any, ...]  # per variable, ascending (key units)
    lookup: Any  # dense levels -> state index
    allowed: Any  # (S, A) bool
    strategy: Any  # (S,) int, -1: no fallback

    @classmethod
    def from_shield(cls, shield: Any) -> JaxShield:
        """The lookup arrays of a :class:`~opsrl.shields.synthesis.Shield`."""
        jnp = _jnp()
        ab = shield.abstraction
        return cls(
            tuple(v.key for v in ab.variables),
            tuple(jnp.asarray(v.thresholds, dtype=jnp.float64) for v in ab.variables),
            jnp.asarray(ab._lookup),
            jnp.asarray(shield.allowed),
            jnp.asarray(shield.strategy),
        )

    def classify(self, summary: dict[str, Any]) -> Any:
        """Discrete abstraction state (N,) of a batched summary (Variable.level, side left)."""
        jnp = _jnp()
        idx = tuple(
            jnp.searchsorted(t, summary[k], side="left")
            for k, t in zip(self.keys, self.thresholds, strict=True)
        )
        return self.lookup[idx]

    def filter(self, summary: dict[str, Any], actions: Any) -> tuple[Any, Any]:
        """(modes actually run, intervened) as :meth:`Shield.filter`."""
        jnp = _jnp()
        q = self.classify(summary)
        ok = self.allowed[q, actions]
        fallback = jnp.where(self.strategy[q] >= 0, self.strategy[q], actions)
        return jnp.where(ok, actions, fallback), ~ok


def _jnp() -> Any:
    jnp = jax_numpy()
    if jnp is None:  # pragma: no cover - jax is a pinned dependency
        raise ConfigError("trainer", "jax", "needs jax installed")
    return jnp


def elements_to_rv(mu: float, a: Any, e: Any, i: Any, om: Any, w: Any, f: Any) -> Any:
    """:func:`opsrl.astro.elements_to_rv` in jax.numpy: elements (km, rad) -> (N, 6) km, km/s."""
    jnp = _jnp()
    p = a * (1.0 - e**2)
    r = p / (1.0 + e * jnp.cos(f))
    zero = jnp.zeros_like(r)
    r_pf = jnp.stack([r * jnp.cos(f), r * jnp.sin(f), zero], axis=-1)
    h = jnp.sqrt(mu / p)
    v_pf = jnp.stack([-h * jnp.sin(f), h * (e + jnp.cos(f)), zero], axis=-1)
    co, so, ci, si, cw, sw = (
        jnp.cos(om),
        jnp.sin(om),
        jnp.cos(i),
        jnp.sin(i),
        jnp.cos(w),
        jnp.sin(w),
    )
    rot = jnp.stack(
        [
            jnp.stack([co * cw - so * sw * ci, -co * sw - so * cw * ci, so * si], axis=-1),
            jnp.stack([so * cw + co * sw * ci, -so * sw + co * cw * ci, -co * si], axis=-1),
            jnp.stack([sw * si, cw * si, ci], axis=-1),
        ],
        axis=-2,
    )
    return jnp.concatenate(
        [jnp.einsum("...ij,...j->...i", rot, r_pf), jnp.einsum("...ij,...j->...i", rot, v_pf)],
        axis=-1,
    )


def _stationkeep_env(params: Any, obs_model: str) -> JaxEnv:
    import jax

    from opsrl.tasks.stationkeep import dynamics
    from opsrl.tasks.stationkeep.task import BatchState

    jnp = _jnp()
    consts = dynamics.make_consts(params)
    p0_std = jnp.sqrt(jnp.asarray(params.p0_diag))
    p0 = jnp.asarray(params.p0_diag)
    demo = params.demonstration_ic()
    mu = params.mu_km3_s2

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
            lo = jnp.array([7050.0, 0.0, 0.0, 0.0, 0.0, 0.0, -10.0, -0.01])
            hi = jnp.array([7150.0, 0.02, math.radians(60.0), *(3 * [2 * math.pi]), 10.0, 0.01])
            u = lo + (hi - lo) * jax.random.uniform(ku, (n, 8), dtype=jnp.float64)
            a, e, inc, raan, argp, f, da, df = (u[:, k] for k in range(8))
            x = elements_to_rv(mu, a, e, inc, raan, argp, f)
            xr = elements_to_rv(mu, a + da, e, inc, raan, argp, f + df)
            xe = x + jax.random.normal(kz, (n, 6), dtype=jnp.float64) * p0_std
        pd = jnp.broadcast_to(p0, (n, 6))
        s = BatchState(x, xr, xe, pd, jnp.zeros(n), jnp.sqrt(jnp.sum(pd[:, :3], axis=-1)))
        return s, observe(s)

    def noise(key: Any, n: int) -> Any:
        return jax.random.normal(key, (n, 6), dtype=jnp.float64)

    def step(s: Any, modes: Any, nz: Any) -> tuple[Any, Any, Any, Any]:
        dyn = dynamics.StationkeepState(*s[:4])
        new, reward, failure, info = dynamics.step(dyn, modes, nz, consts, jnp, fused=True)
        # the fix clock (BatchState's rule): a converged orbit determination resets it
        fixed = (modes == dynamics.ORBIT_DETERMINATION) & ~info["mode_inoperative"]
        age = jnp.where(fixed, 0.0, s.od_age + 1.0)
        fix = jnp.where(fixed, info["sigma_pos_km"], s.fix_sigma)
        nxt = BatchState(*new, age, fix)
        return nxt, observe(nxt), reward, failure

    def summary(s: Any) -> dict[str, Any]:
        return {
            "control_error_km": dynamics.norm3(s.x_est - s.x_ref, jnp),
            "sigma_pos_km": jnp.sqrt(jnp.sum(s.p_diag[:, :3], axis=-1)),
            "state_error_km": dynamics.norm3(s.x_true - s.x_ref, jnp),
            "decisions_since_fix": s.od_age,
            "fix_sigma_pos_km": s.fix_sigma,
        }

    dim = dynamics.OBSERVATIONS.dims[obs_model]
    return JaxEnv("stationkeep", 3, dim, params.n_decisions, sample, noise, step, summary)


def _leo_env(params: Any, obs_model: str, array: str, seed: int, ic_pool: int) -> JaxEnv:
    import jax

    from opsrl.tasks.leo import surrogate
    from opsrl.tasks.leo import task as leo_task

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

    advance: Callable[[Any, Any], tuple[Any, Any, Any]]
    if array == "jax":

        def advance(s: Any, modes: Any) -> tuple[Any, Any, Any]:
            new, reward, failure, _ = surrogate.step(s, modes, params, consts, jnp)
            return new, reward, failure

    elif array == "numba":
        from opsrl.tasks.leo import surrogate_kernel

        surrogate_kernel.check_supported(params)
        if jax.default_backend() == "cpu" and LEO_KERNEL_CALL == "ffi":  # XLA calls it itself
            from opsrl.agents import leo_ffi

            advance = leo_ffi.make_advance(params, consts)
        else:  # an accelerator (or the A/B switch): the kernel runs on the host by callback
            advance = _kernel_callback(params, consts)
    else:
        raise ConfigError("backend", array, "the jax trainer runs the LEO surrogate as jax|numba")

    def step(s: Any, modes: Any, nz: Any) -> tuple[Any, Any, Any, Any]:
        new, reward, failure = advance(s, modes)
        return new, observe(new), reward, failure

    def summary(s: Any) -> dict[str, Any]:
        return {
            "omega_BN_norm_rad_s": jnp.sqrt(jnp.sum(s.omega_bn_rad_s**2, axis=-1)),
            "wheel_speed_max_rpm": jnp.max(jnp.abs(s.wheel_speed_rpm), axis=-1),
            "stored_charge_wh": s.stored_charge_wh,
        }

    dim = leo_task.OBSERVATIONS.dims[obs_model]
    return JaxEnv("leo", 3, dim, params.n_decisions, sample, noise, step, summary)


def _kernel_callback(params: Any, consts: Any) -> Callable[[Any, Any], tuple[Any, Any, Any]]:
    """The numba surrogate kernel as a JAX function (``jax.pure_callback``).

    Every batch dimension (environments, and seeds under ``vmap``) is flattened into one
    kernel call. Used where XLA cannot call the kernel itself (:mod:`.leo_ffi`: XLA:CPU only).
    """
    import jax

    from opsrl.tasks.leo import surrogate, surrogate_kernel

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


def make_jax_env(
    task: str,
    params: Params,
    obs_model: str = "ldr",
    backend: str | None = None,
    seed: int = 0,
    ic_pool: int = 8192,
) -> JaxEnv:
    """The task's :class:`JaxEnv` (stationkeeping, LEO surrogate); ConfigError otherwise.

    ``backend`` for LEO: ``jax`` or ``numba``/``surrogate``/None (the compiled kernel called
    by XLA, measured faster end to end, see bench/jax_ppo_throughput.py).
    """
    get_task(task).check_obs_model(obs_model)
    if task == "stationkeep":
        if backend not in (None, "default", "jax", "numpy"):
            raise ConfigError("backend", backend, "stationkeep under --trainer jax runs jax")
        return _stationkeep_env(params, obs_model)
    if task == "leo":
        array = {None: "numba", "surrogate": "numba", "numba": "numba", "jax": "jax"}.get(backend)
        if array is None:
            raise ConfigError("backend", backend, "--trainer jax runs the LEO surrogate only")
        return _leo_env(params, obs_model, array, seed, ic_pool)
    raise ConfigError("trainer", "jax", f"task {task!r} has no JAX environment ({JAX_TASKS})")

"""Task environments as pure JAX functions, for the jitted PPO trainer (:mod:`.jax_ppo`).

A :class:`JaxEnv` is the functional form of :class:`opsrl.envs.core.BatchCore` for one task:
``sample(key, n) -> (state, obs)`` draws n initial conditions, ``noise(key, n)`` the sensor
noise of one step, ``step(state, modes, noise) -> (state, obs, reward, failure)`` advances a
batch one decision interval, and ``summary(state)`` gives the keys the shield's abstraction
classifies. The auto-reset loop around them is in :mod:`.jax_ppo` (inside ``lax.scan``).

This module is generic: the functions are the task's own, declared as its
:attr:`~opsrl.tasks.base.Task.functional` factory (a :class:`~opsrl.tasks.base.FunctionalEnv`,
e.g. ``tasks/stationkeep/functional.py``, ``tasks/leo/functional.py``, whose docstrings say
how each draws its initial conditions and calls its dynamics); :func:`make_jax_env` adapts
it. A task that declares none trains with stable-baselines3 only (a ConfigError says so).

The shield (:class:`JaxShield`) is the synthesised lambda-shield as arrays: thresholds per
abstraction variable -> level index (``searchsorted``, side left, as
:meth:`Variable.level`) -> discrete state (the abstraction's dense lookup) -> allowed table
and fallback strategy (paper Fig. 2, post-posed).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from opsrl.tasks.base import ConfigError, Params, get_task
from opsrl.xp import jax_numpy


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


def make_jax_env(
    task: str,
    params: Params,
    obs_model: str = "ldr",
    backend: str | None = None,
    seed: int = 0,
    ic_pool: int = 8192,
) -> JaxEnv:
    """The task's :class:`JaxEnv`, from its declared functional form.

    ``backend`` is the config's (the task's factory refuses one it cannot run), ``seed`` the
    run's first seed, ``ic_pool`` a pool size for tasks sampling ICs from a numpy pool. A
    ConfigError (field ``trainer``) names a task without a functional form
    (:meth:`~opsrl.tasks.base.Task.functional_env`).
    """
    t = get_task(task)
    f = t.functional_env(params, obs_model, backend, seed, ic_pool)
    return JaxEnv(t.name, t.n_modes, f.obs_dim, f.max_steps, f.sample, f.noise, f.step, f.summary)

"""Array-namespace helpers: numpy always, jax.numpy (float64) when JAX is installed."""

from __future__ import annotations

import functools
import os
import threading
from pathlib import Path
from typing import Any


@functools.cache
def jax_numpy() -> Any | None:
    """jax.numpy with 64-bit floats enabled, or None when JAX is not installed.

    Enabling x64 is process-wide: the dynamics need float64 (orbits of 7,000 km resolved to
    metres), and numpy and JAX results then agree to rounding. ``OPSRL_XLA_CPU_THREADS=n``
    starts XLA:CPU with n intra-op threads (:func:`_cpu_backend_with_threads`; unset: XLA's
    own choice, one per CPU).
    """
    try:
        import jax
    except ImportError:
        return None
    jax.config.update("jax_enable_x64", True)
    # Every step's result is read back into numpy at once, so asynchronous dispatch only adds a
    # hand-off to an executor thread: synchronous dispatch halves the stationkeeping step at
    # N = 24 here (490 -> 190 us) and lifts PPO training from ~14,400 to ~17,300 steps/s.
    jax.config.update("jax_cpu_enable_async_dispatch", False)
    # Compiled steps are cached on disk (the LEO surrogate takes ~10 s to compile), so a new
    # process or a test run pays the compile once per machine. OPSRL_JAX_CACHE="" disables.
    cache = os.environ.get("OPSRL_JAX_CACHE", str(Path.home() / ".cache" / "opsrl" / "jax"))
    if cache:
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    threads = os.environ.get("OPSRL_XLA_CPU_THREADS", "")
    if threads:
        _cpu_backend_with_threads(jax, int(threads))
    import jax.numpy as jnp

    return jnp


def _cpu_backend_with_threads(jax: Any, n: int) -> None:
    """Start XLA:CPU with an intra-op thread pool of ``n`` threads (OPSRL_XLA_CPU_THREADS=n).

    XLA sizes its pool by the CPUs the starting thread may run on, and offers no option: the
    backend is started while this thread is restricted to ``n`` of its CPUs, then this thread
    and the threads started meanwhile get the whole set back (nothing stays pinned). No
    effect where jax already started its backend. Issue 11: the jax PPO trainer's tiny ops
    ran ~35 % faster with one intra-op thread than with two on a 2-CPU machine under load.
    """
    if not hasattr(os, "sched_setaffinity"):  # pragma: no cover - not Linux
        return
    allowed = os.sched_getaffinity(0)
    if n >= len(allowed):
        return
    tasks = Path("/proc/self/task")
    before = {t.name for t in tasks.iterdir()}
    os.sched_setaffinity(0, set(sorted(allowed)[: max(1, n)]))
    try:
        jax.jit(lambda x: x + 1)(1.0).block_until_ready()  # the backend and its pool
    finally:
        new = {t.name for t in tasks.iterdir()} - before
        for tid in {*new, str(threading.get_native_id())}:
            try:
                os.sched_setaffinity(int(tid), allowed)
            except OSError:  # a thread that has ended
                pass

"""Speed of the LEO surrogate: decisions per second at N = 1 and N = 4096, one core.

Run: ``PYTHONPATH=src python bench/surrogate_speed.py [--repeats 5] [--n 1 4096]``.
The process is pinned to one core before JAX is imported (``os.sched_setaffinity``) and XLA's
Eigen thread pool is turned off, so every figure is single-core. Each figure is the median of
``--repeats`` timings of a batch of decisions (random modes) after a warm-up (and, for JAX,
after compilation, whose time is printed separately: a cold compile, the persistent cache is
off unless OPSRL_JAX_CACHE is set). Three implementations: the reference program under numpy
and jitted by JAX, and the compiled numba kernel (``surrogate_kernel``; its load-or-compile
time is printed, compiled once then cached on disk). The Basilisk backend's decisions/s is
measured in the same process for the ratio. Targets (issue): >= 1,000,000 decisions/s at
N = 4096 and >= 1,000x Basilisk per decision.

``--modes runs`` replaces the random modes by a policy-like sequence: each spacecraft holds its
mode and switches to a uniformly drawn one with probability 1/20 per decision (runs of ~20
decisions, as in long science or charge stretches), timed from the state after 20 decisions of
the same kind of sequence (the reference program, numpy), so most spacecraft start a decision
settled. The targets are stated for the default, random modes.

``--make-vec`` adds the figure a user gets through ``gymnasium.make_vec(..., vectorization_mode=
"vector_entry_point")`` (the kernel plus the environment layer: summaries, info, observations),
from ``reset(seed=0)``'s initial conditions. ``--no-basilisk`` / ``--no-jax`` skip those.

``--clock cpu`` times the decisions by the process's CPU time instead of the wall clock: on a
machine shared with other jobs, the wall clock counts the time the pinned core ran someone
else, so two implementations compared there differ by the load as much as by their speed.
The process pins itself to one core either way, so CPU time is the single-core time. Compile
and load times are wall-clock times.
"""

from __future__ import annotations

import os

if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
os.environ["XLA_FLAGS"] = (
    os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false"
).strip()
os.environ.setdefault("OMP_NUM_THREADS", "1")
# Time a cold compile: opsrl.xp otherwise enables JAX's persistent compilation cache, and a
# cache hit would be reported as the compile time. OPSRL_JAX_CACHE=<dir> times a warm cache.
os.environ.setdefault("OPSRL_JAX_CACHE", "")

import argparse
import functools
import statistics
import time

import numpy as np

from opsrl.tasks.leo import surrogate as sur
from opsrl.tasks.leo.params import LEOParams
from opsrl.xp import jax_numpy


def _ics(params: LEOParams, n: int) -> list:
    rng = np.random.default_rng(0)
    return [params.sample(rng) for _ in range(n)]


MODES = "random"  # main: --modes
RUN_SWITCH_P = 1.0 / 20.0  # --modes runs: probability per decision that a spacecraft switches
RUN_WARMUP = 20  # --modes runs: decisions before the timed ones


def _mode_sequence(rng: np.random.Generator, n: int, steps: int) -> list[np.ndarray]:
    """``steps`` mode vectors: uniform (``random``) or held with switches (``runs``)."""
    if MODES == "random":
        return [rng.integers(0, 3, n) for _ in range(steps)]
    cur, out = rng.integers(0, 3, n), []
    for _ in range(steps):
        cur = np.where(rng.random(n) < RUN_SWITCH_P, rng.integers(0, 3, n), cur)
        out.append(cur)
    return out


@functools.lru_cache(maxsize=4)
def _start(params: LEOParams, consts: sur.SurrogateConstants, n: int) -> sur.SurrogateState:
    """The timed loops' first state: the ICs, or for ``runs`` the state RUN_WARMUP decisions of
    a runs sequence later (numpy reference)."""
    state = sur.initial_state(_ics(params, n), params, consts)
    if MODES == "runs":
        for m in _mode_sequence(np.random.default_rng(3), n, RUN_WARMUP):
            state, *_ = sur.step(state, m, params, consts, np)
    return state


CLOCK = time.perf_counter  # the timed loops' clock (main: --clock)


def _per_second(step, state, modes, repeats: int, wait=lambda s: None) -> float:
    """Decisions per second of ``step(state, modes) -> (state, ...)``: median of ``repeats``
    timings of one pass over ``modes`` (``wait`` blocks until the result exists)."""
    times = []
    for _ in range(repeats):
        s = state
        t0 = CLOCK()
        for m in modes:
            s, *_ = step(s, m)
        wait(s)
        times.append((CLOCK() - t0) / len(modes))
    return len(modes[0]) / statistics.median(times)


def bench_numpy(params, consts, n: int, repeats: int, steps: int) -> float:
    state = _start(params, consts, n)
    modes = _mode_sequence(np.random.default_rng(1), n, steps)
    step = functools.partial(sur.step, params=params, consts=consts, xp=np)
    step(state, modes[0])
    return _per_second(step, state, modes, repeats)


def bench_jax(params, consts, n: int, repeats: int, steps: int) -> tuple[float, float]:
    import jax

    jnp = jax_numpy()
    assert jnp is not None
    f = jax.jit(functools.partial(sur.step, params=params, consts=consts, xp=jnp))
    state = jax.tree_util.tree_map(jnp.asarray, _start(params, consts, n))
    modes = [jnp.asarray(m) for m in _mode_sequence(np.random.default_rng(1), n, steps)]
    t0 = time.perf_counter()
    jax.block_until_ready(f(state, modes[0]))
    compile_s = time.perf_counter() - t0
    return _per_second(f, state, modes, repeats, jax.block_until_ready), compile_s


def bench_numba(params, consts, n: int, repeats: int, steps: int) -> tuple[float, float] | None:
    t0 = time.perf_counter()
    try:
        from opsrl.tasks.leo import surrogate_kernel as sk
    except ImportError:
        return None
    state = _start(params, consts, n)
    modes = _mode_sequence(np.random.default_rng(1), n, steps)
    step = functools.partial(sk.step, params=params, consts=consts)
    step(state, modes[0])
    load_s = time.perf_counter() - t0
    return _per_second(step, state, modes, repeats), load_s


def bench_make_vec(n: int, repeats: int, steps: int) -> float:
    """Decisions per second as a user steps the surrogate: ``gymnasium.make_vec("opsrl/
    LEOHealth-v0", num_envs=n, vectorization_mode="vector_entry_point")`` (default backend, the
    kernel where numba is installed), random actions or, for ``--modes runs``, the runs
    sequence after RUN_WARMUP decisions of it; each timing starts from ``reset(seed=0)``."""
    import gymnasium

    import opsrl.envs  # noqa: F401  (registers the environments)

    env = gymnasium.make_vec(
        "opsrl/LEOHealth-v0", num_envs=n, vectorization_mode="vector_entry_point"
    )
    warm = RUN_WARMUP if MODES == "runs" else 0
    acts = _mode_sequence(np.random.default_rng(1), n, warm + steps)
    times = []
    for _ in range(repeats + 1):  # the first one compiles / loads the kernel
        env.reset(seed=0)
        for a in acts[:warm]:
            env.step(a)
        t0 = CLOCK()
        for a in acts[warm:]:
            env.step(a)
        times.append((CLOCK() - t0) / steps)
    env.close()
    return n / statistics.median(times[1:])


def bench_basilisk(params, repeats: int, steps: int) -> float | None:
    try:
        from opsrl.tasks.leo.basilisk import BasiliskLEOSim
    except ImportError:
        return None
    rng = np.random.default_rng(2)
    sim = BasiliskLEOSim(params, record_trace=False)
    times = []
    for _ in range(repeats):
        sim.reset(params.sample(rng))
        modes = rng.integers(0, 3, steps)
        t0 = CLOCK()
        for m in modes:
            sim.step(int(m))
        times.append((CLOCK() - t0) / steps)
    return 1.0 / statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--n", type=int, nargs="+", default=[1, 4096])
    ap.add_argument("--steps", type=int, default=10, help="decisions per timing")
    ap.add_argument("--basilisk-steps", type=int, default=60)
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="time decisions by wall clock or by process CPU time")  # fmt: skip
    ap.add_argument("--modes", choices=("random", "runs"), default="random",
                    help="uniform random modes or policy-like runs (module docstring)")  # fmt: skip
    ap.add_argument("--make-vec", action="store_true",
                    help="also time gymnasium.make_vec stepping (environment layer)")  # fmt: skip
    ap.add_argument("--no-basilisk", action="store_true", help="skip the Basilisk timing")
    ap.add_argument("--no-jax", action="store_true", help="skip the jitted JAX timing")
    args = ap.parse_args()
    global CLOCK, MODES
    MODES = args.modes
    CLOCK = time.perf_counter if args.clock == "wall" else time.process_time
    params, consts = LEOParams.nominal(), sur.SurrogateConstants.load()
    print(f"cores: {sorted(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else '?'}")
    bsk = None if args.no_basilisk else bench_basilisk(params, args.repeats, args.basilisk_steps)
    if bsk is not None:
        print(f"basilisk: {bsk:,.0f} decisions/s (one simulator)")
    for n in args.n:
        # The kernel first: once JAX has run, its runtime threads share the pinned core.
        npy = bench_numpy(params, consts, n, args.repeats, args.steps)
        line = f"N={n:5d}  numpy {npy:11,.0f}/s"
        best = npy
        nb = bench_numba(params, consts, n, args.repeats, args.steps)
        if nb is not None:
            line += f"  numba kernel {nb[0]:11,.0f}/s (load/compile {nb[1]:.1f} s)"
            best = max(best, nb[0])
        if args.make_vec:
            mv = bench_make_vec(n, args.repeats, args.steps)
            line += f"  make_vec {mv:11,.0f}/s"
        if jax_numpy() is not None and not args.no_jax:
            jx, comp = bench_jax(params, consts, n, args.repeats, args.steps)
            line += f"  jax.jit {jx:11,.0f}/s (compile {comp:.1f} s)"
            best = max(best, jx)
        if bsk:
            line += f"  best/basilisk {best / bsk:9,.0f}x"
        print(line)


if __name__ == "__main__":
    main()

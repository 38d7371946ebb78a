"""Speed of the Basilisk LEO backend: decisions per second, reset time, sim-s per wall-s.

Run: ``PYTHONPATH=src python bench/basilisk_speed.py [--decisions 60] [--repeats 5]``.
Every figure is the median of ``--repeats`` runs on one warm simulator (one process, one
core). The anchor is bsk_rl's published speed for 60 s decisions: 287 steps/s with a 1 s
dynamics step (17,220 sim-s per wall-s) and 39.5 steps/s with 0.1 s (2,370 sim-s per wall-s);
the target is twice those, at the same integration step everywhere (``desat_dynamics_dt_s`` =
``dynamics_dt_s``). The last row is the default configuration: 1 s dynamics with desaturation
decisions integrated at 0.1 s (a third of the random modes).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np

from opsrl.tasks.leo.basilisk import BasiliskLEOSim
from opsrl.tasks.leo.params import LEOParams

ANCHOR_SIM_S_PER_WALL_S = {1.0: 287 * 60.0, 0.1: 39.5 * 60.0}


def bench(
    dynamics_dt_s: float,
    n_decisions: int,
    repeats: int,
    record_trace: bool,
    desat_dynamics_dt_s: float | None = None,
) -> dict:
    params = LEOParams.nominal().replace(
        dynamics_dt_s=dynamics_dt_s,
        desat_dynamics_dt_s=dynamics_dt_s if desat_dynamics_dt_s is None else desat_dynamics_dt_s,
    )
    t0 = time.perf_counter()
    sim = BasiliskLEOSim(params, record_trace=record_trace)
    build_s = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    modes = rng.integers(0, 3, size=n_decisions)
    reset_s, step_s = [], []
    for _ in range(repeats):
        ic = params.sample(rng)
        t0 = time.perf_counter()
        sim.reset(ic)
        reset_s.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for m in modes:
            sim.step(int(m))
        step_s.append((time.perf_counter() - t0) / n_decisions)
    per_decision = statistics.median(step_s)
    return {
        "build_s": build_s,
        "reset_ms": 1e3 * statistics.median(reset_s),
        "decisions_per_s": 1.0 / per_decision,
        "sim_s_per_wall_s": params.decision_dt_s / per_decision,
        "episode_s": per_decision * params.n_decisions,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decisions", type=int, default=60, help="decisions per timed run")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs (median reported)")
    args = ap.parse_args()
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(
        f"Basilisk LEO backend, 180 s decisions, fsw step 1 s; {platform.machine()}, "
        f"{os.cpu_count()} CPUs, load average {load}; median of {args.repeats} runs x "
        f"{args.decisions} decisions (random modes, random ICs)"
    )
    header = (
        f"{'dyn step':>8} {'trace':>5} {'build s':>8} {'reset ms':>9} {'dec/s':>8} "
        f"{'sim-s/wall-s':>13} {'540-dec ep. s':>13} {'vs 2x anchor':>12}"
    )
    print(header)
    for dt in (1.0, 0.1):
        for trace in (True, False):
            r = bench(dt, args.decisions, args.repeats, trace)
            ratio = r["sim_s_per_wall_s"] / (2 * ANCHOR_SIM_S_PER_WALL_S[dt])
            print(
                f"{dt:>7}s {trace!s:>5} {r['build_s']:>8.3f} {r['reset_ms']:>9.2f} "
                f"{r['decisions_per_s']:>8.1f} {r['sim_s_per_wall_s']:>13,.0f} "
                f"{r['episode_s']:>13.1f} {ratio:>11.2f}x"
            )
    default = LEOParams.nominal()
    r = bench(default.dynamics_dt_s, args.decisions, args.repeats, False,
              default.desat_dynamics_dt_s)  # fmt: skip
    print(
        f"default ({default.dynamics_dt_s} s, desaturation {default.desat_dynamics_dt_s} s): "
        f"{r['decisions_per_s']:.1f} decisions/s, {r['sim_s_per_wall_s']:,.0f} sim-s per wall-s, "
        f"540-decision episode {r['episode_s']:.1f} s"
    )


if __name__ == "__main__":
    main()

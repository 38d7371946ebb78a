"""Onboard policy (paper Fig. 4): single-observation inference latency and memory footprint.

Run: ``PYTHONPATH=src python bench/onboard_latency.py [--run DIR] [--calls 20000] [--repeats 5]``.
With ``--run`` the run's policy is exported (``opsrl export``); without, a Table 3 sized
network (ldr -> 64 -> 64 -> 3, tanh) with random weights behind the LEO shield, which costs
the same. Reports the median over ``--repeats`` of the mean time per call of
:func:`opsrl.procedures.onboard.network_mode` and :func:`~opsrl.procedures.onboard.act`
(observation -> shielded mode; numpy only), the bytes of the exported arrays, the size of
the npz file and the peak memory one call allocates (tracemalloc). Target: < 20 us per call.
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import tempfile
import time
import tracemalloc

import numpy as np

from opsrl.envs.shielding import default_shield
from opsrl.procedures import onboard
from opsrl.procedures.export import MLP, export_npz, export_run, shield_arrays
from opsrl.tasks.base import get_task


def _random_policy(path: str) -> None:
    rng = np.random.default_rng(0)
    sizes = [5, 64, 64, 3]
    layers = [
        (
            (rng.standard_normal((o, i)) / np.sqrt(i)).astype(np.float32),
            np.zeros(o, np.float32),
        )
        for i, o in itertools.pairwise(sizes)
    ]
    task = get_task("leo")
    sh = shield_arrays(default_shield("leo"), task, "ldr", task.params_type.nominal())
    export_npz(path, MLP(layers, "tanh"), sh, {"task": "leo", "obs_model": "ldr"})


def per_call_us(fn, p, obs, calls: int) -> float:
    """Mean time of one call [us] over ``calls`` observations."""
    t0 = time.perf_counter()
    for i in range(calls):
        fn(p, obs[i % len(obs)])
    return (time.perf_counter() - t0) / calls * 1e6


def main() -> None:
    """Print the latency and memory figures (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", help="export this run's policy instead of a random one")
    ap.add_argument("--calls", type=int, default=20_000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "policy.npz")
        if args.run:
            export_run(args.run, path)
        else:
            _random_policy(path)
        size = os.path.getsize(path)
        p = onboard.load(path)
    obs = np.random.default_rng(1).uniform(0, 1, (1000, p["W0"].shape[1])).astype(np.float32)
    arrays = sum(v.nbytes for v in p.values() if isinstance(v, np.ndarray))
    for name, fn in (("network_mode", onboard.network_mode), ("act (shielded)", onboard.act)):
        per_call_us(fn, p, obs, 1000)  # warm-up
        runs = [per_call_us(fn, p, obs, args.calls) for _ in range(args.repeats)]
        print(f"{name}: {statistics.median(runs):.2f} us per observation (runs {runs})")
    tracemalloc.start()
    onboard.act(p, obs[0])
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(f"arrays {arrays:,} B; npz file {size:,} B; peak allocation per call {peak:,} B")


if __name__ == "__main__":
    main()

"""Shield costs: synthesis and Storm verification per task and at scale; runtime overhead per step.

Run: ``PYTHONPATH=src python bench/shield_overhead.py [--repeats 5] [--steps 50] [--tasks ...]``.

1. Synthesis per task: ``opsrl shield synth`` without writing (:func:`synthesize_file`: build
   the safety game, solve ``G !fail``, lambda = 1 table, JSON document and both PRISM texts),
   and the solve + table alone; median of ``--repeats``. Verification: ``opsrl shield verify``
   without printing (:func:`verify_file`: load + validate the JSON, re-solve, Storm's
   ``Pmax [F "fail"]`` under the shield), median of ``--repeats``.
2. The 10,000-state random game of ``bench/shield_synthesis.py`` (synthesis median, one
   Storm verification through DRN). Targets: synthesis < 1 s, verification < 10 s.
3. Overhead of the post-posed shield in :class:`opsrl.envs.core.BatchCore`: the time of
   ``--steps`` random-mode steps with and without ``shield=True`` at N = 24 and 1024,
   alternating the two, median of ``--repeats``; plus the shield's own work per step
   (``backend.summary`` + ``classify`` + table lookup, i.e. what ``BatchCore.step`` adds),
   timed in isolation. Target: overhead < 10 %.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import platform
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from opsrl.envs.core import BatchCore
from opsrl.envs.shield_workflow import synthesize_file
from opsrl.envs.shielding import default_shield
from opsrl.shields import solve_safety
from opsrl.shields.shieldfile import dump_document as _dump
from opsrl.shields.verify import verify_file


def _median_time(fn: Any, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def task_synthesis(task: str, repeats: int) -> dict[str, float]:
    """Median synth (full document) and solve-only times, and verification time."""
    res = synthesize_file(task=task)
    synth_s = _median_time(lambda: synthesize_file(task=task), repeats)
    solve_s = _median_time(lambda: solve_safety(res.game).shield_table(1.0), repeats)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "shield.json"
        path.write_text(_dump(res.document))
        verify_file(path)  # warm-up: stormpy import
        ok = verify_file(path).ok
        verify_s = _median_time(lambda: verify_file(path), repeats)
    return {"states": res.game.n_states, "synth_s": synth_s, "solve_s": solve_s,
            "verify_s": verify_s, "ok": ok}  # fmt: skip


def scaled_game(n_states: int, repeats: int) -> dict[str, float]:
    spec = importlib.util.spec_from_file_location(
        "shield_synthesis", Path(__file__).with_name("shield_synthesis.py")
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.bench(n_states, repeats, 0, prism=False)


def scaled_files(n_states: int) -> dict[str, float]:
    """The same game through the shield file: document + JSON, load + validate, verify_file."""
    from opsrl.shields import random_safety_game
    from opsrl.shields.shieldfile import build_document as _document
    from opsrl.shields.shieldfile import load_shield

    game = random_safety_game(np.random.default_rng(0), n_states)
    t0 = time.perf_counter()
    doc, _ = _document(
        game,
        1.0,
        "G !fail",
        {"task": None, "kind": None, "from_prism": None, "estimate": None},
        None,
    )
    text = _dump(doc)
    synth_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "big.json"
        path.write_text(text)
        t0 = time.perf_counter()
        load_shield(path)
        load_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        ok = verify_file(path).ok
        verify_s = time.perf_counter() - t0
    return {"synth_file_s": synth_s, "load_s": load_s, "verify_file_s": verify_s,
            "mb": len(text) / 1e6, "ok": ok}  # fmt: skip


def _steps(core: BatchCore, actions: np.ndarray) -> float:
    t0 = time.perf_counter()
    for a in actions:
        core.step(a)
    return time.perf_counter() - t0


def overhead(task: str, n_envs: int, steps: int, repeats: int) -> dict[str, float]:
    """Per-step time with and without the shield, and the shield's own work per step."""
    rng = np.random.default_rng(0)
    cores = {
        flag: BatchCore(task, n_envs, shield=default_shield(task) if flag else None, autoreset=True)
        for flag in (False, True)
    }
    for core in cores.values():
        core.seed(list(range(n_envs)))
        core.reset()
        _steps(core, rng.integers(core.task.n_modes, size=(5, n_envs)))  # warm-up / jit
    t = {False: [], True: []}
    for _ in range(repeats):
        actions = rng.integers(cores[False].task.n_modes, size=(steps, n_envs))
        for flag in (False, True):
            t[flag].append(_steps(cores[flag], actions) / steps)
    base, shielded = statistics.median(t[False]), statistics.median(t[True])
    core, shield = cores[True], default_shield(task)
    a = rng.integers(core.task.n_modes, size=n_envs)
    k = max(steps, 200)

    def own() -> None:
        for _ in range(k):
            shield.filter(core.backend.summary(core.state), a)

    def summary_only() -> None:
        for _ in range(k):
            core.backend.summary(core.state)

    own_s = _median_time(own, repeats) / k
    summary_s = _median_time(summary_only, repeats) / k
    return {"base_ms": base * 1e3, "shield_ms": shielded * 1e3,
            "overhead_pct": 100 * (shielded - base) / base,
            "own_ms": own_s * 1e3, "own_pct": 100 * own_s / base,
            "summary_ms": summary_s * 1e3}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=50, help="steps per overhead timing")
    parser.add_argument("--states", type=int, default=10_000, help="size of the scaled game")
    parser.add_argument("--tasks", nargs="+", default=["stationkeep", "leo"])
    parser.add_argument("--envs", nargs="+", type=int, default=[24, 1024])
    parser.add_argument("--json", help="also write the results here")
    args = parser.parse_args()
    print(f"# {platform.processor() or platform.machine()}, python {platform.python_version()}")
    out: dict[str, Any] = {"synthesis": {}, "overhead": {}}
    print("task         states  synth_s   solve_s   verify_s  storm_ok")
    for task in args.tasks:
        r = task_synthesis(task, args.repeats)
        out["synthesis"][task] = r
        print(f"{task:<12} {r['states']:<7d} {r['synth_s']:<9.4f} {r['solve_s']:<9.5f} "
              f"{r['verify_s']:<9.4f} {bool(r['ok'])}")  # fmt: skip
    r = scaled_game(args.states, args.repeats)
    out["synthesis"]["random"] = r
    print(f"{'random':<12} {r['states']:<7d} {r['synthesis_s']:<9.4f} {'':<9} "
          f"{r['verify_s']:<9.4f} {bool(r['ok'])}   (target < 1 s / < 10 s)")  # fmt: skip
    r = scaled_files(args.states)
    out["synthesis"]["random_files"] = r
    print(f"{'random/file':<12} {args.states:<7d} {r['synth_file_s']:<9.4f} "
          f"{'load ' + format(r['load_s'], '.2f'):<9} {r['verify_file_s']:<9.4f} {bool(r['ok'])}"
          f"   (JSON {r['mb']:.1f} MB; synth = solve + document + JSON text)")  # fmt: skip
    print(
        "\ntask         N      step_ms  shielded_ms  overhead_%  shield_own_ms  own_%  summary_ms"
    )
    for task in args.tasks:
        for n in args.envs:
            r = overhead(task, n, args.steps, args.repeats)
            out["overhead"][f"{task}/{n}"] = r
            print(f"{task:<12} {n:<6d} {r['base_ms']:<8.3f} {r['shield_ms']:<12.3f} "
                  f"{r['overhead_pct']:<11.1f} {r['own_ms']:<14.4f} {r['own_pct']:<6.1f} "
                  f"{r['summary_ms']:.4f}")  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

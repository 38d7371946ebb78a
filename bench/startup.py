"""Wall time of a whole ``opsrl train`` process: the jax trainer cold and warm, and sb3.

Each figure is one ``opsrl train --task T --trainer R --timesteps N`` run in its own
subprocess (console script, ``--no-progress``, a fresh ``--out``), timed from start to exit:
imports, IC pool, shield, compilation or cache loading, training and the run directory's
outputs. ``cold``: a fresh JAX persistent cache (``OPSRL_JAX_CACHE``) and a fresh numba cache
(``NUMBA_CACHE_DIR``) per run, as on a fresh install; ``warm``: both caches filled by an earlier
(unmeasured) run. stable-baselines3 has no compile step (``sb3``). The process's CPU seconds
(user + system, all threads; steadier than wall time on a loaded machine) and the training's
own seconds (results.json ``wall_s``, and ``timing.compile_s`` for jax) are recorded beside,
so the start-up overhead is ``wall - train - compile``. Load (``os.getloadavg``) is recorded
with every run: on a shared machine compare figures of one invocation only.

    python bench/startup.py [--tasks stationkeep,leo] [--timesteps 1000000] [--repeats 3]
        [--modes cold,warm,sb3] [--sb3-repeats 3] [--out bench/results/startup.json]

Prints a table of medians and writes the JSON (machine: lscpu model and AVX-512 or not, date,
commands, every run's figures).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

OPSRL = str(Path(sys.executable).with_name("opsrl"))


def machine() -> dict[str, Any]:
    """CPU model, core count and the vector ISA (AVX2 / AVX-512) from lscpu."""
    text = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
    info = dict(line.split(":", 1) for line in text.splitlines() if ":" in line)
    flags = info.get("Flags", "").split()
    return {
        "model": info.get("Model name", "").strip(),
        "cpus": os.cpu_count(),
        "avx2": "avx2" in flags,
        "avx512f": "avx512f" in flags,
    }


def command(task: str, trainer: str, timesteps: int, out: Path) -> list[str]:
    return [OPSRL, "train", "--task", task, "--trainer", trainer, "--timesteps",
            str(timesteps), "--out", str(out), "--force", "--no-progress"]  # fmt: skip


def run_once(cmd: list[str], env: dict[str, str], out: Path) -> dict[str, Any]:
    """One timed process; its training and compile seconds from results.json."""
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    res = json.loads((out / "results.json").read_text())
    return {
        "wall_s": wall,
        "cpu_s": cpu,  # the process's user + system CPU, all threads
        "train_s": res["wall_s"],
        "compile_s": (res.get("timing") or {}).get("compile_s"),
        "load_1min_before": load,
        "load_1min_after": os.getloadavg()[0],
    }


def measure(task: str, mode: str, args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    """``repeats`` runs of one task in one mode (cold: fresh caches each; warm: one filler)."""
    trainer = "sb3" if mode == "sb3" else "jax"
    out = tmp / f"{task}-{mode}"
    cmd = command(task, trainer, args.timesteps, out)
    env = dict(os.environ)
    warm_jax, warm_numba = tmp / "jax-warm", tmp / "numba-warm"
    if mode == "warm":
        env.update(OPSRL_JAX_CACHE=str(warm_jax), NUMBA_CACHE_DIR=str(warm_numba))
        run_once(cmd, env, out)  # fills both caches, not measured
    runs = []
    for k in range(args.sb3_repeats if mode == "sb3" else args.repeats):
        if mode == "cold":
            jc, nc = tmp / f"jax-cold-{task}-{k}", tmp / f"numba-cold-{task}-{k}"
            env.update(OPSRL_JAX_CACHE=str(jc), NUMBA_CACHE_DIR=str(nc))
        runs.append(run_once(cmd, env, out))
        if mode == "cold":
            shutil.rmtree(jc, ignore_errors=True)
            shutil.rmtree(nc, ignore_errors=True)
        r = runs[-1]
        print(f"  {task:12s} {mode:5s} run {k}: {r['wall_s']:7.1f} s wall "
              f"({r['cpu_s']:.1f} CPU s), train {r['train_s']:6.1f} s, "
              f"compile {r['compile_s'] or 0:5.1f} s, "
              f"load {r['load_1min_before']:.1f}", flush=True)  # fmt: skip
    med = {f: statistics.median(r[f] or 0.0 for r in runs) for f in ("wall_s", "cpu_s", "train_s")}
    med["compile_s"] = statistics.median(r["compile_s"] or 0.0 for r in runs)
    return {"task": task, "mode": mode, "command": " ".join(cmd[1:]), "runs": runs,
            "median": med}  # fmt: skip


def write(args: argparse.Namespace, rows: list[dict[str, Any]]) -> None:
    """The JSON document (machine, date, timesteps, the env's ISA settings, rows) to --out."""
    doc = {
        "machine": machine(),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "timesteps": args.timesteps,
        "env": {
            k: os.environ[k]
            for k in ("XLA_FLAGS", "OPSRL_XLA_CPU_MAX_ISA", "MKL_CBWR")
            if k in os.environ
        },
        "load_1min_end": os.getloadavg()[0],
        "rows": rows,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2) + "\n")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", default="stationkeep,leo")
    ap.add_argument("--modes", default="cold,warm,sb3")
    ap.add_argument("--timesteps", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sb3-repeats", type=int, default=3)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "startup.json"))
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="opsrl-startup-") as d:
        for task in args.tasks.split(","):
            for mode in args.modes.split(","):
                rows.append(measure(task, mode, args, Path(d)))
                write(args, rows)  # after every row: an interrupted bench keeps its rows
    print(f"\n{'task':12s} {'mode':5s} {'n':>2s} {'wall s':>8s} {'CPU s':>7s} {'train s':>8s} "
          f"{'compile s':>9s} {'overhead s':>10s} {'sb3/this':>8s} {'CPU ratio':>9s}")  # fmt: skip
    sb3 = {r["task"]: r["median"] for r in rows if r["mode"] == "sb3"}
    for r in rows:
        m = r["median"]
        over = m["wall_s"] - m["train_s"] - m["compile_s"]
        b = sb3.get(r["task"])
        ratio = f"{b['wall_s'] / m['wall_s']:8.2f} {b['cpu_s'] / m['cpu_s']:9.2f}" if b else ""
        print(f"{r['task']:12s} {r['mode']:5s} {len(r['runs']):2d} {m['wall_s']:8.1f} "
              f"{m['cpu_s']:7.1f} {m['train_s']:8.1f} {m['compile_s']:9.1f} {over:10.1f} "
              f"{ratio}")  # fmt: skip
    print(f"-> {args.out}")


if __name__ == "__main__":
    main()

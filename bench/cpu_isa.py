"""What capping the CPU's instruction set costs the trainers, and whether the cap is honoured.

jax trainer (``opsrl train --trainer jax``): the CLI's default (XLA:CPU capped at AVX2,
``opsrl.cli.XLA_CPU_MAX_ISA_DEFAULT``) against no cap (``OPSRL_XLA_CPU_MAX_ISA=""``: XLA's
own choice, AVX-512 where the CPU has it), run alternately ``--repeats`` times per task, plus
one run with the user's explicit ``XLA_FLAGS=--xla_cpu_max_isa=AVX2``. stable-baselines3
(``--trainer sb3``): default against ``MKL_CBWR=AVX2`` (MKL's conditional numerical
reproducibility), alternately. Each run is its own ``opsrl train`` process; the figures are
results.json's env steps/s and training CPU seconds (all threads) and the SHA-256 of the
trained policy file, so "same bits" means the same trained parameters (jax's safetensors file;
stable-baselines3's zip also stores the time it was written, so its hash differs per run),
and each process's CPU seconds (user + system, all threads; the steadier figure under load).

    python bench/cpu_isa.py [--tasks stationkeep,leo] [--timesteps 300000] [--repeats 3]
        [--sb3-timesteps 30000] [--out bench/results/cpu_isa.json]
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))
from startup import OPSRL, machine

JAX_VARIANTS = {
    "cli default (AVX2 cap)": {},
    "no cap": {"OPSRL_XLA_CPU_MAX_ISA": ""},
    "XLA_FLAGS=--xla_cpu_max_isa=AVX2": {"XLA_FLAGS": "--xla_cpu_max_isa=AVX2"},
}
SB3_VARIANTS = {"default": {}, "MKL_CBWR=AVX2": {"MKL_CBWR": "AVX2"}}


def train(task: str, trainer: str, timesteps: int, extra: dict[str, str], out: Path) -> Any:
    env = {k: v for k, v in os.environ.items()
           if k not in ("XLA_FLAGS", "OPSRL_XLA_CPU_MAX_ISA", "MKL_CBWR")}  # fmt: skip
    env.update(extra)
    cmd = [OPSRL, "train", "--task", task, "--trainer", trainer, "--timesteps", str(timesteps),
           "--out", str(out), "--force", "--no-progress"]  # fmt: skip
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr[-3000:]}")
    res = json.loads((out / "results.json").read_text())
    policy = out / res["members"][0]["policy"]
    cpu = (res.get("timing") or {}).get("cpu_s")
    return {
        "rate": res["env_steps_per_s"], "train_wall_s": res["wall_s"], "cpu_s": cpu,
        "process_cpu_s": after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime,
        "policy_sha256": hashlib.sha256(policy.read_bytes()).hexdigest(), "load_1min": load,
    }  # fmt: skip


def series(task: str, trainer: str, timesteps: int, variants: dict[str, dict[str, str]],
           repeats: dict[str, int], tmp: Path) -> dict[str, list[dict[str, Any]]]:  # fmt: skip
    runs: dict[str, list[dict[str, Any]]] = {v: [] for v in variants}
    for k in range(max(repeats.values())):
        for name, extra in variants.items():
            if k < repeats[name]:
                r = train(task, trainer, timesteps, extra, tmp / f"{task}-{trainer}")
                runs[name].append(r)
                print(f"  {task:12s} {trainer:3s} {name:34s} {r['rate']:9,.0f} steps/s "
                      f"cpu {r['cpu_s'] or 0:6.1f} s (process {r['process_cpu_s']:5.1f} s)  "
                      f"{r['policy_sha256'][:12]}  "
                      f"load {r['load_1min']:.1f}", flush=True)  # fmt: skip
    return runs


def summary(runs: dict[str, list[dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    out = {}
    for name, rs in runs.items():
        out[name] = {
            "median_rate": statistics.median(r["rate"] for r in rs),
            "median_train_wall_s": statistics.median(r["train_wall_s"] for r in rs),
            "median_cpu_s": statistics.median(r["cpu_s"] or 0.0 for r in rs),
            "median_process_cpu_s": statistics.median(r["process_cpu_s"] for r in rs),
            "policies": sorted({r["policy_sha256"] for r in rs}),
        }
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", default="stationkeep,leo")
    ap.add_argument("--timesteps", type=int, default=300_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sb3-timesteps", type=int, default=30_000)
    ap.add_argument("--skip", default="", help="jax,sb3: parts not to run")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "cpu_isa.json"))
    args = ap.parse_args(argv)
    doc: dict[str, Any] = {
        "machine": machine(),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "jax_timesteps": args.timesteps, "sb3_timesteps": args.sb3_timesteps, "rows": [],
    }  # fmt: skip
    reps = {"cli default (AVX2 cap)": args.repeats, "no cap": args.repeats}
    reps["XLA_FLAGS=--xla_cpu_max_isa=AVX2"] = 1
    sb3_reps = dict.fromkeys(SB3_VARIANTS, args.repeats)
    with tempfile.TemporaryDirectory(prefix="opsrl-isa-") as d:
        for task in args.tasks.split(","):
            for trainer, variants, steps, rep in (
                ("jax", JAX_VARIANTS, args.timesteps, reps),
                ("sb3", SB3_VARIANTS, args.sb3_timesteps, sb3_reps),
            ):  # fmt: skip
                if trainer in args.skip.split(","):
                    continue
                runs = series(task, trainer, steps, variants, rep, Path(d))
                doc["rows"].append({"task": task, "trainer": trainer, "timesteps": steps,
                                    "runs": runs, "summary": summary(runs)})  # fmt: skip
    print()
    for row in doc["rows"]:
        base = next(iter(row["summary"].values()))["median_rate"]
        for name, s in row["summary"].items():
            print(f"{row['task']:12s} {row['trainer']:3s} {name:34s} median "
                  f"{s['median_rate']:9,.0f} steps/s ({s['median_rate'] / base - 1:+.1%} vs "
                  f"first), cpu {s['median_cpu_s']:.1f} s, "
                  f"process {s['median_process_cpu_s']:.1f} s  "
                  f"policies {[p[:12] for p in s['policies']]}")  # fmt: skip
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"-> {out}")


if __name__ == "__main__":
    main()

"""The jitted JAX PPO trainer against stable-baselines3: throughput, wall time and parity.

Same task, network, TrainConfig (Table 3 baseline: 24 envs, n_steps 64, 4 minibatches,
4 epochs, (64, 64)) and seeds for both trainers; the SB3 baseline always runs in the same
invocation, so the ratio is meaningful on a shared machine even where absolute rates are not.
Load (``os.getloadavg``) is printed with every figure.

    python bench/jax_ppo_throughput.py throughput [--task stationkeep|leo] [--backend numba|jax]
        [--timesteps 150000] [--seeds 1] [--repeats 3] [--kernel-call ffi|callback]
    python bench/jax_ppo_throughput.py parity [--task stationkeep] [--timesteps 300000]
        [--seeds 5] [--shield] [--sb3-parity-timesteps 1000000]

``throughput``: env steps/s including learning (all seeds together), compile time and the
training's process CPU time per seed and update (all threads; steadier than wall time on a
loaded machine), each of ``--repeats`` runs; SB3 over ``--sb3-timesteps`` after a warm-up.
LEO with the numba kernel: ``--kernel-call callback`` runs it through ``jax.pure_callback``
instead of the XLA custom call (``opsrl.tasks.leo.ffi``), and ``--kernel-call both`` runs the
two alternately (the A/B of README's LEO row). ``parity``: trains ``--seeds`` SB3 runs one
after another and one vectorised jax run of the same seeds (each seed of which trains exactly
as it would alone), then evaluates every policy deterministically on 100 random ICs (seeds
1000-1099): mean reward per seed, mean and sigma across seeds, and wall times (jax: compile +
training).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from opsrl.agents import jax_ppo
from opsrl.agents import ppo as sb3_ppo
from opsrl.agents.evaluate import evaluate
from opsrl.agents.policy import SB3Policy
from opsrl.config import TrainConfig


def _load() -> str:
    return "load {:.1f}/{:.1f}/{:.1f}".format(*os.getloadavg())


def _cfg(args: argparse.Namespace, timesteps: int, trainer: str, seed: int = 0) -> TrainConfig:
    return TrainConfig(
        task=args.task,
        timesteps=timesteps,
        seed=seed,
        backend=args.backend,
        shield=args.shield,
        trainer=trainer,
        checkpoint_every=0,
    )


def sb3_rate(args: argparse.Namespace, timesteps: int, seed: int) -> float:
    with tempfile.TemporaryDirectory() as d:
        cfg = _cfg(args, timesteps, "sb3", seed).replace(
            backend=None if args.task == "leo" else args.backend
        )
        res = sb3_ppo.train(cfg, Path(d) / "run", progress=False)
    return float(res["env_steps_per_s"])


def jax_rate(args: argparse.Namespace, timesteps: int, seeds: list[int]) -> dict[str, float]:
    """Env steps/s (all members), compile s, and CPU ms (all threads) per member update."""
    from opsrl.tasks.leo import functional as leo_functional

    leo_functional.LEO_KERNEL_CALL = args.kernel_call
    cfg = _cfg(args, timesteps, "jax")
    with tempfile.TemporaryDirectory() as d:
        res = jax_ppo.train(cfg, Path(d) / "run", seeds=seeds, progress=False)
    updates = res["num_timesteps"] / (cfg.n_envs * cfg.n_steps) * len(seeds)
    return {"rate": float(res["env_steps_per_s"]), "compile_s": float(res["compile_s"]),
            "cpu_ms_per_update": 1e3 * float(res["cpu_s"]) / updates}  # fmt: skip


def _subprocess(argv: list[str]) -> dict[str, Any]:
    """One measurement in a fresh process (a trainer never shares a process with the other:
    torch and XLA thread pools in one process slowed the jax trainer by up to 40 % here)."""
    out = subprocess.run(
        [sys.executable, __file__, *argv], check=True, capture_output=True, text=True
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def throughput(args: argparse.Namespace) -> None:
    common = ["--task", args.task, *(["--backend", args.backend] if args.backend else [])]
    common += ["--shield"] if args.shield else []
    calls = ("ffi", "callback") if args.kernel_call == "both" else (args.kernel_call,)
    for r in range(args.repeats):
        rates = {}
        for call in calls:
            j = _subprocess(
                ["_jax", *common, "--timesteps", str(args.timesteps), "--seeds", str(args.seeds),
                 "--kernel-call", call]
            )  # fmt: skip
            rates[call] = (j["rate"], j["compile_s"], j["cpu_ms_per_update"], _load())
        sr = _subprocess(
            ["_sb3", *common, "--timesteps", str(args.sb3_timesteps), "--seed", str(r)]
        )["rate"]
        for call, (jr, comp, cpu, load) in rates.items():
            kind = f", kernel by {call}" if args.task == "leo" and args.backend != "jax" else ""
            print(
                f"[{load}] {args.task} ({args.backend or 'default'}{kind}) seeds={args.seeds}: "
                f"jax {jr:,.0f} env steps/s (compile {comp:.1f} s, {cpu:.2f} CPU ms per seed "
                f"and update), sb3 {sr:,.0f}: ratio {jr / sr:.2f}",
                flush=True,
            )


def _eval(policy: object, args: argparse.Namespace, cfg: TrainConfig) -> float:
    lam = cfg.shield_lambda if cfg.shield else None
    shield = jax_ppo.default_shield(cfg.task, lam) if lam is not None else None
    res = evaluate(
        policy,  # type: ignore[arg-type]
        cfg.task,
        episodes=100,
        ic="random",
        obs_model=cfg.obs_model,
        seed=1000,
        backend=None if cfg.task == "leo" else cfg.backend,
        shield=shield,
    )
    return res.mean


def jax_parity(args: argparse.Namespace) -> dict[str, object]:
    seeds = list(range(args.seeds))
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = jax_ppo.train(
            _cfg(args, args.timesteps, "jax"), Path(d) / "jax", seeds=seeds, progress=False
        )
        wall = time.perf_counter() - t0
        scores = []
        for s in seeds:
            cfg, pol = jax_ppo.load_run(Path(d) / "jax" / (f"seed_{s}" if len(seeds) > 1 else ""))
            scores.append(_eval(pol, args, cfg))
    return {"wall": wall, "compile_s": res["compile_s"], "rate": res["env_steps_per_s"],
            "scores": scores}  # fmt: skip


def sb3_parity(args: argparse.Namespace) -> dict[str, object]:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        cfg = _cfg(args, args.timesteps, "sb3", args.seed)
        sb3_ppo.train(cfg, Path(d) / "sb3", progress=False)
        wall = time.perf_counter() - t0
        _, model = sb3_ppo.load_run(Path(d) / "sb3")
        return {"wall": wall, "scores": [_eval(SB3Policy(model), args, cfg)]}


def parity(args: argparse.Namespace) -> None:
    common = ["--task", args.task, *(["--backend", args.backend] if args.backend else [])]
    common += [*(["--shield"] if args.shield else []), "--timesteps", str(args.timesteps)]
    j = _subprocess(["_jaxparity", *common, "--seeds", str(args.seeds)])
    js = np.asarray(j["scores"])
    print(
        f"[{_load()}] jax {args.seeds} seeds x {args.timesteps}: {j['wall']:.1f} s "
        f"(compile {j['compile_s']:.1f} s, {j['rate']:,.0f} steps/s); rewards "
        f"{np.round(js, 4).tolist()} mean {js.mean():.4f} sigma {js.std():.4f}",
        flush=True,
    )
    walls, scores = [], []
    if args.sb3_parity_timesteps:  # e.g. SB3 at 1M decisions against jax at 300k
        common[common.index("--timesteps") + 1] = str(args.sb3_parity_timesteps)
    for s in range(args.seeds):
        r = _subprocess(["_sb3parity", *common, "--seed", str(s)])
        walls.append(r["wall"])
        scores.append(r["scores"][0])
        print(f"[{_load()}] sb3 seed {s}: {walls[-1]:.1f} s, reward {scores[-1]:.4f}", flush=True)
    ss = np.asarray(scores)
    print(
        f"sb3 {args.seeds} sequential runs: {sum(walls):.1f} s "
        f"(median {statistics.median(walls):.1f} s each), rewards mean {ss.mean():.4f} "
        f"sigma {ss.std():.4f}; wall ratio sb3/jax "
        f"{sum(walls) / j['wall']:.2f}x; |mean diff| {abs(js.mean() - ss.mean()):.4f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "what", choices=("throughput", "parity", "_jax", "_sb3", "_jaxparity", "_sb3parity")
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--task", default="stationkeep")
    ap.add_argument("--backend", default=None, help="leo: numba (callback) | jax")
    ap.add_argument("--timesteps", type=int, default=150_000)
    ap.add_argument("--sb3-timesteps", type=int, default=30_720)
    ap.add_argument("--sb3-parity-timesteps", type=int, default=None)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--shield", action="store_true")
    ap.add_argument(
        "--kernel-call",
        default="ffi",
        choices=("ffi", "callback", "both"),
        help="leo, numba kernel: XLA custom call | jax.pure_callback | both alternately",
    )
    args = ap.parse_args()
    if args.what == "_jax":
        print(json.dumps(jax_rate(args, args.timesteps, list(range(args.seeds)))))
    elif args.what == "_sb3":
        sb3_rate(args, 3072, args.seed)  # warm-up: numba / JAX caches, torch init
        print(json.dumps({"rate": sb3_rate(args, args.timesteps, args.seed)}))
    elif args.what == "_jaxparity":
        print(json.dumps(jax_parity(args)))
    elif args.what == "_sb3parity":
        print(json.dumps(sb3_parity(args)))
    else:
        throughput(args) if args.what == "throughput" else parity(args)


if __name__ == "__main__":
    main()

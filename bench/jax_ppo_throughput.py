"""The jitted JAX PPO trainer against stable-baselines3: throughput, wall time and parity.

Same task, network, TrainConfig (Table 3 baseline: 24 envs, n_steps 64, 4 minibatches,
4 epochs, (64, 64)) and seeds for both trainers; the SB3 baseline always runs in the same
invocation, so the ratio is meaningful on a shared machine even where absolute rates are not.
Load (``os.getloadavg``) is printed with every figure.

    python bench/jax_ppo_throughput.py throughput [--task stationkeep|leo] [--backend numba|jax]
        [--timesteps 150000] [--seeds 1] [--repeats 3]
    python bench/jax_ppo_throughput.py parity [--task stationkeep] [--timesteps 300000]
        [--seeds 5] [--shield]

``throughput``: env steps/s including learning (all seeds together) and compile time,
medians of ``--repeats``; SB3 over ``--sb3-timesteps`` after a warm-up. ``parity``: trains
``--seeds`` SB3 runs one after another and one vectorised jax run of the same seeds, then
evaluates every policy deterministically on 100 random ICs (seeds 1000-1099): mean reward per
seed, mean and sigma across seeds, and wall times (jax: compile + training).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from opsrl.agents import jax_ppo
from opsrl.agents import ppo as sb3_ppo
from opsrl.agents.evaluate import evaluate
from opsrl.agents.policy import SB3Policy
from opsrl.config import TrainConfig


def _load() -> str:
    return "load %.1f/%.1f/%.1f" % os.getloadavg()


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


def jax_rate(args: argparse.Namespace, timesteps: int, seeds: list[int]) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as d:
        res = jax_ppo.train(
            _cfg(args, timesteps, "jax"), Path(d) / "run", seeds=seeds, progress=False
        )
    return float(res["env_steps_per_s"]), float(res["compile_s"])


def throughput(args: argparse.Namespace) -> None:
    seeds = list(range(args.seeds))
    sb3_rate(args, 3072, 0)  # warm-up: numba / JAX caches, torch init
    for r in range(args.repeats):
        jr, comp = jax_rate(args, args.timesteps, seeds)
        sr = sb3_rate(args, args.sb3_timesteps, r)
        print(
            f"[{_load()}] {args.task} ({args.backend or 'default'}) seeds={len(seeds)}: "
            f"jax {jr:,.0f} env steps/s (compile {comp:.1f} s), sb3 {sr:,.0f}: "
            f"ratio {jr / sr:.2f}",
            flush=True,
        )


def _eval(policy: object, args: argparse.Namespace, cfg: TrainConfig) -> float:
    lam = cfg.shield_lambda if cfg.shield else None
    from opsrl.shields.runtime import default_shield

    shield = default_shield(cfg.task, lam) if lam is not None else None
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


def parity(args: argparse.Namespace) -> None:
    seeds = list(range(args.seeds))
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = jax_ppo.train(
            _cfg(args, args.timesteps, "jax"), Path(d) / "jax", seeds=seeds, progress=False
        )
        jax_wall = time.perf_counter() - t0
        jax_scores = []
        for s in seeds:
            run = Path(d) / "jax" / (f"seed_{s}" if len(seeds) > 1 else "")
            cfg, pol = jax_ppo.load_run(run)
            jax_scores.append(_eval(pol, args, cfg))
        print(
            f"[{_load()}] jax {len(seeds)} seeds x {args.timesteps}: {jax_wall:.1f} s "
            f"(compile {res['compile_s']:.1f} s, {res['env_steps_per_s']:,.0f} steps/s); "
            f"rewards {np.round(jax_scores, 4).tolist()} mean {np.mean(jax_scores):.4f} "
            f"sigma {np.std(jax_scores):.4f}",
            flush=True,
        )
        sb3_scores, sb3_walls = [], []
        for s in seeds:
            t0 = time.perf_counter()
            cfg = _cfg(args, args.timesteps, "sb3", s)
            sb3_ppo.train(cfg, Path(d) / f"sb3_{s}", progress=False)
            sb3_walls.append(time.perf_counter() - t0)
            _, model = sb3_ppo.load_run(Path(d) / f"sb3_{s}")
            sb3_scores.append(_eval(SB3Policy(model), args, cfg))
            print(
                f"[{_load()}] sb3 seed {s}: {sb3_walls[-1]:.1f} s, reward {sb3_scores[-1]:.4f}",
                flush=True,
            )
    print(
        f"sb3 {len(seeds)} sequential runs: {sum(sb3_walls):.1f} s, rewards mean "
        f"{np.mean(sb3_scores):.4f} sigma {np.std(sb3_scores):.4f}; jax/sb3 wall ratio "
        f"{sum(sb3_walls) / jax_wall:.2f}x (seed 0 alone: "
        f"{statistics.median(sb3_walls):.1f} s sb3); "
        f"|mean diff| {abs(np.mean(jax_scores) - np.mean(sb3_scores)):.4f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=("throughput", "parity"))
    ap.add_argument("--task", default="stationkeep")
    ap.add_argument("--backend", default=None, help="leo: numba (callback) | jax")
    ap.add_argument("--timesteps", type=int, default=150_000)
    ap.add_argument("--sb3-timesteps", type=int, default=30_720)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--shield", action="store_true")
    args = ap.parse_args()
    throughput(args) if args.what == "throughput" else parity(args)


if __name__ == "__main__":
    main()

"""The ``opsrl`` command line: train, evaluate, demo, shield, calibrate, gap.

Bad input ends with one message naming the field and value and exit code 2; nothing is
written for a run that could not start.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from opsrl.tasks.base import ConfigError, loaded_tasks, task_names

console = Console(stderr=True)


def _train_config(args: argparse.Namespace) -> Any:
    from opsrl.config import TrainConfig, from_dict, load_yaml

    base: dict[str, Any] = {}
    if args.config:
        base = load_yaml(Path(args.config))
    cli = {
        "task": args.task,
        "timesteps": args.timesteps,
        "seed": args.seed,
        "obs_model": args.obs_model,
        "n_envs": args.n_envs,
        "backend": args.backend,
        "shield": True if args.shield else None,
        "shield_lambda": args.shield_lambda,
        "intervention_penalty": args.intervention_penalty,
        "action_masking": True if args.action_masking else None,
        "trainer": args.trainer,
    }
    merged = {**base, **{k: v for k, v in cli.items() if v is not None}}
    return from_dict(merged, source=args.config or "command line") if merged else TrainConfig()


def _seeds(text: str | None) -> list[int] | None:
    """``--seeds 0-4`` / ``0,2,5`` -> [0, 1, 2, 3, 4] / [0, 2, 5]."""
    if text is None:
        return None
    try:
        out: list[int] = []
        for part in text.split(","):
            lo, _, hi = part.partition("-")
            out.extend(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise ConfigError("seeds", text, "expected a range such as 0-4 or a list 0,2,5") from None
    if not out:
        raise ConfigError("seeds", text, "names no seed")
    return out


def cmd_train(args: argparse.Namespace) -> int:
    from opsrl.agents.ppo import load_run, train

    seeds = _seeds(args.seeds)
    if args.resume:
        from opsrl.agents.jax_ppo import is_jax_run

        if is_jax_run(Path(args.resume)):
            raise ConfigError("resume", args.resume, "a --trainer jax run cannot be resumed")
    else:
        cfg = _train_config(args)
        if cfg.trainer == "jax":
            from opsrl.agents import jax_ppo

            if not args.out:
                raise ConfigError("out", None, "--out DIR is required")
            res = jax_ppo.train(
                cfg, Path(args.out), seeds=seeds, force=args.force, progress=not args.no_progress
            )
            console.print(
                f"trained {len(res['seeds'])} seed(s) x {res['num_timesteps']} steps in "
                f"{res['wall_s']:.1f} s + {res['compile_s']:.1f} s compile "
                f"({res['env_steps_per_s']:.0f} env steps/s) -> {args.out}"
            )
            return 0
        if seeds is not None and len(seeds) > 1:
            raise ConfigError("seeds", args.seeds, "several seeds need --trainer jax")
        if seeds:
            args.seed = seeds[0]
    if args.resume:
        cfg, _ = load_run(Path(args.resume))
        if args.timesteps is not None:
            cfg = cfg.replace(timesteps=args.timesteps)
        out = Path(args.resume)
    else:
        if not args.out:
            raise ConfigError("out", None, "--out DIR is required (or --resume DIR)")
        cfg = _train_config(args)
        out = Path(args.out)
    try:
        res = train(
            cfg, out, force=args.force, progress=not args.no_progress, resume=bool(args.resume)
        )
    except KeyboardInterrupt:
        console.print(
            f"[yellow]interrupted: checkpoint saved in {out}; continue with "
            f"`opsrl train --resume {out}`"
        )
        return 130
    console.print(
        f"trained {res['num_timesteps']} steps in {res['wall_s']:.1f} s "
        f"({res['env_steps_per_s']:.0f} env steps/s) -> {out / 'model.zip'}"
    )
    return 0


def _policy_for(args: argparse.Namespace) -> dict[str, Any]:
    """Policy and the environment it runs in, from --run DIR or a named baseline."""
    from opsrl.agents.policy import BASELINES, SB3Policy, baseline_policy
    from opsrl.tasks import DEFAULT_TASK
    from opsrl.tasks.base import get_task

    if args.run:
        from opsrl.agents import jax_ppo

        if jax_ppo.is_jax_run(Path(args.run)):
            cfg, jax_policy = jax_ppo.load_run(Path(args.run))
            return {
                "policy": jax_policy,
                "task": cfg.task,
                "obs_model": cfg.obs_model,
                "backend": args.backend or cfg.backend,
                "task_params": dict(cfg.task_params),
                "lam": cfg.shield_lambda if (cfg.shield or args.shield) else None,
            }
        from opsrl.agents.ppo import load_run

        cfg, model = load_run(Path(args.run))
        name = f"{'shielded ' if cfg.shield else ''}ppo ({args.run})"
        return {
            "policy": SB3Policy(model, name=name),
            "task": cfg.task,
            "obs_model": cfg.obs_model,
            "backend": args.backend or cfg.backend,
            "task_params": dict(cfg.task_params),
            "lam": cfg.shield_lambda if (cfg.shield or args.shield) else None,
        }
    name = args.policy or "random"
    if name not in BASELINES:
        raise ConfigError("policy", name, f"choose one of {list(BASELINES)} or pass --run DIR")
    task = get_task(args.task or DEFAULT_TASK)
    obs_model = args.obs_model or "ldr"
    task.check_obs_model(obs_model)
    policy = baseline_policy(name, task.n_modes, args.seed, task=task.name, obs_model=obs_model)
    return {
        "policy": policy,
        "task": task.name,
        "obs_model": obs_model,
        "backend": args.backend,
        "task_params": {},
        "lam": 1.0 if args.shield else None,
    }


def cmd_evaluate(args: argparse.Namespace) -> int:
    from opsrl.agents.evaluate import evaluate

    if args.episodes < 1:
        raise ConfigError("episodes", args.episodes, "must be >= 1")
    if args.ic not in ("demo", "random"):
        raise ConfigError("ic", args.ic, "must be 'demo' or 'random'")
    spec = _policy_for(args)
    shield = None
    if spec["lam"] is not None:
        from opsrl.shields.runtime import default_shield

        shield = default_shield(spec["task"], spec["lam"])
    res = evaluate(
        spec["policy"],
        spec["task"],
        episodes=args.episodes,
        ic=args.ic,
        obs_model=spec["obs_model"],
        seed=args.seed,
        backend=spec["backend"],
        task_params=spec["task_params"],
        shield=shield,
    )
    print_results([res])
    if args.json:
        Path(args.json).write_text(json.dumps(res.to_dict(), indent=2))
    return 0


def print_results(results: list[Any]) -> None:
    table = Table(title="episode reward over evaluation episodes (mean +/- 1 sigma)")
    for col in ("policy", "task", "IC", "episodes", "reward", "failure rate"):
        table.add_column(col)
    for r in results:
        table.add_row(
            r.policy,
            r.task,
            r.ic,
            str(len(r.returns)),
            f"{r.mean:.4f} +/- {r.std:.4f}",
            f"{r.failure_rate:.0%}",
        )
    Console(width=max(120, shutil.get_terminal_size().columns)).print(table)


def cmd_demo(args: argparse.Namespace) -> int:
    from opsrl.agents.evaluate import evaluate
    from opsrl.agents.policy import SB3Policy, baseline_policy
    from opsrl.agents.ppo import train
    from opsrl.config import TrainConfig

    out = Path(args.out)
    cfg = TrainConfig(task="stationkeep", timesteps=args.timesteps, seed=args.seed)
    console.print(
        f"[bold]opsrl demo[/]: PPO on Mars stationkeeping, {cfg.timesteps} decisions, "
        f"{cfg.n_envs} batched environments -> {out}"
    )
    train(cfg, out, force=True, progress=not args.no_progress)
    from stable_baselines3 import PPO

    model = PPO.load(out / "model.zip", device="cpu")
    results = []
    for ic in ("demo", "random"):
        for pol in (
            SB3Policy(model),
            baseline_policy("heuristic", 3),
            baseline_policy("random", 3, args.seed),
            baseline_policy("always-science", 3),
        ):
            results.append(evaluate(pol, "stationkeep", episodes=100, ic=ic, seed=1000))
    print_results(results)
    (out / "demo_results.json").write_text(json.dumps([r.to_dict() for r in results], indent=2))
    return 0


def _task_tool(tool: str) -> Any:
    """Run ``tool`` of the named task (``Task.tools``), e.g. ``opsrl calibrate leo``."""

    def run(args: argparse.Namespace) -> int:
        from opsrl.tasks.base import get_task, load_object

        task = get_task(args.task)
        if tool not in task.tools:
            having = [t.name for t in loaded_tasks() if tool in t.tools]
            raise ConfigError("task", args.task, f"has no {tool!r} tool; tasks with one: {having}")
        return int(load_object(task.tools[tool].target)(args.rest))

    return run


def _task_help() -> str:
    return f"registered task: {', '.join(task_names())}"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="opsrl", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)

    t = sub.add_parser("train", help="train PPO (paper Table 3 baseline), optionally shielded")
    t.add_argument("--task", help=_task_help())
    t.add_argument("--timesteps", type=int)
    t.add_argument("--seed", type=int)
    t.add_argument("--obs-model", dest="obs_model")
    t.add_argument("--n-envs", dest="n_envs", type=int)
    t.add_argument("--backend", help="task backend (leo: surrogate | basilisk)")
    t.add_argument(
        "--shield",
        action="store_true",
        help="shielded PPO: train behind the task's post-posed shield (S-DRL)",
    )
    t.add_argument("--shield-lambda", dest="shield_lambda", type=float)
    t.add_argument("--intervention-penalty", dest="intervention_penalty", type=float)
    t.add_argument(
        "--action-masking",
        dest="action_masking",
        action="store_true",
        help="preemptive shield via sb3-contrib MaskablePPO (needs --shield)",
    )
    t.add_argument("--trainer", help="sb3 (stable-baselines3, default) | jax (jitted PPO)")
    t.add_argument("--seeds", help="jax trainer: seeds trained as one program, e.g. 0-4")
    t.add_argument("--config", help="YAML file of TrainConfig fields")
    t.add_argument("--out")
    t.add_argument("--resume", metavar="DIR")
    t.add_argument("--force", action="store_true", help="replace an existing run directory")
    t.add_argument("--no-progress", action="store_true")
    t.set_defaults(func=cmd_train)

    e = sub.add_parser("evaluate", help="evaluate a run or a baseline policy")
    e.add_argument("--run")
    e.add_argument("--policy", help="baseline: random | always-science | heuristic")
    e.add_argument("--task", help=_task_help())
    e.add_argument("--obs-model", dest="obs_model")
    e.add_argument("--backend", help="task backend (e.g. evaluate a surrogate run on basilisk)")
    e.add_argument("--episodes", type=int, default=100)
    e.add_argument("--ic", default="random")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument(
        "--shield",
        action="store_true",
        help="run behind the task's shield (runs trained with --shield always are)",
    )
    e.add_argument("--json", help="also write the results here")
    e.set_defaults(func=cmd_evaluate)

    d = sub.add_parser("demo", help="train and evaluate PPO on stationkeeping, print the table")
    d.add_argument("--out", default="runs/demo")
    d.add_argument("--timesteps", type=int, default=1_000_000)
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--no-progress", action="store_true")
    d.set_defaults(func=cmd_demo)

    import importlib.util

    if importlib.util.find_spec("opsrl.shields.cli") is not None:
        importlib.import_module("opsrl.shields.cli").add_parser(sub)

    tools: dict[str, list[Any]] = {}
    for task in loaded_tasks():
        for name, tool in task.tools.items():
            tools.setdefault(name, []).append((task.name, tool.help))
    for name, offers in tools.items():
        if name in sub.choices:  # a plugin's tool may not shadow a command
            console.print(f"[yellow]ignoring tool {name!r} of {[t for t, _ in offers]}")
            continue
        c = sub.add_parser(name, help=offers[0][1] or f"the {name} tool of a task")
        c.add_argument("task", help=" | ".join(t for t, _ in offers))
        c.add_argument("rest", nargs=argparse.REMAINDER, help="options of the tool (--help)")
        c.set_defaults(func=_task_tool(name))
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ConfigError as e:
        print(f"opsrl: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

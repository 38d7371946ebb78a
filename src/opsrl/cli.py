"""The ``opsrl`` command line: train, evaluate, demo, shield, calibrate, gap, plan, export.

Bad input ends with one message naming the field and value and exit code 2; nothing is
written for a run that could not start.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import shutil
import signal
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from opsrl.tasks.base import EVAL_SEED, ConfigError, loaded_tasks, task_names


@functools.cache
def _console() -> Any:
    from rich.console import Console

    return Console(stderr=True)


def _say(msg: str) -> None:
    _console().print(msg, highlight=False, soft_wrap=True)


def _cli_fields(args: argparse.Namespace) -> dict[str, Any]:
    """TrainConfig fields given on the command line (None: not given)."""
    return {
        "task": args.task,
        "timesteps": args.timesteps,
        "seed": args.seed,
        "obs_model": args.obs_model,
        "n_envs": args.n_envs,
        "backend": args.backend,
        "shield": True if (args.shield or args.shield_file) else None,
        "shield_file": str(Path(args.shield_file).resolve()) if args.shield_file else None,
        "shield_lambda": args.shield_lambda,
        "intervention_penalty": args.intervention_penalty,
        "action_masking": True if args.action_masking else None,
        "task_params": _task_params(args) or None,
        "trainer": args.trainer,
    }


def _task_params(args: argparse.Namespace) -> dict[str, Any]:
    """``--param NAME=VALUE`` overrides (repeatable), typed like the task's parameters."""
    if not getattr(args, "param", None):
        return {}
    from opsrl.tasks import DEFAULT_TASK
    from opsrl.tasks.base import get_task, parse_param

    task = args.task
    run = getattr(args, "run", None) or getattr(args, "resume", None)
    if task is None and run:
        from opsrl.agents import rundir
        from opsrl.config import load_yaml

        task = load_yaml(Path(run) / rundir.CONFIG).get("task")
    base = _config_file(args) if getattr(args, "config", None) else {}
    task = task or base.get("task")
    ptype = get_task(task or DEFAULT_TASK).params_type
    return {**(base.get("task_params") or {}), **dict(parse_param(p, ptype) for p in args.param)}


def _config_file(args: argparse.Namespace) -> dict[str, Any]:
    from opsrl.config import load_yaml

    if not args.config:
        return {}
    base = load_yaml(Path(args.config))
    if not base:
        _say(f"[yellow]{args.config} is empty: using the default configuration")
    return base


def _train_config(args: argparse.Namespace) -> Any:
    from opsrl.config import TrainConfig, from_dict

    base = _config_file(args)
    cli = _cli_fields(args)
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


def _grid(items: list[str] | None) -> dict[str, list[float]] | None:
    """``--grid ent_coef=0,0.1 --grid gamma=0.9,0.99`` -> {"ent_coef": [0.0, 0.1], ...}."""
    if not items:
        return None
    out: dict[str, list[float]] = {}
    for item in items:
        name, eq, values = item.partition("=")
        try:
            if not eq or not name or name in out:
                raise ValueError
            out[name] = [float(v) for v in values.split(",")]
        except ValueError:
            raise ConfigError(
                "grid", item, "expected NAME=V1,V2,... once per name, e.g. ent_coef=0,0.1"
            ) from None
    return out


XLA_THREADS_DEFAULT = "1"
"""``OPSRL_XLA_CPU_THREADS`` for ``train --trainer jax`` and ``study`` unless the user set it.

Measured on this 2-core machine, idle (2026-12-20, ``bench/jax_ppo_throughput.py throughput
--timesteps 150000 --repeats 3``, medians): stationkeeping 152,407 env steps/s with XLA's own
pool (two threads) vs 204,216 with one; LEO 137,375 vs 143,684. A study's workers are one
process per core, so one thread each also avoids oversubscription.
"""


def _one_xla_thread_default() -> None:
    """Start XLA:CPU with :data:`XLA_THREADS_DEFAULT` threads unless OPSRL_XLA_CPU_THREADS is set.

    Effective only before the process first uses jax (:func:`opsrl.xp.jax_numpy`); inherited
    by a study's worker processes.
    """
    os.environ.setdefault("OPSRL_XLA_CPU_THREADS", XLA_THREADS_DEFAULT)


XLA_CPU_MAX_ISA_DEFAULT = "AVX2"
"""The vector ISA XLA:CPU may use (``--xla_cpu_max_isa``) unless OPSRL_XLA_CPU_MAX_ISA is set.

XLA:CPU generates code for the CPU it runs on, and its float results depend on the vector
width it picks: on an AVX-512 machine (AMD EPYC here) one LEO seed of 300,000 jax-trainer
decisions trained three different policies with no cap, with ``--xla_cpu_max_isa=AVX2`` and
with ``SSE4_2``. Capped at AVX2, an AVX-512 machine and an AVX2 machine run the same XLA code
(README, "Which numbers are the same on every CPU"); the cost is measured there.
"""


def _xla_cpu_isa_default() -> None:
    """Cap XLA:CPU's ISA at :data:`XLA_CPU_MAX_ISA_DEFAULT` (``OPSRL_XLA_CPU_MAX_ISA``).

    Appends ``--xla_cpu_max_isa=<ISA>`` to ``XLA_FLAGS`` unless the user's ``XLA_FLAGS``
    already names ``--xla_cpu_max_isa`` (theirs wins) or ``OPSRL_XLA_CPU_MAX_ISA`` is set to
    the empty string (no cap: XLA's own choice). Effective only before the process first
    starts XLA (:func:`opsrl.xp.jax_numpy`), so nothing is changed where this process has
    started it already (``main()`` called in-process): its child processes then run the same
    XLA code as it does. Inherited by a study's worker processes. The value is XLA's
    (SSE4_2, AVX, AVX2, AVX512, AVX512_VNNI, AVX512_BF16, AVX512_FP16...).
    """
    isa = os.environ.get("OPSRL_XLA_CPU_MAX_ISA", XLA_CPU_MAX_ISA_DEFAULT).strip()
    flags = os.environ.get("XLA_FLAGS", "")
    if not isa or "--xla_cpu_max_isa" in flags or _xla_started():
        return
    os.environ["XLA_FLAGS"] = f"{flags} --xla_cpu_max_isa={isa}".strip()


MKL_CBWR_DEFAULT = "AVX2"
"""``MKL_CBWR`` (MKL's conditional numerical reproducibility branch) unless the user set it.

torch's MKL picks its float kernels per CPU; pinned to the AVX2 branch, an AVX-512 machine
computes stable-baselines3's matrix products as an AVX2 machine does (oneDNN and ATen's own
kernels still choose per CPU; README, "Which numbers are the same on every CPU").
"""


def _mkl_cbwr_default() -> None:
    """Set ``MKL_CBWR`` to :data:`MKL_CBWR_DEFAULT` unless set (``MKL_CBWR=AUTO``: MKL's own).

    MKL reads it when torch loads it, so nothing is changed once this process imported torch.
    """
    if "torch" not in sys.modules:
        os.environ.setdefault("MKL_CBWR", MKL_CBWR_DEFAULT)


def _xla_started() -> bool:
    """Whether this process has started a jax backend (XLA_FLAGS were read then)."""
    bridge = sys.modules.get("jax._src.xla_bridge")
    return bool(bridge is not None and getattr(bridge, "_backends", None))


def _resume_config(args: argparse.Namespace) -> Any:
    """The stored config of ``--resume DIR`` with a new ``--timesteps``.

    Raises a ConfigError naming every other requested field that differs from the stored one.
    """
    from opsrl.agents import rundir
    from opsrl.config import from_dict, load_yaml

    run = Path(args.resume)
    if args.force:
        raise ConfigError("force", True, "--resume continues a run; --force would replace it")
    if args.out and Path(args.out).absolute() != run.absolute():
        raise ConfigError("out", args.out, f"--resume writes into {run}; drop --out")
    if not rundir.is_run_dir(run):
        raise ConfigError(
            "resume", str(run), f"not an opsrl run directory (no {rundir.STATUS} marker)"
        )
    path = run / rundir.CONFIG
    if not path.exists():
        raise ConfigError("resume", str(run), f"holds no {rundir.CONFIG}")
    stored = from_dict(load_yaml(path), source=str(path))
    asked = {**_config_file(args), **{k: v for k, v in _cli_fields(args).items() if v is not None}}
    now = stored.to_dict()
    conflicts = [
        f"{k}={v!r} (stored: {now.get(k)!r})"
        for k, v in asked.items()
        if k != "timesteps" and (list(v) if isinstance(v, tuple) else v) != now.get(k)
    ]
    if conflicts:
        raise ConfigError(
            "resume",
            str(run),
            f"conflicts with the stored configuration: {', '.join(conflicts)}; a resume "
            "continues the stored run and may only change --timesteps",
        )
    if "timesteps" in asked:
        return stored.replace(timesteps=asked["timesteps"])
    return stored


def _interrupted_message(e: Any) -> str:
    name = signal.Signals(e.signum).name
    if e.checkpoint_timesteps is not None:
        return (
            f"[yellow]interrupted by {name}: checkpoint of step {e.checkpoint_timesteps:,} "
            f"saved in {e.run_dir}; continue with `opsrl train --resume {e.run_dir}`"
        )
    if e.run_dir is not None:
        return (
            f"[yellow]interrupted by {name} before the first PPO update: no checkpoint was "
            f"saved; `opsrl train --resume {e.run_dir}` starts the run again from step 0"
        )
    return f"[yellow]interrupted by {name} before the run directory was created: nothing written"


def _train(cfg: Any, out: Path, args: argparse.Namespace, *, resume: bool = False) -> Any:
    """Train (or resume) through :mod:`opsrl.agents.trainers`.

    Returns None (after a message) if interrupted; ``args.exit_code`` is then set.
    """
    from opsrl.agents import trainers
    from opsrl.agents.interrupt import Interrupted

    progress = not getattr(args, "no_progress", False)
    try:
        if resume:
            return trainers.resume(out, cfg.timesteps, progress=progress, report=_say, cfg=cfg)
        options = {
            k: v
            for k, v in (
                ("export_sb3", getattr(args, "export_sb3", False)),
                ("subspace_dim", getattr(args, "subspace_dim", None)),
                ("projection", getattr(args, "projection", None)
                 if getattr(args, "subspace_dim", None) is not None else None),
            )
            if v not in (None, False)
        }  # fmt: skip
        return trainers.train(
            cfg, out, seeds=getattr(args, "seed_list", None),
            grid=_grid(getattr(args, "grid", None)), force=args.force, progress=progress,
            report=_say, **options,
        )  # fmt: skip
    except Interrupted as e:
        _say(_interrupted_message(e))
        args.exit_code = e.exit_code
        return None


def cmd_train(args: argparse.Namespace) -> int:
    """``opsrl train``: train PPO into a run directory (new, ``--force`` or ``--resume``)."""
    _one_xla_thread_default()  # only read if the jax trainer runs
    _xla_cpu_isa_default()
    _mkl_cbwr_default()
    seeds = _seeds(args.seeds)
    if args.resume:
        for flag, given in (("seeds", args.seeds), ("grid", args.grid)):
            if given:
                raise ConfigError(
                    flag, given, "a resume continues the stored members; drop --" + flag
                )
        cfg = _resume_config(args)
        out = Path(args.resume)
    else:
        if seeds:
            args.seed = seeds[0]  # the first seed is the config's seed
        args.seed_list = seeds
        cfg = _train_config(args)
        if not args.out:
            raise ConfigError("out", None, "--out DIR is required (or --resume DIR)")
        out = Path(args.out)
    res = _train(cfg, out, args, resume=bool(args.resume))
    if res is None:
        return int(args.exit_code)
    _say_trained(res, out)
    return 0


def _say_trained(res: dict[str, Any], out: Path) -> None:
    """What a finished training session prints (from its results.json document)."""
    if "subspace" in res:
        sp = res["subspace"]
        _say(f"random subspace: d = {sp['d']} of D = {sp['D']} ({sp['projection']} projection)")
    members = res["members"]
    seeds = list(dict.fromkeys(m["seed"] for m in members))
    rate = res["env_steps_per_s"]
    compile_s = res.get("timing", {}).get("compile_s")
    _say(
        f"trained {len(members)} member(s) ({len(seeds)} seed(s)) x "
        f"{res['trained_timesteps']:,} steps ({res['num_timesteps']:,} in all) in "
        f"{res['wall_s']:.1f} s"
        + (f" + {compile_s:.1f} s compile" if compile_s else "")
        + (f" ({rate:,.0f} env steps/s)" if rate else "")
        + f" -> {out}"
    )
    for m in members:
        if m["final_train_reward"] is None:
            continue
        fail = "" if m["failure_rate"] is None else f", failure rate {m['failure_rate']:.0%}"
        who = f"{m['dir']}: " if m["dir"] else ""
        _say(f"{who}final training reward {m['final_train_reward']:.4f} "
             f"({res['reward_statistic']}{fail})")  # fmt: skip
    tb = out / "tb" if (out / "tb").is_dir() else out  # members: seed_<s>/tb, member_<k>/tb
    _say(f"evaluate: opsrl evaluate --run {out}   TensorBoard: tensorboard --logdir {tb}")


def _policy_for(args: argparse.Namespace) -> dict[str, Any]:
    """Policy and the environment it runs in, from --run DIR or a named baseline."""
    from opsrl.agents.policy import BASELINES, baseline_policy
    from opsrl.tasks import DEFAULT_TASK
    from opsrl.tasks.base import get_task

    if args.run:
        from opsrl.agents.trainers import load_run

        if args.policy:
            raise ConfigError("policy", args.policy, "--run evaluates the run's policy; drop one")
        run = load_run(Path(args.run))
        cfg = run.cfg
        for field, given in (("task", args.task), ("obs_model", args.obs_model)):
            if given is not None and given != getattr(cfg, field):
                raise ConfigError(
                    field,
                    given,
                    f"--run {args.run} was trained with {field}={getattr(cfg, field)!r} and is "
                    "evaluated on it; drop the option",
                )
        return {
            "policy": run.policy,
            "task": cfg.task,
            "obs_model": cfg.obs_model,
            "backend": args.backend or cfg.backend,
            "task_params": dict(cfg.task_params),
            "lam": cfg.shield_lambda if (cfg.shield or args.shield) else None,
            "shield_file": cfg.shield_file,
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
    """``opsrl evaluate``: a trained run or a baseline over episodes, as a table (and JSON)."""
    from opsrl.agents import rundir
    from opsrl.agents.evaluate import MAX_EPISODES, evaluate

    if not 1 <= args.episodes <= MAX_EPISODES:
        raise ConfigError("episodes", args.episodes, f"must be in [1, {MAX_EPISODES:,}]")
    if args.ic not in ("demo", "random"):
        raise ConfigError("ic", args.ic, "must be 'demo' or 'random'")
    if args.json:
        rundir.check_writable(Path(args.json), "json")  # before a long evaluation
    spec = _policy_for(args)
    shield = None
    shield_file = args.shield_file or spec.get("shield_file")
    if shield_file:
        from opsrl.envs.shield_workflow import task_shield_from_file

        shield = task_shield_from_file(shield_file, spec["task"])
    elif spec["lam"] is not None:
        from opsrl.envs.shielding import default_shield

        shield = default_shield(spec["task"], spec["lam"])
    res = evaluate(
        spec["policy"],
        spec["task"],
        episodes=args.episodes,
        ic=args.ic,
        obs_model=spec["obs_model"],
        seed=args.seed,
        backend=spec["backend"],
        task_params={**spec["task_params"], **_task_params(args)},
        shield=shield,
    )
    print_results([res])
    if args.json:
        try:
            rundir.atomic_write(Path(args.json), json.dumps(res.to_dict(), indent=2))
        except OSError as e:
            raise ConfigError("json", args.json, f"cannot write: {e.strerror or e}") from e
    return 0


def print_results(results: list[Any]) -> None:
    """Print evaluation results as one rich table (mean, std, failure rate per policy and IC)."""
    from rich.console import Console
    from rich.table import Table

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
    """``opsrl demo``: train PPO on stationkeeping, then compare it with the baselines.

    100 episodes per policy from the demonstration and from random ICs (seed 1000); the table
    is printed and saved as ``demo_results.json`` in the run directory.
    """
    from opsrl.agents import rundir
    from opsrl.agents.evaluate import evaluate
    from opsrl.agents.policy import baseline_policy
    from opsrl.agents.trainers import load_run
    from opsrl.config import TrainConfig

    out = Path(args.out)
    cfg = TrainConfig(task="stationkeep", timesteps=args.timesteps, seed=args.seed)
    _say(
        f"[bold]opsrl demo[/]: PPO on Mars stationkeeping, {cfg.timesteps} decisions, "
        f"{cfg.n_envs} batched environments -> {out}"
    )
    if _train(cfg, out, args) is None:
        return int(args.exit_code)
    ppo = load_run(out).policy
    ppo.name = "ppo"  # the demo table's row
    results = []
    for ic in ("demo", "random"):
        for pol in (
            ppo,
            baseline_policy("heuristic", 3),
            baseline_policy("random", 3, args.seed),
            baseline_policy("always-science", 3),
        ):
            results.append(evaluate(pol, "stationkeep", episodes=100, ic=ic, seed=1000))
    print_results(results)
    rundir.atomic_write(
        out / "demo_results.json", json.dumps([r.to_dict() for r in results], indent=2)
    )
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
    """The ``opsrl`` argument parser: one subcommand per command and task tool."""
    p = argparse.ArgumentParser(prog="opsrl", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    _add_train_parser(sub)
    _add_evaluate_parser(sub)
    _add_demo_parser(sub)
    from opsrl.shield_cli import add_parser as add_shield_parser

    add_shield_parser(sub)

    _add_task_tools(sub)
    cmp = sub.add_parser(
        "compare", help="paper Table 4 and Fig. 9: heuristic, GA, PPO, shielded PPO, random"
    )
    cmp.add_argument("--task", required=True, help=f"{_task_help()} (required)")
    cmp.add_argument(
        "--preset",
        default="quick",
        help="budget: quick | paper (default: %(default)s)",
    )
    cmp.add_argument(
        "--out", required=True, help="directory; an interrupted compare resumes (required)"
    )
    cmp.add_argument(
        "--seed", type=int, help="one training seed (default: the preset's seeds from 0)"
    )
    cmp.add_argument(
        "--seeds",
        help="training seeds of PPO and shielded PPO, e.g. 0-4 or 0,2,5; the GA runs over the "
        "first of them as its budget allows (default: the preset's, 5 quick, 10 paper)",
    )
    cmp.add_argument(
        "--workers",
        type=int,
        help="processes for Basilisk episodes (default: one per episode, at most the CPU count)",
    )
    cmp.add_argument(
        "--trainer",
        default="jax",
        help="trainer of PPO and shielded PPO: jax (the seeds as one program) | sb3 "
        "(stable-baselines3, one seed after another) (default: %(default)s)",
    )
    cmp.add_argument(
        "--param",
        action="append",
        metavar="NAME=VALUE",
        help="override a task parameter for every agent, e.g. load_w=7 (repeatable) "
        "(default: none)",
    )
    cmp.add_argument(
        "--eval-seed",
        type=int,
        default=EVAL_SEED,
        help="first evaluation seed: every agent meets the demonstration IC with noise seeds "
        "and the random ICs from seeds EVAL_SEED, EVAL_SEED + 1, ...; another value gives a "
        "hold-out set of ICs (default: %(default)s)",
    )
    cmp.add_argument(
        "--no-progress", action="store_true", help="no progress bar (default: show it)"
    )
    cmp.set_defaults(func=cmd_compare)
    _add_study_parser(sub)
    rep = sub.add_parser("report", help="write report.html (and PNGs) of a compare directory")
    rep.add_argument("dir", help="a directory written by `opsrl compare` or `opsrl study`")
    rep.add_argument("--study", action="append", default=[], metavar="DIR",
                     help="add a study directory (`opsrl study ... --out DIR`): its tables "
                     "and figures; repeatable (study directories inside the compare "
                     "directory are added by themselves) (default: none)")  # fmt: skip
    rep.set_defaults(func=cmd_report)

    from opsrl.procedures.cli import add_parsers as add_procedure_parsers

    add_procedure_parsers(sub)
    return p


def _dflt(name: str) -> str:
    """The help text of a TrainConfig field's default."""
    from opsrl.config import TrainConfig

    return f"(default: {getattr(TrainConfig(), name)!r}, or the value in --config)"


def _add_train_parser(sub: Any) -> None:
    """``opsrl train``: every TrainConfig field the command line sets, and the run options."""
    from opsrl.config import MAX_TIMESTEPS

    t = sub.add_parser(
        "train",
        help="train PPO (paper Table 3 baseline), optionally shielded",
        description="Train PPO into a run directory. Options override --config; unset ones "
        "take opsrl.config.TrainConfig's defaults (paper Table 3).",
    )
    t.add_argument("--task", help=f"{_task_help()} {_dflt('task')}")
    t.add_argument(
        "--timesteps",
        type=int,
        help=f"environment decisions to train, all environments together, at most "
        f"{MAX_TIMESTEPS:,}; rounded up to whole rollouts of n_envs x n_steps {_dflt('timesteps')}",
    )
    t.add_argument("--seed", type=int, help=f"seed of torch and the environments {_dflt('seed')}")
    t.add_argument(
        "--obs-model",
        dest="obs_model",
        help=f"observation model: full | error_vector | ldr (per task) {_dflt('obs_model')}",
    )
    t.add_argument(
        "--n-envs", dest="n_envs", type=int, help=f"parallel environments {_dflt('n_envs')}"
    )
    t.add_argument(
        "--backend",
        help="task backend, leo: surrogate | basilisk (default: the task's default backend)",
    )
    t.add_argument(
        "--shield",
        action="store_true",
        help="shielded PPO: train behind the task's post-posed shield (S-DRL) (default: off)",
    )
    t.add_argument(
        "--shield-lambda",
        dest="shield_lambda",
        type=float,
        help=f"lambda of the lambda-shield, in [0, 1] {_dflt('shield_lambda')}",
    )
    t.add_argument(
        "--intervention-penalty",
        dest="intervention_penalty",
        type=float,
        help=f"reward subtracted per shield intervention, >= 0 {_dflt('intervention_penalty')}",
    )
    t.add_argument(
        "--shield-file",
        dest="shield_file",
        metavar="PATH",
        help="train behind this shield file (from `opsrl shield synth`) instead; implies "
        "--shield (default: none)",
    )
    t.add_argument(
        "--action-masking",
        dest="action_masking",
        action="store_true",
        help="preemptive shield via sb3-contrib MaskablePPO (needs --shield) (default: off)",
    )
    t.add_argument(
        "--config",
        metavar="FILE",
        help="YAML file of TrainConfig fields (default: none; an empty file means defaults)",
    )
    t.add_argument(
        "--out",
        metavar="DIR",
        help="new run directory, parents created as needed (required unless --resume)",
    )
    t.add_argument(
        "--resume",
        metavar="DIR",
        help="continue the run in DIR from its last checkpoint (from step 0 if it has none); "
        "only --timesteps may change (default: none)",
    )
    t.add_argument(
        "--force",
        action="store_true",
        help="replace an existing run directory opsrl created (never another directory) "
        "(default: off)",
    )
    t.add_argument(
        "--export-sb3",
        dest="export_sb3",
        action="store_true",
        help="also write model.zip for stable-baselines3 users; it holds pickles, which run "
        "code when loaded: load one only from a source you trust (opsrl never reads it) "
        "(default: off)",
    )
    t.add_argument("--no-progress", action="store_true", help="no progress bar (default: show it)")
    t.add_argument(
        "--param",
        action="append",
        metavar="NAME=VALUE",
        help="override a task parameter, e.g. j2_scale=10 (repeatable) (default: none)",
    )
    t.add_argument(
        "--trainer",
        help="sb3 (stable-baselines3) | jax (rollouts and updates jitted) (default: 'sb3', "
        "or the value in --config)",
    )
    t.add_argument(
        "--seeds",
        help="seeds to train, e.g. 0-4 or 0,2,5, each in seed_<s>/ (jax: one program; sb3: one "
        "after another) (default: --seed)",
    )
    t.add_argument(
        "--grid",
        action="append",
        metavar="NAME=V1,V2,...",
        help="jax trainer: also train these values of a hyperparameter in the same program "
        "(gamma, gae_lambda, clip_range, ent_coef, vf_coef, learning_rate, max_grad_norm, "
        "intervention_penalty; repeatable: the product; members settings x seeds, each in "
        "DIR/member_<k>) (default: none)",
    )
    _add_subspace_args(t)
    t.set_defaults(func=cmd_train)


def _add_subspace_args(t: Any) -> None:
    """``opsrl train --subspace-dim D [--projection ...]`` (jax trainer; paper Sec. II.C)."""
    t.add_argument(
        "--subspace-dim",
        dest="subspace_dim",
        type=int,
        metavar="D",
        help="jax trainer: random-subspace PPO (paper Sec. II.C), only D numbers trained, "
        "theta = theta0 + P theta_d (default: the full network)",
    )
    t.add_argument(
        "--projection",
        default="auto",
        choices=("auto", "dense", "fastfood"),
        help="with --subspace-dim: the random projection P; auto: dense while (network "
        "parameters) x D <= 2^20, else fastfood (default: %(default)s)",
    )


def _add_evaluate_parser(sub: Any) -> None:
    """``opsrl evaluate``: a run or a baseline, on either IC set."""
    from opsrl.agents.evaluate import MAX_EPISODES

    e = sub.add_parser(
        "evaluate",
        help="evaluate a run or a baseline policy",
        description="Evaluate a trained run (--run) or a baseline (--policy) over episodes "
        "seeded seed, seed + 1, ...",
    )
    e.add_argument(
        "--run",
        metavar="DIR",
        help="run directory to evaluate, on its own task and observation model (default: none)",
    )
    e.add_argument(
        "--policy",
        help="baseline policy, without --run: random | always-science | heuristic "
        "(default: random)",
    )
    e.add_argument("--task", help=f"task of a baseline, {_task_help()} (default: stationkeep)")
    e.add_argument(
        "--obs-model",
        dest="obs_model",
        help="observation model of a baseline: full | error_vector | ldr (default: ldr)",
    )
    e.add_argument(
        "--backend",
        help="task backend, e.g. evaluate a surrogate run on basilisk (default: the run's, or "
        "the task's default)",
    )
    e.add_argument(
        "--episodes",
        type=int,
        default=100,
        help=f"episodes, 1 to {MAX_EPISODES:,} (default: %(default)s)",
    )
    e.add_argument(
        "--ic",
        default="random",
        choices=["demo", "random"],
        help="initial conditions: the fixed demonstration IC or random ones (default: %(default)s)",
    )
    e.add_argument(
        "--seed", type=int, default=0, help="seed of the first episode (default: %(default)s)"
    )
    e.add_argument(
        "--shield",
        action="store_true",
        help="run behind the task's shield (runs trained with --shield always are) (default: off)",
    )
    e.add_argument(
        "--json",
        metavar="FILE",
        help="also write the results here; checked before evaluating (default: none)",
    )
    e.add_argument(
        "--shield-file",
        dest="shield_file",
        metavar="PATH",
        help="run behind this shield file (from `opsrl shield synth`) instead (default: none)",
    )
    e.add_argument(
        "--param",
        action="append",
        metavar="NAME=VALUE",
        help="override a task parameter, e.g. j2_scale=100 (repeatable; over a run's own) "
        "(default: none)",
    )
    e.set_defaults(func=cmd_evaluate)


def _add_demo_parser(sub: Any) -> None:
    """``opsrl demo``: stationkeeping PPO and the baselines (paper Table 4's first columns)."""
    d = sub.add_parser(
        "demo",
        help="train and evaluate PPO on stationkeeping, print the table",
        description="Train PPO on Mars stationkeeping and compare it with the baselines "
        "(paper Table 4).",
    )
    d.add_argument(
        "--out", metavar="DIR", default="runs/demo", help="run directory (default: %(default)s)"
    )
    d.add_argument(
        "--timesteps",
        type=int,
        default=1_000_000,
        help="environment decisions to train (default: %(default)s)",
    )
    d.add_argument("--seed", type=int, default=0, help="training seed (default: %(default)s)")
    d.add_argument(
        "--force",
        action="store_true",
        help="replace an existing run directory opsrl created (default: off)",
    )
    d.add_argument("--no-progress", action="store_true", help="no progress bar (default: show it)")
    d.set_defaults(func=cmd_demo)


def _add_task_tools(sub: Any) -> None:
    """One subcommand per tool a registered task declares (``Task.tools``)."""
    tools: dict[str, list[Any]] = {}
    for task in loaded_tasks():
        for name, tool in task.tools.items():
            tools.setdefault(name, []).append((task.name, tool.help))
    for name, offers in tools.items():
        if name in sub.choices:  # a plugin's tool may not shadow a command
            _say(f"[yellow]ignoring tool {name!r} of {[t for t, _ in offers]}")
            continue
        c = sub.add_parser(name, help=offers[0][1] or f"the {name} tool of a task")
        c.add_argument("task", help=" | ".join(t for t, _ in offers))
        c.add_argument("rest", nargs=argparse.REMAINDER, help="options of the tool (--help)")
        c.set_defaults(func=_task_tool(name))


def cmd_compare(args: argparse.Namespace) -> int:
    """``opsrl compare``: the Table 4 study into ``--out`` (resumable), then its report."""
    _one_xla_thread_default()  # the trainer beside the GA's seeds, one core each
    _xla_cpu_isa_default()  # before jax starts (its PPO agents may train with jax)
    _mkl_cbwr_default()
    from opsrl.report import write_report
    from opsrl.studies.compare import compare

    out = Path(args.out)
    seeds = _seeds(args.seeds)
    if seeds is not None and args.seed is not None:
        raise ConfigError("seed", args.seed, "give --seed S (one seed) or --seeds, not both")
    if seeds is None and args.seed is not None:
        seeds = [args.seed]
    try:
        compare(
            args.task,
            args.preset,
            out,
            seeds=seeds,
            progress=not args.no_progress,
            workers=args.workers,
            log=lambda m: _say(m),
            task_params=_task_params(args),
            trainer=args.trainer,
            eval_seed=args.eval_seed,
        )
    except KeyboardInterrupt:
        _say(f"[yellow]interrupted: finished parts kept in {out}; rerun to resume")
        return 130
    print((out / "table4.md").read_text())
    _say(f"report: {write_report(out)}")
    return 0


def _add_study_parser(sub: Any) -> None:
    """``opsrl study sensitivity | robustness | intrinsic-dim`` (paper Sec. V.A, V.C, V.D)."""
    st = sub.add_parser("study", help="paper studies: sensitivity, robustness, intrinsic-dim")
    kinds = st.add_subparsers(dest="study", required=True)
    helps = {
        "sensitivity": "Table 3 / Figs. 10-11: PPO reward vs gamma, n_steps, clip, entropy",
        "robustness": "Table 5 / Figs. 12-13: agents on the demo IC over mismodelled parameters",
        "intrinsic-dim": "Table 6 / Fig. 14: random-subspace PPO, d_int90",
    }
    for name, text in helps.items():
        q = kinds.add_parser(name, help=text)
        q.add_argument("--task", required=True, help=f"{_task_help()} (required)")
        q.add_argument("--preset", default="quick", choices=("quick", "paper"),
                       help="budget: quick | paper (default: %(default)s)")  # fmt: skip
        q.add_argument("--out", required=True, help="study directory; a rerun resumes (required)")
        q.add_argument("--backend", default="local", choices=("local", "ray"),
                       help="where the jobs run: local processes or a Ray cluster "
                       "(default: %(default)s)")  # fmt: skip
        q.add_argument("--address", metavar="HOST:PORT", help="a running Ray cluster (--backend "
                       "ray) (default: none: a new local Ray instance)")  # fmt: skip
        q.add_argument("--workers", type=int, help="processes, or CPUs of a new local Ray "
                       "instance (default: CPU count)")  # fmt: skip
        q.add_argument("--no-progress", action="store_true",
                       help="no progress bar (default: show it)")  # fmt: skip
        if name == "sensitivity":
            q.add_argument("--trainer", default="jax", choices=("jax", "sb3"),
                           help="jax: the jobs of one n_steps train as one vectorised program "
                           "(learning parity with sb3 shown, README); sb3: "
                           "stable-baselines3, one job per (config, seed) "
                           "(default: %(default)s)")  # fmt: skip
        if name == "intrinsic-dim":
            q.add_argument("--trainer", default="jax", choices=("jax", "sb3"),
                           help="jax: the seeds of one d train as one program; sb3: "
                           "stable-baselines3, one job per seed "
                           "(default: %(default)s)")  # fmt: skip
            q.add_argument("--projection", default="auto", choices=("auto", "dense", "fastfood"),
                           help="the random D x d projection (jax; sb3: dense only); auto: dense "
                           "while D * d <= 2^20, else fastfood (default: %(default)s)")  # fmt: skip
        if name == "robustness":
            q.add_argument("--agents-from", dest="agents_from", metavar="DIR",
                           help="take the agents from an `opsrl compare` directory "
                           "(default: none: train them into OUT/agents)")  # fmt: skip
            q.add_argument("--shield-file", dest="shield_file", action="append", default=[],
                           metavar="PATH", help="also run PPO and always-science behind this "
                           "shield file (e.g. a robust shield); repeatable "
                           "(default: none)")  # fmt: skip
            q.add_argument("--basilisk-grid", dest="basilisk_grid",
                           choices=("coarse", "corners", "none"), default=None,
                           help="LEO: also evaluate every agent on Basilisk at these points "
                           "(coarse: mass 200/300/400 kg x load 3/5/7 W; corners: Table 5's "
                           "corners and nominal) and report the surrogate-vs-Basilisk "
                           "difference (default: the preset's; paper: coarse)")  # fmt: skip
        q.set_defaults(func=cmd_study)


def cmd_study(args: argparse.Namespace) -> int:
    """Run (or resume) one study; prints its table."""
    _one_xla_thread_default()
    _xla_cpu_isa_default()
    _mkl_cbwr_default()
    common = {"backend": args.backend, "address": args.address, "workers": args.workers,
              "progress": not args.no_progress}  # fmt: skip
    out = Path(args.out)
    if args.study == "sensitivity":
        from opsrl.studies.sensitivity import sensitivity

        sensitivity(args.task, args.preset, out, trainer=args.trainer, **common)
        table = "table3.md"
    elif args.study == "robustness":
        from opsrl.studies.robustness import robustness
        from opsrl.studies.specs import shield_file_specs

        extra = shield_file_specs(args.shield_file, args.agents_from)
        robustness(
            args.task,
            args.preset,
            out,
            extra_specs=extra,
            agents_from=Path(args.agents_from) if args.agents_from else None,
            basilisk_grid=args.basilisk_grid,
            **common,
        )
        table = "table5.md"
    else:
        from opsrl.studies.intrinsic_dim import intrinsic_dim

        intrinsic_dim(args.task, args.preset, out, trainer=args.trainer,
                      projection=args.projection, **common)  # fmt: skip
        table = "table6.md"
    print((out / table).read_text())
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """``opsrl report``: write the report of a finished compare directory."""
    from opsrl.report import write_report

    _say(f"report: {write_report(Path(args.dir), [Path(x) for x in args.study])}")
    return 0


class _Terminated(KeyboardInterrupt):
    """SIGTERM outside training: stop like Ctrl-C (exit 143), without a traceback."""

    signum = signal.SIGTERM
    exit_code = 128 + signal.SIGTERM


def _on_sigterm(signum: int, frame: Any) -> None:
    raise _Terminated("SIGTERM")


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    try:
        old = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``opsrl``.

    Returns:
        The exit status: the command's, 2 for a :class:`ConfigError` (printed as one line),
        130 (or the command's code) when interrupted by Ctrl-C or SIGTERM.
    """
    # The interrupt handler encloses the SIGTERM handler's installation too: a Ctrl-C that
    # arrives while it is being installed (the first instant of a run) is a message as well.
    try:
        with _sigterm_as_interrupt():
            try:
                args = build_parser().parse_args(argv)
                return int(args.func(args))
            except ConfigError as e:
                print(f"opsrl: error: {e}", file=sys.stderr)
                return 2
    except KeyboardInterrupt as e:
        print(
            f"opsrl: interrupted{' by SIGTERM' if isinstance(e, _Terminated) else ''}",
            file=sys.stderr,
        )
        return int(getattr(e, "exit_code", 130))


if __name__ == "__main__":
    sys.exit(main())

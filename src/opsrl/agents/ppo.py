"""PPO training with stable-baselines3 on the batched environment (paper Sec. II.A, Table 3).

A run directory holds ``config.yaml`` (resolved), ``model.zip``, ``checkpoint.zip`` (resumable),
``metrics.csv``, TensorBoard logs under ``tb/``, ``status.json`` and ``results.json``.
Ctrl-C saves a checkpoint; :func:`train` with ``resume=True`` continues from it.
"""

from __future__ import annotations

import functools
import json
import shutil
import time
from pathlib import Path
from typing import Any

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import CSVOutputFormat, Logger, TensorBoardOutputFormat
from stable_baselines3.common.vec_env import VecEnv

from opsrl.config import TrainConfig, from_dict, load_yaml
from opsrl.envs.core import BatchCore
from opsrl.envs.vector import OpsSB3VecEnv
from opsrl.tasks.base import ConfigError, get_task


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    tmp.replace(path)


class _Checkpoint(BaseCallback):
    """Saves ``checkpoint.zip`` every ``every`` timesteps (atomically)."""

    def __init__(self, run_dir: Path, every: int) -> None:
        super().__init__()
        self.run_dir, self.every = run_dir, every
        self._next = every

    def _on_step(self) -> bool:
        if self.every and self.num_timesteps >= self._next:
            save_checkpoint(self.model, self.run_dir, "running")
            self._next += self.every
        return True


def save_checkpoint(model: BaseAlgorithm, run_dir: Path, status: str) -> None:
    tmp = run_dir / "checkpoint.tmp.zip"
    model.save(tmp)
    tmp.replace(run_dir / "checkpoint.zip")
    _write_json(run_dir / "status.json", {"status": status, "num_timesteps": model.num_timesteps})


def _shield_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    if cfg.shield_file is not None:
        from opsrl.shields.workflow import task_shield_from_file

        return {
            "shield": task_shield_from_file(cfg.shield_file, cfg.task),
            "intervention_penalty": cfg.intervention_penalty,
        }
    if not cfg.shield:
        return {}
    from opsrl.shields.runtime import default_shield

    return {
        "shield": default_shield(cfg.task, cfg.shield_lambda),
        "intervention_penalty": cfg.intervention_penalty,
    }


def _monitored_env(cfg: TrainConfig) -> Any:
    from stable_baselines3.common.monitor import Monitor

    from opsrl.envs.env import OpsEnv

    env = OpsEnv(
        cfg.task,
        obs_model=cfg.obs_model,
        backend=cfg.backend,
        **_shield_kwargs(cfg),
        **cfg.task_params,
    )
    return Monitor(env, info_keywords=("failure_reason",))


def make_vec_env(cfg: TrainConfig) -> VecEnv:
    """The training VecEnv: one batched backend call per step, or (for backends holding one
    simulation per process, such as Basilisk) ``n_envs`` subprocesses."""
    task = get_task(cfg.task)
    if cfg.backend in task.process_backends:
        from stable_baselines3.common.vec_env import SubprocVecEnv

        _monitored_env(cfg).close()  # validate in this process before spawning workers
        return SubprocVecEnv(
            [functools.partial(_monitored_env, cfg)] * cfg.n_envs, start_method="forkserver"
        )
    core = BatchCore(
        cfg.task,
        cfg.n_envs,
        obs_model=cfg.obs_model,
        backend=cfg.backend,
        **_shield_kwargs(cfg),
        **cfg.task_params,
    )
    return OpsSB3VecEnv(core)


def algorithm(cfg: TrainConfig) -> type[Any]:
    """PPO, or sb3-contrib's MaskablePPO for the preemptive shield."""
    if cfg.action_masking:
        from sb3_contrib import MaskablePPO

        return MaskablePPO
    return PPO


def _logger(run_dir: Path) -> Logger:
    metrics = run_dir / "metrics.csv"
    if metrics.exists():  # resuming: keep the earlier part, merged at the end
        k = len(list(run_dir.glob("metrics.part*.csv")))
        metrics.replace(run_dir / f"metrics.part{k}.csv")
    return Logger(
        str(run_dir), [CSVOutputFormat(str(metrics)), TensorBoardOutputFormat(str(run_dir / "tb"))]
    )


def _merge_metrics(run_dir: Path) -> None:
    parts = sorted(run_dir.glob("metrics.part*.csv"))
    if not parts:
        return
    import pandas as pd

    frames = [
        pd.read_csv(p)
        for p in [*parts, run_dir / "metrics.csv"]
        if p.exists() and p.stat().st_size > 0
    ]
    merged = pd.concat(frames, ignore_index=True)
    tmp = run_dir / "metrics.tmp.csv"
    merged.to_csv(tmp, index=False)
    tmp.replace(run_dir / "metrics.csv")
    for p in parts:
        p.unlink()


def train(
    cfg: TrainConfig, out: Path, *, force: bool = False, progress: bool = True, resume: bool = False
) -> dict[str, Any]:
    """Train PPO per ``cfg`` into run directory ``out``; returns the results summary.

    Raises :class:`ConfigError` before touching the disk if the directory exists (without
    ``force``/``resume``) or anything in the configuration is invalid.
    """
    out = Path(out)
    if resume:
        if not (out / "checkpoint.zip").exists():
            raise ConfigError("resume", str(out), "no checkpoint.zip to resume from")
    elif out.exists() and any(out.iterdir()):
        if not force:
            raise ConfigError("out", str(out), "run directory exists; pass --force to replace")
    torch.set_num_threads(cfg.torch_threads)
    # Argument validation of torch distributions costs ~25% of PPO's time at this size.
    torch.distributions.Distribution.set_default_validate_args(False)
    venv = make_vec_env(cfg)  # validates task, backend and parameters before any write
    if not resume:
        if out.exists():
            shutil.rmtree(out)
        out.mkdir(parents=True)
        cfg.save(out / "config.yaml")
        model = algorithm(cfg)(
            "MlpPolicy",
            venv,
            learning_rate=cfg.learning_rate,
            n_steps=cfg.n_steps,
            batch_size=cfg.batch_size,
            n_epochs=cfg.n_epochs,
            gamma=cfg.gamma,
            gae_lambda=cfg.gae_lambda,
            clip_range=cfg.clip_range,
            ent_coef=cfg.ent_coef,
            vf_coef=cfg.vf_coef,
            max_grad_norm=cfg.max_grad_norm,
            policy_kwargs={"net_arch": list(cfg.net_arch)},
            seed=cfg.seed,
            device="cpu",
            verbose=0,
        )
    else:
        model = algorithm(cfg).load(out / "checkpoint.zip", env=venv, device="cpu")
    model.set_logger(_logger(out))
    done_before = model.num_timesteps
    remaining = cfg.timesteps - done_before
    t0 = time.perf_counter()
    status = "done"
    try:
        if remaining > 0:
            model.learn(
                remaining,
                callback=_Checkpoint(out, cfg.checkpoint_every),
                reset_num_timesteps=not resume,
                progress_bar=progress,
            )
    except KeyboardInterrupt:
        status = "interrupted"
    wall = time.perf_counter() - t0
    save_checkpoint(model, out, status)
    _merge_metrics(out)
    steps = model.num_timesteps - done_before
    results = {
        "status": status,
        "num_timesteps": model.num_timesteps,
        "wall_s": wall,
        "env_steps_per_s": steps / wall if wall > 0 else float("nan"),
    }
    if status == "done":
        tmp = out / "model.tmp.zip"
        model.save(tmp)
        tmp.replace(out / "model.zip")
    _write_json(out / "results.json", results)
    if status == "interrupted":
        raise KeyboardInterrupt
    return results


def load_run(run_dir: Path) -> tuple[TrainConfig, PPO]:
    """The resolved config and trained (or last checkpointed) model of a run directory."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").exists():
        raise ConfigError("run", str(run_dir), "not a run directory (no config.yaml)")
    cfg = from_dict(load_yaml(run_dir / "config.yaml"), source=str(run_dir / "config.yaml"))
    path = run_dir / "model.zip"
    if not path.exists():
        path = run_dir / "checkpoint.zip"
    if not path.exists():
        raise ConfigError("run", str(run_dir), "holds no model.zip or checkpoint.zip")
    return cfg, algorithm(cfg).load(path, device="cpu")

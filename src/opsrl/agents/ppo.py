"""PPO training with stable-baselines3 on the batched environment (paper Sec. II.A, Table 3).

The run directory (:mod:`opsrl.agents.rundir`) holds ``config.yaml`` (resolved),
``checkpoint.safetensors`` (policy and optimizer tensors plus the counters needed to resume),
``metrics.csv``, TensorBoard logs under ``tb/``, ``status.json`` (the marker) and
``results.json``. Nothing in it is a pickle: :func:`load_run` rebuilds the algorithm from the
config and loads the tensors.

Checkpoints are taken at rollout boundaries (after a PPO update, before the next rollout), so a
checkpoint at step S matches the rows of ``metrics.csv`` up to S exactly. Ctrl-C or SIGTERM
saves the last boundary and raises :class:`Interrupted`; ``train(..., resume=True)`` continues
from the checkpoint (or from step 0 if the run died before its first update).
"""

from __future__ import annotations

import collections
import contextlib
import csv
import functools
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import CSVOutputFormat, Logger, TensorBoardOutputFormat
from stable_baselines3.common.vec_env import VecEnv

from opsrl.agents import rundir
from opsrl.agents.interrupt import Interrupted
from opsrl.agents.interrupt import Signals as _Signals
from opsrl.config import TrainConfig
from opsrl.envs.core import BatchCore
from opsrl.envs.vector import OpsSB3VecEnv
from opsrl.tasks.base import ConfigError, get_task

if TYPE_CHECKING:
    from opsrl.agents.trainers import LoadedRun

RESUMABLE_CHANGES = rundir.RESUMABLE_CHANGES
"""Config fields a resume may change (:data:`opsrl.agents.rundir.RESUMABLE_CHANGES`)."""
EPISODE_WINDOW = 100
"""Training episodes behind the end-of-training summary (SB3's ``rollout/ep_rew_mean`` window)."""


def _shield_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    if cfg.shield_file is not None:
        from opsrl.envs.shield_workflow import task_shield_from_file

        return {
            "shield": task_shield_from_file(cfg.shield_file, cfg.task),
            "intervention_penalty": cfg.intervention_penalty,
        }
    if not cfg.shield:
        return {}
    from opsrl.envs.shielding import default_shield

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
    """The training VecEnv of ``cfg``.

    One batched backend call per step, or (for backends holding one simulation per process,
    such as Basilisk) ``n_envs`` subprocesses.
    """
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


def build_model(cfg: TrainConfig, env: VecEnv | None, seed: int | None) -> Any:
    """A fresh PPO (MaskablePPO) with the hyperparameters of ``cfg`` (Table 3).

    Without ``env`` the spaces come from the task (what :class:`OpsSB3VecEnv` declares): enough
    to load tensors and predict, as :func:`load_run` does.
    """
    kwargs: dict[str, Any] = {
        "learning_rate": cfg.learning_rate,
        "n_steps": cfg.n_steps,
        "batch_size": cfg.batch_size,
        "n_epochs": cfg.n_epochs,
        "gamma": cfg.gamma,
        "gae_lambda": cfg.gae_lambda,
        "clip_range": cfg.clip_range,
        "ent_coef": cfg.ent_coef,
        "vf_coef": cfg.vf_coef,
        "max_grad_norm": cfg.max_grad_norm,
        "policy_kwargs": {"net_arch": list(cfg.net_arch)},
        "seed": seed,
        "device": "cpu",
        "verbose": 0,
    }
    if env is not None:
        return algorithm(cfg)("MlpPolicy", env, **kwargs)
    import numpy as np
    from gymnasium import spaces

    task = get_task(cfg.task)
    model = algorithm(cfg)("MlpPolicy", None, _init_setup_model=False, **kwargs)
    model.observation_space = spaces.Box(
        -np.inf, np.inf, (task.obs_dims[cfg.obs_model],), np.float32
    )
    model.action_space = spaces.Discrete(task.n_modes)
    model.n_envs = 1
    model._setup_model()
    return model


# --- checkpoint contents ----------------------------------------------------------------------


def _tensors(model: BaseAlgorithm) -> dict[str, torch.Tensor]:
    """Copies of the policy's and the optimizer's tensors.

    Named ``policy/...`` and ``optimizer/<param index>/<state>``.
    """
    out = {f"policy/{k}": v.detach().clone() for k, v in model.policy.state_dict().items()}
    for i, st in model.policy.optimizer.state_dict()["state"].items():
        for k, v in st.items():
            t = v if torch.is_tensor(v) else torch.tensor(v)
            out[f"optimizer/{i}/{k}"] = t.detach().clone()
    return out


def _check_fits(model: BaseAlgorithm, tensors: dict[str, torch.Tensor], where: str) -> None:
    expected = {f"policy/{k}": tuple(v.shape) for k, v in model.policy.state_dict().items()}
    params = [p for g in model.policy.optimizer.param_groups for p in g["params"]]
    for i, p in enumerate(params):
        for k in ("exp_avg", "exp_avg_sq"):
            if f"optimizer/{i}/{k}" in tensors:
                expected[f"optimizer/{i}/{k}"] = tuple(p.shape)
    stored_policy = {k for k in tensors if k.startswith("policy/")}
    problems = [f"missing {k}" for k in sorted(set(expected) - set(tensors))]
    problems += [f"unexpected {k}" for k in sorted(stored_policy - set(expected))]
    problems += [
        f"{k} is {tuple(tensors[k].shape)}, config.yaml needs {shape}"
        for k, shape in expected.items()
        if k in tensors and tuple(tensors[k].shape) != shape
    ]
    opt_idx = {int(k.split("/")[1]) for k in tensors if k.startswith("optimizer/")}
    problems += [f"optimizer state for parameter {i}" for i in opt_idx if i >= len(params)]
    if problems:
        raise ConfigError(
            "checkpoint",
            where,
            "its tensors do not fit the network config.yaml describes ("
            + "; ".join(problems[:4])
            + "): was config.yaml edited? restore it or retrain with --force",
        )


def _load_tensors(model: BaseAlgorithm, tensors: dict[str, torch.Tensor], where: str) -> None:
    _check_fits(model, tensors, where)
    model.policy.load_state_dict(
        {k.removeprefix("policy/"): v for k, v in tensors.items() if k.startswith("policy/")}
    )
    opt: dict[int, dict[str, torch.Tensor]] = {}
    for k, v in tensors.items():
        if k.startswith("optimizer/"):
            _, i, name = k.split("/", 2)
            opt.setdefault(int(i), {})[name] = v
    if opt:
        sd = model.policy.optimizer.state_dict()
        sd["state"] = opt
        model.policy.optimizer.load_state_dict(sd)


def _jsonable(entry: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in entry.items():
        if isinstance(v, bool | str):
            out[k] = v
        elif isinstance(v, int) or (hasattr(v, "dtype") and v.dtype.kind in "iu"):
            out[k] = int(v)
        else:
            with contextlib.suppress(TypeError, ValueError):
                out[k] = float(v)
    return out


class _RunLogger(Logger):
    """SB3's logger, continuing ``time/iterations`` and ``time/time_elapsed`` across resumes."""

    def __init__(self, run_dir: Path, iterations0: int, elapsed0_s: float) -> None:
        super().__init__(
            str(run_dir),
            [
                _AppendingCSV(run_dir / rundir.METRICS),
                TensorBoardOutputFormat(str(run_dir / rundir.TENSORBOARD)),
            ],
        )
        self.iterations0, self.elapsed0_s = iterations0, elapsed0_s

    def record(self, key: str, value: Any, exclude: str | tuple[str, ...] | None = None) -> None:
        if key == "time/iterations":
            value = value + self.iterations0
        elif key == "time/time_elapsed":
            value = int(value + self.elapsed0_s)
        super().record(key, value, exclude)

    def pending(self) -> dict[str, Any]:
        """Values recorded (by the last PPO update) but not yet written to a row."""
        return {
            "values": {k: float(v) for k, v in self.name_to_value.items()},
            "counts": dict(self.name_to_count),
            "excluded": {k: list(v) for k, v in self.name_to_excluded.items()},
        }

    def restore(self, pending: dict[str, Any]) -> None:
        self.name_to_value.update(pending.get("values", {}))
        self.name_to_count.update(pending.get("counts", {}))
        self.name_to_excluded.update({k: tuple(v) for k, v in pending.get("excluded", {}).items()})


class _AppendingCSV(CSVOutputFormat):
    """stable-baselines3's CSV writer, continuing an existing ``metrics.csv`` (same header)."""

    def __init__(self, path: Path) -> None:
        exists = path.exists() and path.stat().st_size > 0
        self.file = open(path, "r+" if exists else "w+")
        self.keys: list[str] = []
        if exists:
            self.keys = next(csv.reader([self.file.readline()]))
            self.file.seek(0, 2)
        self.separator = ","
        self.quotechar = '"'


class _Checkpoint(BaseCallback):
    """Checkpointing callback of a training session.

    Snapshots the model at every rollout boundary (in memory), writes one every
    ``cfg.checkpoint_every`` timesteps, and keeps the last training episodes' outcomes.
    """

    def __init__(
        self,
        run_dir: Path,
        cfg: TrainConfig,
        signals: _Signals,
        elapsed0_s: float,
        episodes: list[dict[str, Any]],
        saved_at: int | None,
    ) -> None:
        super().__init__()
        self.run_dir, self.cfg, self.signals = run_dir, cfg, signals
        self.elapsed0_s = elapsed0_s
        self.episodes: collections.deque[dict[str, Any]] = collections.deque(
            episodes, maxlen=EPISODE_WINDOW
        )
        self.snapshot: tuple[dict[str, torch.Tensor], dict[str, Any]] | None = None
        self.saved_at = saved_at
        every = cfg.checkpoint_every
        self._next = ((saved_at or 0) // every + 1) * every if every else 0

    def take(self) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        model = self.model
        assert isinstance(model.logger, _RunLogger)
        state = {
            "num_timesteps": int(model.num_timesteps),
            "n_updates": int(getattr(model, "_n_updates", 0)),
            "time_elapsed_s": self.elapsed0_s + (time.time_ns() - model.start_time) / 1e9,
            "ep_info_buffer": [_jsonable(e) for e in (model.ep_info_buffer or [])],
            "ep_success_buffer": [float(x) for x in (model.ep_success_buffer or [])],
            "episodes": list(self.episodes),
            "logger_pending": model.logger.pending(),
            "config": self.cfg.to_dict(),
        }
        return _tensors(model), state

    def write(self, snap: tuple[dict[str, torch.Tensor], dict[str, Any]], status: str) -> None:
        with self.signals.deferred():
            rundir.save_checkpoint(self.run_dir, *snap)
            self.saved_at = snap[1]["num_timesteps"]
            rundir.write_status(self.run_dir, status, self.saved_at, checkpoint=True)

    def _on_rollout_start(self) -> None:
        if self.model.num_timesteps == 0:
            return  # nothing learnt yet: a resume restarts from step 0 anyway
        self.snapshot = self.take()
        if self._next and self.model.num_timesteps >= self._next:
            self.write(self.snapshot, "running")
            self._next = (self.model.num_timesteps // self.cfg.checkpoint_every + 1) * (
                self.cfg.checkpoint_every
            )

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", ()):
            ep = info.get("episode")
            if ep is not None:
                reason = info.get("failure_reason", ep.get("failure_reason", ""))
                self.episodes.append({"r": float(ep["r"]), "failed": reason not in ("", "none")})
        return True


def rollout_steps(cfg: TrainConfig, done: int = 0) -> int:
    """Timesteps a run trains to reach ``cfg.timesteps`` from ``done``.

    PPO collects whole rollouts of ``n_envs * n_steps`` decisions, so the request is rounded
    up to them.
    """
    per = cfg.n_envs * cfg.n_steps
    return math.ceil(max(0, cfg.timesteps - done) / per) * per


def train(
    cfg: TrainConfig,
    out: Path,
    *,
    force: bool = False,
    progress: bool = True,
    resume: bool = False,
    export_sb3: bool = False,
    report: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Train PPO per ``cfg`` into run directory ``out``; returns the results summary.

    Raises :class:`ConfigError` before writing anything if ``out`` may not be created or
    replaced (see :func:`opsrl.agents.rundir.check_out`), another process writes it, or the
    configuration is invalid; with ``resume``, if ``cfg`` differs from the checkpoint's config
    beyond :data:`RESUMABLE_CHANGES`. SIGINT/SIGTERM raise :class:`Interrupted` after saving the
    last rollout-boundary checkpoint. ``export_sb3`` also writes ``model.zip`` (a pickle-based
    stable-baselines3 file for trusted use; opsrl never reads it). ``report`` receives progress
    messages meant for a user.
    """
    out = Path(out)
    say = report or (lambda _msg: None)
    if cfg.trainer != "sb3":
        raise ConfigError(
            "trainer", cfg.trainer, "opsrl.agents.ppo trains with stable-baselines3 only; "
            "opsrl.agents.trainers.train picks the trainer that cfg.trainer names",
        )  # fmt: skip
    if resume:
        if not rundir.is_run_dir(out):
            raise ConfigError(
                "resume", str(out), f"not an opsrl run directory (no {rundir.STATUS} marker)"
            )
    else:
        rundir.check_out(out, force=force)
    torch.set_num_threads(cfg.torch_threads)
    # Argument validation of torch distributions costs ~25% of PPO's time at this size.
    torch.distributions.Distribution.set_default_validate_args(False)
    venv: VecEnv | None = None
    with rundir.Session(out, note=say) as session:  # lock, signals, Ctrl-C -> Interrupted
        signals = session.signals
        try:
            if resume:
                session.reopen()
                ckpt = rundir.load_checkpoint(out)
                if ckpt is not None:
                    rundir.check_config(
                        cfg, ckpt[1]["config"], "checkpoint", str(out / rundir.CONFIG)
                    )
                else:
                    rundir.check_config(
                        cfg, rundir.read_config(out).to_dict(), rundir.CONFIG, str(out)
                    )
                venv = make_vec_env(cfg)
                with signals.deferred():
                    cfg.save(out / rundir.CONFIG)  # records a new --timesteps
                    if ckpt is None:
                        rundir.clear_progress(out)
                        rundir.write_status(out, "created", 0)
            else:
                ckpt = None
                venv = make_vec_env(cfg)  # validates task, backend and parameters first
                with signals.deferred():
                    session.claim(force)
                    cfg.save(out / rundir.CONFIG)
            return _train_session(cfg, out, venv, ckpt, signals, progress, export_sb3, say)
        finally:
            if venv is not None:
                with contextlib.suppress(Exception):  # workers may be gone after a Ctrl-C
                    venv.close()


def _train_session(
    cfg: TrainConfig,
    out: Path,
    venv: VecEnv,
    ckpt: tuple[dict[str, torch.Tensor], dict[str, Any]] | None,
    signals: _Signals,
    progress: bool,
    export_sb3: bool,
    say: Callable[[str], None],
) -> dict[str, Any]:
    per = cfg.n_envs * cfg.n_steps
    if ckpt is None:
        model = build_model(cfg, venv, cfg.seed)
        state: dict[str, Any] = {"num_timesteps": 0}
    else:
        tensors, state = ckpt
        done = state["num_timesteps"]
        # A new seed per resume point: the resumed run does not replay the first run's noise.
        model = build_model(cfg, venv, cfg.seed + done)
        _load_tensors(model, tensors, str(out / rundir.CHECKPOINT))
        model.num_timesteps = done
        model._n_updates = state.get("n_updates", 0)
        model.ep_info_buffer = collections.deque(
            state.get("ep_info_buffer", []), maxlen=model._stats_window_size
        )
        model.ep_success_buffer = collections.deque(
            state.get("ep_success_buffer", []), maxlen=model._stats_window_size
        )
        kept = rundir.cut_metrics(out, done)
        say(f"resuming {out} at step {done:,} ({kept} rows of {rundir.METRICS} kept)")
    done_before = model.num_timesteps
    logger = _RunLogger(out, done_before // per, state.get("time_elapsed_s", 0.0))
    logger.restore(state.get("logger_pending", {}))
    model.set_logger(logger)
    to_train = rollout_steps(cfg, done_before)
    if to_train:
        rounded = (
            ""
            if done_before + to_train == cfg.timesteps
            else (
                f", rounded up from {cfg.timesteps:,} to whole rollouts of "
                f"{cfg.n_envs} environments x {cfg.n_steps} steps"
            )
        )
        say(f"training to {done_before + to_train:,} timesteps{rounded}")
    cb = _Checkpoint(
        out,
        cfg,
        signals,
        state.get("time_elapsed_s", 0.0),
        state.get("episodes", []),
        saved_at=done_before if ckpt is not None else None,
    )
    rundir.write_status(out, "running", done_before, checkpoint=ckpt is not None)
    t0 = time.perf_counter()
    status = "done"
    stop: Interrupted | None = None
    try:
        if to_train:
            model.learn(
                to_train,
                callback=cb,
                reset_num_timesteps=ckpt is None,
                progress_bar=progress,
            )
    except Interrupted as e:
        status, stop = "interrupted", e
    wall = time.perf_counter() - t0
    with signals.deferred():
        if stop is None:
            if to_train:
                cb.write(cb.take(), "done")
            else:
                rundir.write_status(out, "done", done_before, checkpoint=True)
            if export_sb3:
                tmp = out / f".{rundir.SB3_EXPORT}.tmp.zip"
                model.save(tmp)
                tmp.replace(out / rundir.SB3_EXPORT)
        else:
            if cb.snapshot is not None and cb.snapshot[1]["num_timesteps"] != cb.saved_at:
                cb.write(cb.snapshot, "interrupted")
            elif cb.saved_at is not None:
                rundir.write_status(out, "interrupted", cb.saved_at, checkpoint=True)
            else:
                rundir.write_status(out, "interrupted", 0, checkpoint=False)
        logger.close()
        if stop is not None:
            rundir.cut_metrics(out, cb.saved_at or 0)
        trained = (cb.saved_at or 0) - done_before if stop else model.num_timesteps - done_before
        eps = list(cb.episodes)
        member = rundir.member_result(
            cfg.seed, rundir.CHECKPOINT, episodes=len(eps),
            final_train_reward=sum(e["r"] for e in eps) / len(eps) if eps else None,
            failure_rate=sum(e["failed"] for e in eps) / len(eps) if eps else None,
        )  # fmt: skip
        results = rundir.results_document(
            "sb3", status, [member],
            num_timesteps=int(cb.saved_at or 0) if stop else int(model.num_timesteps),
            trained_timesteps=int(trained), wall_s=wall,
            env_steps_per_s=(model.num_timesteps - done_before) / wall if wall > 0 else 0.0,
            reward_statistic=rundir.SB3_REWARD_STATISTIC,
        )  # fmt: skip
        rundir.write_results(out, results)
    if stop is not None:
        stop.checkpoint_timesteps = cb.saved_at
        raise stop
    return results


def load_run(run_dir: Path) -> tuple[TrainConfig, Any]:
    """The resolved config and the last checkpointed (at the end: trained) model of a run.

    The model is rebuilt from ``config.yaml`` and its tensors loaded from
    ``checkpoint.safetensors``; nothing is unpickled (``model.zip`` is never read). Raises
    :class:`ConfigError` for a directory that is not a run, a run without a checkpoint yet, a
    damaged checkpoint, or a ``config.yaml`` that no longer matches the checkpoint.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ConfigError("run", str(run_dir), "no such directory")
    cfg = rundir.read_config(run_dir)
    cfg_path = run_dir / rundir.CONFIG
    ckpt = rundir.load_checkpoint(run_dir)
    if ckpt is None:
        pickles = [n for n in (rundir.SB3_EXPORT, "checkpoint.zip") if (run_dir / n).exists()]
        why = (
            f"holds no {rundir.CHECKPOINT}; opsrl never loads {' or '.join(pickles)} "
            "(stable-baselines3 pickles can run code): retrain the run with this opsrl"
            if pickles
            else f"holds no {rundir.CHECKPOINT} yet (training has not finished its first update)"
        )
        raise ConfigError("run", str(run_dir), why)
    tensors, state = ckpt
    rundir.check_config(cfg, state.get("config", {}), "checkpoint", str(cfg_path))
    model = build_model(cfg, None, cfg.seed)
    _load_tensors(model, tensors, str(run_dir / rundir.CHECKPOINT))
    model.num_timesteps = state["num_timesteps"]
    return cfg, model


# --- the Trainer (opsrl.agents.trainers) ---------------------------------------------------


class SB3Trainer:
    """stable-baselines3 PPO behind :class:`opsrl.agents.trainers.Trainer`.

    Several seeds train one after another, each member a run directory of its own
    (``seed_<s>/``) inside run directory ``out``, which holds the marker, the first member's
    ``config.yaml`` and the members' ``results.json``. A grid is refused (the jax trainer
    trains one as one program; here each setting is a run of its own).
    """

    name = "sb3"

    def check(self, cfg: TrainConfig) -> None:
        """Every TrainConfig the config's own checks accept trains here (masking included)."""
        if cfg.trainer != self.name:
            raise ConfigError("trainer", cfg.trainer, f"this is trainer {self.name!r}")

    def train(
        self,
        cfg: TrainConfig,
        out: Path,
        *,
        seeds: Any = None,
        grid: Any = None,
        force: bool = False,
        progress: bool = True,
        report: Callable[[str], None] | None = None,
        export_sb3: bool = False,
        **options: Any,
    ) -> dict[str, Any]:
        """One run (one member), or the members of ``seeds`` x ``grid`` one after another."""
        if options:
            name = next(iter(options))
            raise ConfigError(name, options[name], "is not an option of trainer: sb3 (try jax)")
        self.check(cfg)
        if grid:
            raise ConfigError("grid", dict(grid), "a grid in one program needs trainer: jax; "
                              "with sb3 train each setting as a run of its own")  # fmt: skip
        members = rundir.expand_members(cfg, seeds, None, ())
        if len(members) == 1:
            return train(members[0], out, force=force, progress=progress,
                         export_sb3=export_sb3, report=report)  # fmt: skip
        return self._train_members(members, Path(out), force, progress, export_sb3, report)

    def _train_members(
        self,
        members: list[TrainConfig],
        out: Path,
        force: bool,
        progress: bool,
        export_sb3: bool,
        report: Callable[[str], None] | None,
    ) -> dict[str, Any]:
        rundir.check_out(out, force=force)
        for c in members:
            make_vec_env(c).close()  # validates every member before anything is written
        with rundir.claim(out, force=force):
            members[0].save(out / rundir.CONFIG)
            return self._continue(out, members, progress, export_sb3, report, fresh=True)

    def _continue(
        self,
        out: Path,
        members: list[TrainConfig],
        progress: bool,
        export_sb3: bool,
        report: Callable[[str], None] | None,
        *,
        fresh: bool,
    ) -> dict[str, Any]:
        """Train (or resume) each member in turn, then write the run's marker and results."""
        dirs = rundir.member_dirs(members, ())
        docs = []
        rundir.write_status(out, "running", 0, trainer=self.name)
        for c, rel in zip(members, dirs, strict=True):
            try:
                doc = _train_member(c, out / rel, fresh, progress, export_sb3, report)
            except Interrupted as e:
                e.run_dir = out
                rundir.write_status(out, "interrupted", 0, trainer=self.name)
                raise
            m = doc["members"][0]
            docs.append(doc)
            m.update(dir=rel, policy=f"{rel}/{m['policy']}")
        wall = sum(doc["wall_s"] for doc in docs)
        trained = max(doc["trained_timesteps"] for doc in docs)
        results = rundir.results_document(
            self.name, "done", [doc["members"][0] for doc in docs],
            num_timesteps=min(doc["num_timesteps"] for doc in docs), trained_timesteps=trained,
            wall_s=wall, reward_statistic=rundir.SB3_REWARD_STATISTIC,
            env_steps_per_s=sum(d["trained_timesteps"] for d in docs) / wall if wall else None,
        )  # fmt: skip
        rundir.write_results(out, results)
        rundir.write_status(out, "done", results["num_timesteps"], trainer=self.name)
        return results

    def resume(
        self,
        run_dir: Path,
        timesteps: int | None = None,
        *,
        progress: bool = True,
        report: Callable[[str], None] | None = None,
        cfg: TrainConfig | None = None,
    ) -> dict[str, Any]:
        """Continue run ``run_dir`` (every unfinished member of a multi-member run)."""
        run_dir = Path(run_dir)
        members = _stored_members(run_dir)
        if members is None:
            cfg = cfg or rundir.read_config(run_dir)
            if timesteps is not None:
                cfg = cfg.replace(timesteps=timesteps)
            return train(cfg, run_dir, resume=True, progress=progress, report=report)
        if timesteps is not None:
            members = [c.replace(timesteps=timesteps) for c in members]
        with rundir.open_for_resume(run_dir):
            members[0].save(run_dir / rundir.CONFIG)
            return self._continue(run_dir, members, progress, False, report, fresh=False)

    def load(self, run_dir: Path) -> LoadedRun:
        """The run's PPO as an :class:`~opsrl.agents.policy.SB3Policy`, with its shield."""
        from opsrl.agents.policy import SB3Policy
        from opsrl.agents.trainers import LoadedRun, run_shield

        run_dir = rundir.only_member(Path(run_dir), rundir.CHECKPOINT) if _stored_members(
            Path(run_dir)) else Path(run_dir)  # fmt: skip
        cfg, model = load_run(run_dir)
        name = f"{'shielded ' if cfg.shield else ''}ppo ({run_dir})"
        return LoadedRun(cfg, SB3Policy(model, name=name), run_shield(cfg), run_dir)

    def network(self, run: LoadedRun) -> tuple[list[Any], str]:
        """The loaded PPO's policy network (:func:`policy_layers`)."""
        sb3: Any = run.policy  # an SB3Policy: this trainer loaded it
        return policy_layers(sb3.model)


def policy_layers(model: Any) -> tuple[list[Any], str]:
    """The deterministic policy of an SB3 PPO ``MlpPolicy`` as ``([(W, b)], activation)``.

    Flatten, the policy branch ``mlp_extractor.policy_net`` (no shared layers), then
    ``action_net``; W is (out, in).
    """
    import numpy as np

    pol = model.policy
    names = {torch.nn.Tanh: "tanh", torch.nn.ReLU: "relu"}
    act = names.get(pol.activation_fn)
    if act is None:
        raise ConfigError("activation", pol.activation_fn.__name__, "export supports tanh, relu")
    linears = [m for m in pol.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    linears.append(pol.action_net)
    layers = [
        (m.weight.detach().cpu().numpy().astype(np.float32),
         m.bias.detach().cpu().numpy().astype(np.float32))
        for m in linears
    ]  # fmt: skip
    return layers, act


def _train_member(
    c: TrainConfig,
    d: Path,
    fresh: bool,
    progress: bool,
    export_sb3: bool,
    report: Callable[[str], None] | None,
) -> dict[str, Any]:
    """Train member directory ``d`` anew (``fresh`` or never started), or resume it."""
    st = rundir.read_status(d) or {}
    if fresh or not st:
        return train(c, d, force=True, progress=progress, export_sb3=export_sb3, report=report)
    if st.get("status") == "done" and c.timesteps <= st.get("num_timesteps", 0):
        done = rundir.read_results(d)
        if done is not None:
            return done
    return train(c, d, resume=True, progress=progress, report=report)


def _stored_members(run_dir: Path) -> list[TrainConfig] | None:
    """The members of a multi-member sb3 run (their ``config.yaml``), None for a single run."""
    dirs = sorted(run_dir.glob("seed_*"), key=lambda p: int(p.name[5:]) if p.name[5:].isdigit()
                  else -1)  # fmt: skip
    dirs = [d for d in dirs if (d / rundir.CONFIG).exists()]
    if not dirs:
        return None
    doc = rundir.read_results(run_dir)
    if doc is not None and len(doc["members"]) > 1:
        return [rundir.read_config(run_dir / m["dir"]) for m in doc["members"]]
    return [rundir.read_config(d) for d in dirs]

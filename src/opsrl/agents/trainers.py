"""One trainer interface: train a config into a run directory, resume it, load any run.

Every tool (``opsrl evaluate``, ``plan``, ``export``, ``compare``, the studies, ``report``)
reaches a trained run only through this module: :func:`load_run` reads the run's
``config.yaml`` and hands the directory to the trainer its ``trainer`` field names, which
returns a :class:`LoadedRun` (config, :class:`~opsrl.agents.policy.Policy`, the shield it
trained behind, the directory). :func:`train` dispatches a :class:`~opsrl.config.TrainConfig`
the same way. Two trainers are built in: ``sb3`` (stable-baselines3, :mod:`.ppo`) and ``jax``
(the jitted PPO, :mod:`.jax_ppo`); each module is imported only when its trainer is used, so a
jax run never imports torch or stable-baselines3. A plug-in trainer is registered as tasks are
(:func:`opsrl.tasks.base.register_task`): :func:`register_trainer` in this process, or the
``opsrl.trainers`` entry-point group of an installed package (name -> ``"module:factory"``).

The run directory itself (marker, lock, signals, status, atomic writes, resume checks and the
``results.json`` document) belongs to :mod:`.rundir`, shared by every trainer.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from opsrl.agents import rundir
from opsrl.agents.policy import Policy
from opsrl.config import TrainConfig, add_trainer_name, remove_trainer_name
from opsrl.tasks.base import ConfigError, load_object

Layers = list[tuple[NDArray[np.float32], NDArray[np.float32]]]
"""A feed-forward policy as ``[(W (out, in), b (out,))]``; the last layer's argmax is the mode."""


@dataclass(frozen=True)
class LoadedRun:
    """A trained run as every tool needs it.

    Attributes:
        cfg: the run's resolved ``config.yaml``.
        policy: its policy (deterministic), a :class:`~opsrl.agents.policy.Policy`.
        shield: the runtime shield it trained behind (file or default lambda-shield), or None.
        run_dir: the directory loaded (a run, or one member ``seed_<s>/`` / ``member_<k>/``).
    """

    cfg: TrainConfig
    policy: Policy
    shield: Any | None
    run_dir: Path

    def network(self) -> tuple[Layers, str]:
        """The policy network as ``(layers, activation)`` (what ``opsrl export`` writes)."""
        return get_trainer(self.cfg.trainer).network(self)


@runtime_checkable
class Trainer(Protocol):
    """What a trainer implements (the built-ins: ``ppo.SB3Trainer``, ``jax_ppo.JaxTrainer``)."""

    name: str

    def check(self, cfg: TrainConfig) -> None:
        """ConfigError naming the field when this trainer cannot do what ``cfg`` asks."""

    def train(
        self,
        cfg: TrainConfig,
        out: Path,
        *,
        seeds: Sequence[int] | None = None,
        grid: Mapping[str, Sequence[float]] | None = None,
        force: bool = False,
        progress: bool = True,
        report: Callable[[str], None] | None = None,
        **options: Any,
    ) -> dict[str, Any]:
        """Train ``cfg`` (x ``grid`` x ``seeds``: the members) into run directory ``out``.

        Returns the ``results.json`` document (:func:`opsrl.agents.rundir.results_document`).
        ``options`` are the trainer's own keywords (ConfigError for one it does not take).
        """

    def resume(
        self,
        run_dir: Path,
        timesteps: int | None = None,
        *,
        progress: bool = True,
        report: Callable[[str], None] | None = None,
        cfg: TrainConfig | None = None,
    ) -> dict[str, Any]:
        """Continue run ``run_dir`` (to ``timesteps`` if given); returns its results document.

        ``cfg``: the config to continue with (checked against the stored run; default: the
        stored one).
        """

    def load(self, run_dir: Path) -> LoadedRun:
        """The run (or member) directory ``run_dir`` as a :class:`LoadedRun`."""

    def network(self, run: LoadedRun) -> tuple[Layers, str]:
        """The loaded policy's network as ``(layers, activation)``."""


BUILTIN_TRAINERS: dict[str, str] = {  # the names of opsrl.config.BUILTIN_TRAINERS
    "sb3": "opsrl.agents.ppo:SB3Trainer",
    "jax": "opsrl.agents.jax_ppo:JaxTrainer",
}
_REGISTERED: dict[str, str | Callable[[], Trainer]] = {}
_LOADED: dict[str, Trainer] = {}


def register_trainer(name: str, factory: str | Callable[[], Trainer]) -> None:
    """Register (or replace) a trainer.

    ``factory`` is a no-argument callable returning the :class:`Trainer`, or its
    ``"package.module:function"`` (imported on first use).
    """
    _REGISTERED[name] = factory
    _LOADED.pop(name, None)
    add_trainer_name(name)  # a TrainConfig may now name it


def _entry_points() -> dict[str, str]:
    """Trainer name -> "module:factory" of the ``opsrl.trainers`` entry-point group."""
    return {ep.name: ep.value for ep in entry_points(group="opsrl.trainers")}


def trainer_names() -> list[str]:
    """Every trainer: built-ins, entry-point plugins and trainers registered in this process."""
    return sorted({*BUILTIN_TRAINERS, *_entry_points(), *_REGISTERED})


def unregister_trainer(name: str) -> None:
    """Forget a trainer registered with :func:`register_trainer` (tests, plug-in reloads)."""
    _REGISTERED.pop(name, None)
    _LOADED.pop(name, None)
    remove_trainer_name(name)


def get_trainer(name: str) -> Trainer:
    """The trainer registered under ``name`` (ConfigError naming the known ones)."""
    if name in _LOADED:
        return _LOADED[name]
    factory = _REGISTERED.get(name) or BUILTIN_TRAINERS.get(name) or _entry_points().get(name)
    if factory is None:
        raise ConfigError("trainer", name, f"known trainers: {trainer_names()}")
    trainer = (load_object(factory) if isinstance(factory, str) else factory)()
    if not isinstance(trainer, Trainer) or trainer.name != name:
        raise ConfigError(
            "trainer", name, f"its factory {factory!r} returned {trainer!r:.80}, not a Trainer "
            f"named {name!r}",
        )  # fmt: skip
    _LOADED[name] = trainer
    return trainer


def train(
    cfg: TrainConfig,
    out: Path,
    *,
    seeds: Sequence[int] | None = None,
    grid: Mapping[str, Sequence[float]] | None = None,
    force: bool = False,
    progress: bool = True,
    report: Callable[[str], None] | None = None,
    **options: Any,
) -> dict[str, Any]:
    """Train ``cfg`` with the trainer ``cfg.trainer`` names (after :meth:`Trainer.check`)."""
    trainer = get_trainer(cfg.trainer)
    trainer.check(cfg)
    return trainer.train(
        cfg, Path(out), seeds=seeds, grid=grid, force=force, progress=progress, report=report,
        **options,
    )  # fmt: skip


def stored_trainer(run_dir: Path) -> Trainer:
    """The trainer that wrote run (or member) directory ``run_dir``: its config's ``trainer``."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ConfigError("run", str(run_dir), "no such directory")
    return get_trainer(rundir.read_config(run_dir).trainer)


def resume(
    run_dir: Path,
    timesteps: int | None = None,
    *,
    progress: bool = True,
    report: Callable[[str], None] | None = None,
    cfg: TrainConfig | None = None,
) -> dict[str, Any]:
    """Continue run ``run_dir`` with the trainer that wrote it (:meth:`Trainer.resume`)."""
    trainer = stored_trainer(run_dir)
    return trainer.resume(Path(run_dir), timesteps, progress=progress, report=report, cfg=cfg)


def load_run(path: Path) -> LoadedRun:
    """Load a run directory, or one member (``seed_<s>/``, ``member_<k>/``) of a multi-member run.

    Dispatches on the stored config's ``trainer``; the trainer checks that the directory is a
    run it wrote (ConfigError naming the file otherwise, never a traceback). A run's
    ``results.json``, when there is one, is read by the versioned reader
    (:func:`opsrl.agents.rundir.read_results`) so an unreadable one is refused by name.
    """
    path = Path(path)
    trainer = stored_trainer(path)
    rundir.read_results(path)  # validates (or converts an old layout), else one ConfigError
    return trainer.load(path)


def run_shield(cfg: TrainConfig) -> Any | None:
    """The runtime shield a config trains behind.

    Its shield file, the default lambda-shield (``shield: true``), or None.
    """
    if cfg.shield_file is not None:
        from opsrl.envs.shield_workflow import task_shield_from_file

        return task_shield_from_file(cfg.shield_file, cfg.task)
    if not cfg.shield:
        return None
    return default_shield(cfg.task, float(cfg.shield_lambda))


@functools.lru_cache(maxsize=32)
def default_shield(task: str, lam: float) -> Any:
    """:func:`opsrl.envs.shielding.default_shield`, without importing that module.

    It wraps stable-baselines3 VecEnvs, so importing it imports torch; a jax run loads
    without either. The same synthesis: the task's safety model solved for ``G !fail``.
    """
    from opsrl.shields.synthesis import synthesize
    from opsrl.tasks.base import get_task

    shield, _, _ = synthesize(get_task(task).safety_model(), lam)
    return shield

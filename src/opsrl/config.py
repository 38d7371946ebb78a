"""Training configuration: one validated, frozen dataclass, loadable from YAML.

Defaults are the paper's Table 3 baseline and the stable-baselines PPO2 update the paper
used (4 minibatches, 4 epochs, lr 2.5e-4, GAE 0.95, vf coef 0.5, max grad norm 0.5).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from opsrl.tasks.base import ConfigError, get_task

BUILTIN_TRAINERS = ("sb3", "jax")
"""The trainers opsrl ships (:mod:`opsrl.agents.trainers` holds their implementations)."""
_TRAINER_NAMES: set[str] = set()


def add_trainer_name(name: str) -> None:
    """Make ``name`` a valid ``trainer``.

    :func:`opsrl.agents.trainers.register_trainer` records it here, so a config naming a
    plug-in trainer is accepted.
    """
    _TRAINER_NAMES.add(name)


def remove_trainer_name(name: str) -> None:
    """Undo :func:`add_trainer_name`."""
    _TRAINER_NAMES.discard(name)


def trainer_names() -> list[str]:
    """Every valid ``trainer``: built-ins, the ``opsrl.trainers`` entry points, registered."""
    from importlib.metadata import entry_points

    plugins = {ep.name for ep in entry_points(group="opsrl.trainers")}
    return sorted({*BUILTIN_TRAINERS, *plugins, *_TRAINER_NAMES})


MAX_TIMESTEPS = 1_000_000_000
"""Largest ``timesteps`` accepted: about 16 hours at the ~17,000 env steps/s PPO trains here
(README, benchmark table); a longer run is a mistake more often than a plan."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (saved resolved as ``config.yaml``)."""

    task: str = "stationkeep"
    """Registered task name (``stationkeep``, ``leo`` or a plugin's, ``opsrl.tasks.base``)."""
    obs_model: str = "ldr"
    """One of the task's observation models (paper Sec. III.A.1; stationkeep: ``full``,
    ``error_vector``, ``ldr``; leo: ``full``, ``ldr``)."""
    backend: str | None = None
    """Task backend; None picks the task's default."""
    timesteps: int = 300_000
    """Environment decisions to train for (all environments together)."""
    seed: int = 0
    """Seeds torch, the policy's sampling and every environment's generator."""
    n_envs: int = 24
    """Parallel environments (paper: 24), batched in one backend call."""
    gamma: float = 0.99
    """Discount factor (Table 3)."""
    n_steps: int = 64
    """Rollout length per environment (Table 3 'batch size')."""
    clip_range: float = 0.3
    """PPO clip epsilon (Table 3)."""
    ent_coef: float = 0.1
    """Entropy coefficient (Table 3)."""
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden layers of policy and value networks (Table 3)."""
    learning_rate: float = 2.5e-4
    """Adam learning rate (stable-baselines PPO2 default)."""
    n_minibatches: int = 4
    """Minibatches per epoch (PPO2's nminibatches); minibatch = n_envs * n_steps / this."""
    n_epochs: int = 4
    """Optimisation epochs per rollout (PPO2's noptepochs)."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    vf_coef: float = 0.5
    """Value-loss coefficient c1 of Eq. 4."""
    max_grad_norm: float = 0.5
    """Gradient clipping."""
    torch_threads: int = 1
    """Torch intra-op threads; one was measured 2-3x faster than two for a 64x64 policy."""
    checkpoint_every: int = 100_000
    """Save a resumable checkpoint every this many timesteps (0: only at the end / Ctrl-C)."""
    task_params: dict[str, Any] = field(default_factory=dict)
    """Overrides of the task's nominal parameters, e.g. ``{j2_scale: 10}``."""
    shield: bool = False
    """Train (and evaluate) behind the task's post-posed shield: shielded PPO (paper S-DRL)."""
    shield_lambda: float = 1.0
    """lambda of the lambda-shield: allow a iff value(s, a) >= lambda * max_b value(s, b)."""
    shield_file: str | None = None
    """Shield file (``opsrl shield synth``: synthesised, PRISM-imported or for a spec) to run
    behind instead of the task's default shield; implies ``shield``, and its own lambda
    applies. One made for another task or abstraction is refused."""
    intervention_penalty: float = 0.0
    """Subtracted from the reward of every decision in which the shield replaced the mode."""
    action_masking: bool = False
    """Preemptive shield: sb3-contrib MaskablePPO never samples disallowed modes."""
    trainer: str = "sb3"
    """``sb3`` (stable-baselines3) or ``jax`` (the jitted trainer of opsrl.agents.jax_ppo)."""

    def __post_init__(self) -> None:
        """Validate every field; a bad one raises :class:`ConfigError` naming it."""
        self._check_types()
        self._check_numbers()
        self._check_shapes()
        self._check_shield_and_trainer()
        self._check_task_params()

    def _check_types(self) -> None:
        """Strings and booleans are what they claim; the task and observation model exist."""
        for name in ("task", "obs_model"):
            if not isinstance(getattr(self, name), str):
                raise ConfigError(name, getattr(self, name), "must be a string")
        if self.backend is not None and not isinstance(self.backend, str):
            raise ConfigError("backend", self.backend, "must be a string (or null: default)")
        for name in ("shield", "action_masking"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(name, getattr(self, name), "must be true or false")
        get_task(self.task).check_obs_model(self.obs_model)  # ConfigError names unknown tasks

    def _check_numbers(self) -> None:
        """Integer and real hyperparameters are numbers in their ranges (Table 3's ranges)."""
        ints = {
            "timesteps": 1,
            "n_envs": 1,
            "n_steps": 2,
            "n_minibatches": 1,
            "n_epochs": 1,
            "torch_threads": 1,
            "checkpoint_every": 0,
            "seed": 0,
        }
        for name, lo in ints.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise ConfigError(name, v, "must be an integer")
            if v < lo:
                raise ConfigError(name, v, f"must be >= {lo}")
        if self.timesteps > MAX_TIMESTEPS:
            raise ConfigError(
                "timesteps",
                self.timesteps,
                f"must be <= {MAX_TIMESTEPS:,} (about {self.timesteps / 17_000 / 3600:,.0f} h "
                "at ~17,000 env steps/s; opsrl.config.MAX_TIMESTEPS)",
            )
        floats = {
            "gamma": (0.0, 1.0),
            "clip_range": (0.0, 1.0),
            "ent_coef": (0.0, math.inf),
            "learning_rate": (0.0, 1.0),
            "gae_lambda": (0.0, 1.0),
            "vf_coef": (0.0, math.inf),
            "max_grad_norm": (0.0, math.inf),
        }
        for name, (low, high) in floats.items():
            x = getattr(self, name)
            if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
                raise ConfigError(name, x, "must be a finite number")
            if not low <= x <= high:
                raise ConfigError(name, x, f"must be in [{low}, {high}]")

    def _check_shapes(self) -> None:
        """The network is a list of widths; minibatches divide the rollout."""
        if (
            not isinstance(self.net_arch, tuple)
            or not self.net_arch
            or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in self.net_arch)
        ):
            raise ConfigError(
                "net_arch", self.net_arch, "must be a list of positive layer widths, e.g. [64, 64]"
            )
        if (self.n_envs * self.n_steps) % self.n_minibatches:
            raise ConfigError(
                "n_minibatches",
                self.n_minibatches,
                f"must divide n_envs * n_steps = {self.n_envs * self.n_steps}",
            )

    def _check_shield_and_trainer(self) -> None:
        """Shield options agree with each other and with the trainer."""
        for name in ("shield_lambda", "intervention_penalty"):
            x = getattr(self, name)
            if isinstance(x, bool) or not isinstance(x, int | float):
                raise ConfigError(name, x, "must be a number")
        if not 0.0 <= float(self.shield_lambda) <= 1.0:
            raise ConfigError("shield_lambda", self.shield_lambda, "must be in [0, 1]")
        if not (math.isfinite(self.intervention_penalty) and self.intervention_penalty >= 0):
            raise ConfigError("intervention_penalty", self.intervention_penalty, "must be >= 0")
        if self.trainer not in BUILTIN_TRAINERS and self.trainer not in trainer_names():
            raise ConfigError("trainer", self.trainer, f"known trainers: {trainer_names()}")
        if self.shield_file is not None:
            if not isinstance(self.shield_file, str) or not self.shield_file:
                raise ConfigError("shield_file", self.shield_file, "must be a file path")
            if self.shield_lambda != 1.0:
                raise ConfigError(
                    "shield_lambda", self.shield_lambda, "does not apply with shield_file "
                    "(the file holds its own lambda)",
                )  # fmt: skip
        if self.action_masking and not (self.shield or self.shield_file):
            raise ConfigError("action_masking", True, "needs shield: true (or shield_file)")

    def _check_task_params(self) -> None:
        """Task parameter overrides are valid now, not halfway through a run."""
        if not isinstance(self.task_params, dict):
            raise ConfigError("task_params", self.task_params, "must be a mapping")
        params = get_task(self.task).params_type.nominal()
        params.replace(**self.task_params)

    @property
    def batch_size(self) -> int:
        """Minibatch size handed to stable-baselines3."""
        return self.n_envs * self.n_steps // self.n_minibatches

    def to_dict(self) -> dict[str, Any]:
        """Plain data (``config.yaml``): every field, ``net_arch`` as a list."""
        d = dataclasses.asdict(self)
        d["net_arch"] = list(self.net_arch)
        return d

    def replace(self, **changes: Any) -> TrainConfig:
        """A copy with some fields changed, validated like a loaded config."""
        return from_dict({**self.to_dict(), **changes})

    def save(self, path: Path) -> None:
        """Write the config as YAML to ``path`` (through a temporary file, then renamed)."""
        tmp = path.with_suffix(".tmp")
        tmp.write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))
        tmp.replace(path)


def from_dict(d: dict[str, Any], source: str = "config") -> TrainConfig:
    """Build a config from a plain mapping; unknown keys raise :class:`ConfigError`."""
    if not isinstance(d, dict):
        raise ConfigError(source, d, "must be a mapping of field: value")
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    for k in d:
        if k not in names:
            raise ConfigError(k, d[k], f"unknown field in {source}; fields: {sorted(names)}")
    d = dict(d)
    if "net_arch" in d and isinstance(d["net_arch"], list | tuple):
        d["net_arch"] = tuple(d["net_arch"])
    if d.get("task_params") is None:
        d.pop("task_params", None)
    return TrainConfig(**d)


def load_yaml(path: Path) -> dict[str, Any]:
    """Read a YAML mapping; malformed files raise ConfigError naming the file and line."""
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError as e:
        raise ConfigError("config", str(path), "file not found") from e
    except UnicodeDecodeError as e:
        raise ConfigError(
            "config",
            str(path),
            f"not a text (UTF-8) YAML file: byte {e.start} is {e.object[e.start]:#04x}",
        ) from e
    except OSError as e:
        raise ConfigError("config", str(path), f"cannot read: {e.strerror or e}") from e
    except yaml.reader.ReaderError as e:
        raise ConfigError(
            "config",
            str(path),
            f"not a text YAML file: character {e.character!r} at byte {e.position}",
        ) from e
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "unknown line"
        raise ConfigError("config", str(path), f"malformed YAML at {where}: {e}") from e
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError("config", str(path), "must contain a mapping of field: value")
    return data

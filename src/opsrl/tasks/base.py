"""The task protocol: a task is data plus pure, batched functions.

A *task* (stationkeeping, LEO health...) declares its modes, observation models, failure
reasons and parameter type. A *backend* advances a batch of N spacecraft one decision
interval under N chosen modes. Pure backends are written against an array namespace ``xp``
(numpy or jax.numpy): no in-place mutation, branches as ``where``, randomness passed in as
arrays. Everything in :mod:`opsrl.envs`, :mod:`opsrl.shields` and :mod:`opsrl.agents` is generic
over this protocol.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

State = Any  # a NamedTuple of arrays shaped (N, ...)
P = TypeVar("P", bound="Params")


class ConfigError(ValueError):
    """Bad user input: names the offending field and value. The CLI maps it to exit code 2."""

    def __init__(self, field: str, value: object, why: str) -> None:
        self.field, self.value, self.why = field, value, why
        super().__init__(f"{field}={value!r}: {why}")


@dataclass(frozen=True)
class Params:
    """Base of every task's frozen parameter dataclass (SI-style units in field names).

    Subclasses list their numeric fields in ``_positive`` / ``_non_negative`` so that
    ``__post_init__`` rejects NaN and out-of-range values with a :class:`ConfigError`.
    """

    _positive: ClassVar[tuple[str, ...]] = ()
    _non_negative: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if not f.init:
                continue
            v = getattr(self, f.name)
            numeric = isinstance(f.default, int | float) and not isinstance(f.default, bool)
            if numeric and (isinstance(v, bool) or not isinstance(v, numbers.Real)):
                raise ConfigError(f.name, v, "must be a number")
            if isinstance(v, bool) or not isinstance(v, int | float):
                continue
            if not math.isfinite(v):
                raise ConfigError(f.name, v, "must be a finite number")
            if f.name in self._positive and v <= 0:
                raise ConfigError(f.name, v, "must be > 0")
            if f.name in self._non_negative and v < 0:
                raise ConfigError(f.name, v, "must be >= 0")

        ic = getattr(self, "ic", None)
        if ic is not None and ic not in ("demo", "random"):
            raise ConfigError("ic", ic, "must be 'demo' or 'random'")

    def check_divides(self, step_field: str, total_field: str) -> None:
        """ConfigError unless the time step ``step_field`` divides ``total_field``."""
        step, total = getattr(self, step_field), getattr(self, total_field)
        ratio = total / step
        if abs(ratio - round(ratio)) > 1e-9:
            raise ConfigError(step_field, step, f"must divide {total_field}={total}")

    @classmethod
    def nominal(cls: type[P]) -> P:
        """Nominal physics with random initial conditions (training, Table 4 'Random')."""
        return cls()

    @classmethod
    def demonstration(cls: type[P]) -> P:
        """Nominal physics with the fixed demonstration IC (Table 4 'Demonstration')."""
        return cls(ic="demo")  # type: ignore[call-arg]

    def replace(self: P, **changes: Any) -> P:
        """A copy with some fields changed (validated). Unknown fields raise ConfigError."""
        names = {f.name for f in dataclasses.fields(self) if f.init}
        for k in changes:
            if k not in names:
                raise ConfigError(k, changes[k], f"unknown parameter of {type(self).__name__}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}


class StepOut(NamedTuple):
    """What one decision interval returns besides the new state (arrays shaped (N,))."""

    reward: Any
    failure: Any  # int code, 0 = no failure; index into Task.failure_reasons
    info: Mapping[str, Any]
    obs: Any  # (N, dim) float32 observation of the new state


class Backend(Protocol):
    """Advances a batch of N spacecraft one decision interval (design.md, Tasks and backends)."""

    params: Params

    def initial_state(self, ics: Sequence[Any]) -> State:
        """Stack one initial condition per spacecraft into a batched state (numpy)."""
        ...

    def step(
        self, state: State, modes: NDArray[np.int64], noise: NDArray[np.float64], obs_model: str
    ) -> tuple[State, StepOut]:
        """Advance every spacecraft one decision under its mode; noise is (N, task.noise_dim).

        The returned StepOut carries the observation of the new state under ``obs_model``."""
        ...

    def observe(self, state: State, obs_model: str) -> NDArray[np.float32]:
        """Observation (N, dim) of the named model; never exposes unobservable truth."""
        ...

    def summary(self, state: State) -> dict[str, NDArray[Any]]:
        """Plain-data state summary for ``info`` and for shields' abstractions."""
        ...


@dataclass(frozen=True)
class Task:
    """Static description of a reference problem.

    Attributes:
        name: short id used on the command line (``stationkeep``, ``leo``).
        mode_names: the operational modes, i.e. the discrete actions, in action order.
        obs_dims: observation model name -> dimension.
        failure_reasons: index 0 is ``"none"``; others name why an episode failed.
        params_type: the task's frozen :class:`Params` subclass.
        backends: backend name -> factory ``(params, n_envs) -> Backend``.
        default_backend: the backend used when none is named.
        noise_dim: standard normals drawn per spacecraft per step (0: deterministic).
        noise_modes: modes that consume noise (others get zeros, saving random draws).
        process_backends: backends that hold one simulation per process (Basilisk); batched
            training runs them in subprocess vector environments.
    """

    name: str
    mode_names: tuple[str, ...]
    obs_dims: Mapping[str, int]
    failure_reasons: tuple[str, ...]
    params_type: type[Params]
    backends: Mapping[str, Callable[[Any, int], Any]]
    default_backend: str
    noise_dim: int = 0
    noise_modes: frozenset[int] = frozenset()
    process_backends: frozenset[str] = frozenset()

    @property
    def n_modes(self) -> int:
        return len(self.mode_names)

    def check_obs_model(self, obs_model: str) -> None:
        if obs_model not in self.obs_dims:
            raise ConfigError(
                "obs_model",
                obs_model,
                f"task {self.name!r} has observation models {sorted(self.obs_dims)}",
            )

    def make_backend(self, params: Params, n_envs: int, backend: str | None = None) -> Backend:
        name = backend or self.default_backend
        if name not in self.backends:
            raise ConfigError(
                "backend", name, f"task {self.name!r} has backends {sorted(self.backends)}"
            )
        return self.backends[name](params, n_envs)


_TASKS: dict[str, Callable[[], Task]] = {}


def register_task(name: str, factory: Callable[[], Task]) -> None:
    _TASKS[name] = factory


def get_task(name: str) -> Task:
    """The task registered under ``name`` (imports its module lazily)."""
    _ensure_builtin_tasks()
    if name not in _TASKS:
        raise ConfigError("task", name, f"known tasks: {sorted(_TASKS)}")
    return _TASKS[name]()


def task_names() -> list[str]:
    _ensure_builtin_tasks()
    return sorted(_TASKS)


def _ensure_builtin_tasks() -> None:
    if "stationkeep" not in _TASKS:
        from opsrl.tasks.stationkeep import task as _sk  # noqa: F401
    if "leo" not in _TASKS:
        from opsrl.tasks.leo import task as _leo  # noqa: F401

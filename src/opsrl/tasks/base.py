"""The task protocol: a task is data plus pure, batched functions.

A *task* (stationkeeping, LEO health...) declares its modes, observation models, failure
reasons, parameter type, safety model, Gymnasium ids and command-line tools: it is the only
extension point (design.md, Extension and layering). A *backend* advances a batch of N
spacecraft one decision interval under N chosen modes. Pure backends are written against an
array namespace ``xp`` (numpy or jax.numpy): no in-place mutation, branches as ``where``,
randomness passed in as arrays. Everything in :mod:`opsrl.envs`, :mod:`opsrl.shields` and
:mod:`opsrl.agents` is generic over this protocol.

The registry: built-in tasks are listed once in :data:`opsrl.tasks.BUILTIN_TASKS` (name ->
``"module:factory"``, imported on first use); third-party packages add theirs through the
``opsrl.tasks`` entry-point group (``name = "package.module:make_task"``), and code can call
:func:`register_task`. :func:`task_names` and :func:`get_task` see all three.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import numbers
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, ClassVar, NamedTuple, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from opsrl.errors import ConfigError
from opsrl.tasks import BUILTIN_TASKS
from opsrl.tasks.observation import ObservationModels

State = Any  # a NamedTuple of arrays shaped (N, ...)
P = TypeVar("P", bound="Params")


@dataclass(frozen=True)
class Params:
    """Base of every task's frozen parameter dataclass (SI-style units in field names).

    Subclasses list their numeric fields in ``_positive`` / ``_non_negative`` so that
    ``__post_init__`` rejects NaN and out-of-range values with a :class:`ConfigError`.

    Fields the tools read when a task declares them: ``n_decisions`` (required), ``ic``
    (``"demo"`` / ``"random"``: which ICs :meth:`sample` draws), ``decision_dt_s`` (seconds
    per decision: ``opsrl plan`` times a procedure's intervals with it), ``orbit_period_s``
    or a ``mean_motion_rad_s`` property (``--horizon <k>orbits``), ``epoch_utc``.
    Sampling bounds of random ICs are fields too, read by :meth:`sample` and by the task's
    functional form (:attr:`Task.functional`) alike.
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

    @property
    def n_decisions(self) -> int:
        """Decisions per episode: episodes are truncated after this many.

        A dataclass field of every task's Params.
        """
        raise NotImplementedError(
            f"{type(self).__name__} must declare n_decisions (decisions per episode)"
        )

    def demonstration_ic(self) -> Any:
        """The fixed demonstration initial condition of one spacecraft (Table 4)."""
        raise NotImplementedError(
            f"{type(self).__name__} must define demonstration_ic() (the Table 4 IC)"
        )

    def sample(self, rng: np.random.Generator) -> Any:
        """One spacecraft's initial condition.

        :meth:`demonstration_ic` when ``ic='demo'``, else drawn with ``rng`` (the only source
        of randomness). Backends stack them.
        """
        raise NotImplementedError(
            f"{type(self).__name__} must define sample(rng) (one initial condition)"
        )

    def replace(self: P, **changes: Any) -> P:
        """A copy with some fields changed (validated). Unknown fields raise ConfigError."""
        names = {f.name for f in dataclasses.fields(self) if f.init}
        for k in changes:
            if k not in names:
                raise ConfigError(k, changes[k], f"unknown parameter of {type(self).__name__}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The init fields by name (what :meth:`replace` and a config's ``task_params`` take)."""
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

        The returned StepOut carries the observation of the new state under ``obs_model``.
        """
        ...

    def observe(self, state: State, obs_model: str) -> NDArray[np.float32]:
        """Observation (N, dim) of the named model; never exposes unobservable truth."""
        ...

    def summary(self, state: State) -> dict[str, NDArray[Any]]:
        """Plain-data state summary for ``info`` and for shields' abstractions."""
        ...


def parse_param(text: str, params_type: type[Params]) -> tuple[str, Any]:
    """``NAME=VALUE`` -> (name, value typed like the ``params_type`` field); ConfigError else.

    Numbers for numeric fields, ``true``/``false`` for booleans, comma-separated numbers for
    vectors (``panel_normal_b=0,1,0``), text for the rest (``ic=demo``). The value's range is
    checked when the parameters are built (:meth:`Params.replace`). Used by ``opsrl train``
    and ``opsrl evaluate --param`` (e.g. ``--param j2_scale=100``, paper Table 5).
    """
    name, sep, raw = text.partition("=")
    name, raw = name.strip(), raw.strip()
    if not sep or not name:
        raise ConfigError("param", text, "expected NAME=VALUE, e.g. mass_kg=200")
    fields = {f.name: f for f in dataclasses.fields(params_type) if f.init}
    if name not in fields:
        raise ConfigError(name, raw, f"unknown parameter of {params_type.__name__}")
    default = fields[name].default
    try:
        value: Any
        if isinstance(default, bool):
            if raw.lower() not in ("true", "false", "1", "0"):
                raise ValueError
            value = raw.lower() in ("true", "1")
        elif isinstance(default, int):
            value = int(raw)
        elif isinstance(default, float):
            value = float(raw)
        elif isinstance(default, tuple):
            value = tuple(float(x) for x in raw.split(","))
        else:
            value = raw
    except ValueError:
        kind = type(default).__name__
        raise ConfigError(name, raw, f"not a valid {kind} value") from None
    return name, value


def load_object(target: str) -> Any:
    """The object a ``"package.module:attribute"`` string names (imported now)."""
    module, sep, attr = target.partition(":")
    if not sep or not module or not attr:
        raise ValueError(f"{target!r}: expected 'package.module:attribute'")
    obj: Any = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


class EnvId(NamedTuple):
    """A Gymnasium id of a task (registered by :mod:`opsrl.envs.registration`).

    ``backend`` None is the task's default; ``vector`` adds a ``vector_entry_point`` (the
    batched backend steps all environments in one call).
    """

    id: str
    backend: str | None = None
    vector: bool = True


class Tool(NamedTuple):
    """A task's command-line tool, run as ``opsrl <name> <task> [options]``.

    ``target`` is ``"package.module:function"``, a ``function(argv: list[str]) -> int``
    imported only when the tool runs; ``help`` is its one-line description.
    """

    target: str
    help: str = ""


class StartStates(NamedTuple):
    """How a task reads and writes a user's start-state file (``opsrl plan --start FILE``).

    ``schema`` is the published JSON Schema, as ``"package:file.json"`` package data; ``load``
    and ``dump`` are ``"package.module:function"``: ``load(doc, params) -> (params, ic)`` turns
    a schema-valid document into the task parameters it implies (e.g. the epoch) and one
    initial condition; ``dump(ic, params) -> doc`` writes an initial condition back, so a
    procedure carries its start state as the same document.
    """

    schema: str
    load: str
    dump: str


@dataclass(frozen=True)
class FunctionalEnv:
    """A task's batched episode as pure functions over JAX arrays (the jitted fast path).

    What a task's :attr:`Task.functional` factory returns, for :mod:`opsrl.agents.jax_envs`
    to adapt (``--trainer jax``). All functions are traced by ``jax.jit`` (and ``vmap`` over
    seeds): written against ``jax.numpy`` and ``jax.random``, no Python side effects.

    Attributes:
        obs_dim: dimension of the observation model the factory was asked for.
        max_steps: decisions per episode (episodes are truncated after this many).
        sample: ``(key, n) -> (state, obs)``: n initial conditions drawn with the jax
            ``key`` (the distribution of :meth:`Params.sample`) and their observations.
        noise: ``(key, n) -> (n, noise_dim)`` float64, the random input of one step.
        step: ``(state, modes, noise) -> (state, obs, reward, failure)``: one decision
            interval of all n spacecraft (failure an int code, 0 none).
        summary: ``state -> {key: (n,) array}``, at least the keys the task's shield
            abstraction reads (the Gymnasium backend's ``summary`` keys and units).
    """

    obs_dim: int
    max_steps: int
    sample: Callable[[Any, int], tuple[Any, Any]]
    noise: Callable[[Any, int], Any]
    step: Callable[[Any, Any, Any], tuple[Any, Any, Any, Any]]
    summary: Callable[[Any], dict[str, Any]]


FunctionalFactory = Callable[[Any, str, Any, int, int], FunctionalEnv]
"""``(params, obs_model, backend, seed, ic_pool) -> FunctionalEnv`` (:attr:`Task.functional`)."""


EVAL_SEED = 1000
"""First evaluation seed of every study: episode ``i`` of an evaluation uses seed ``EVAL_SEED +
i`` (the noise seed on the demonstration IC, the IC's seed on random ICs), so every agent meets
the same episodes; training seeds count from 0 and never reach it."""


@dataclass(frozen=True)
class CompareBudget:
    """Budget of one ``opsrl compare`` (paper Table 4) on a task, for one preset name."""

    ppo_timesteps: int
    """Decisions per PPO run (plain and shielded)."""
    ga_generations: int
    """GA generations after generation 0 (population 24, Table 2)."""
    ga_noise_seeds: int = 8
    """Noise seeds per GA fitness on noisy tasks (see :mod:`opsrl.agents.timeline_ga`)."""
    episodes: int = 100
    """Evaluation episodes per agent and IC set (Table 4: 100)."""
    process_episodes: int = 10
    """Episodes per agent, training seed and IC set on the process backend (Basilisk)."""
    seeds: int = 1
    """Training seeds of PPO and shielded PPO (``opsrl compare`` without ``--seed(s)``)."""
    ga_seeds: int = 1
    """Seeds of the timeline GA (the first ``ga_seeds`` training seeds; at most ``seeds``)."""
    process_demo: bool = True
    """Re-evaluate the demonstration IC on the process backend too (else random ICs only)."""


class RobustnessAxis(NamedTuple):
    """One parameter axis of the robustness grid (paper Table 5, Figs. 12-13).

    ``name`` is a field of the task's :class:`Params`; the grid spans ``low``..``high``
    (log-spaced when ``log``); ``nominal`` is the parameter's nominal value (the GP's
    reference point).
    """

    name: str
    low: float
    high: float
    log: bool
    nominal: float


@dataclass(frozen=True)
class StudyPresets:
    """What the studies of :mod:`opsrl.studies` need of a task (declared by the task).

    Attributes:
        compare: preset name (``quick``, ``paper``) -> budget of ``opsrl compare``; a preset
            the task does not list is a ConfigError naming the task.
        robustness_axes: the two parameter axes of ``opsrl study robustness`` (Table 5);
            empty: the task has no robustness grid.
        process_grids: grid name -> parameter points re-evaluated on the task's process
            backend (:attr:`Task.process_backends`, e.g. Basilisk) beside the fast one.
        intrinsic_dim_obs_models: observation models the intrinsic-dimension survey
            (Table 6) trains on when none is named.
        paper_table4: agent -> (demonstration, random) mean reward published in the paper's
            Table 4, shown beside a compare's results (empty: none published).
    """

    compare: Mapping[str, CompareBudget] = field(default_factory=dict)
    robustness_axes: tuple[RobustnessAxis, ...] = ()
    process_grids: Mapping[str, tuple[dict[str, float], ...]] = field(default_factory=dict)
    intrinsic_dim_obs_models: tuple[str, ...] = ("ldr",)
    paper_table4: Mapping[str, tuple[float, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.robustness_axes and len(self.robustness_axes) != 2:
            raise ValueError(f"robustness_axes: two axes (Table 5), got {self.robustness_axes}")


@dataclass(frozen=True)
class Task:
    """Static description of a reference problem: everything a tool needs to run on it.

    Attributes:
        name: short id used on the command line (``stationkeep``, ``leo``).
        mode_names: the operational modes, i.e. the discrete actions, in action order.
        observations: the declared observation models (:mod:`opsrl.tasks.observation`);
            ``obs_dims`` and the inverse used by the heuristic derive from them.
        failure_reasons: index 0 is ``"none"``; others name why an episode failed.
        params_type: the task's frozen :class:`Params` subclass.
        backends: backend name -> factory ``(params, n_envs) -> Backend``.
        default_backend: the backend used when none is named.
        noise_dim: standard normals drawn per spacecraft per step (0: deterministic).
        noise_modes: modes that consume noise (others get zeros, saving random draws).
        process_backends: backends that hold one simulation per process (Basilisk); batched
            training runs them in subprocess vector environments.
        safety_model_factory: the shield's safety model (abstraction and transition rules,
            paper Figs. 6-7): ``"package.module:function"`` or a callable, ``(params | None)
            -> opsrl.shields.synthesis.SafetyModel``; None if the task declares none.
        env_ids: its Gymnasium ids.
        tools: extra ``opsrl`` subcommands that apply to it (``calibrate`` and ``gap`` where
            a task has a fast backend fitted to a high-fidelity one).
        start_states: its start-state file format (:class:`StartStates`), None if it has none.
        functional: the jitted fast path's episode functions (``--trainer jax``): a factory
            ``(params, obs_model, backend, seed, ic_pool) -> FunctionalEnv`` or its
            ``"package.module:function"``; None: the task trains with stable-baselines3 only.
            ``backend`` is the config's backend name (the factory refuses one it cannot run
            with a ConfigError), ``seed`` the run's first seed and ``ic_pool`` a size for
            tasks that draw initial conditions from a pool sampled with numpy.
        presets: what the studies need (:class:`StudyPresets`); None: the task declares no
            study budgets (``opsrl compare`` and the robustness study refuse it by name).
    """

    name: str
    mode_names: tuple[str, ...]
    observations: ObservationModels
    failure_reasons: tuple[str, ...]
    params_type: type[Params]
    backends: Mapping[str, Callable[[Any, int], Any]]
    default_backend: str
    noise_dim: int = 0
    noise_modes: frozenset[int] = frozenset()
    process_backends: frozenset[str] = frozenset()
    safety_model_factory: str | Callable[[Any], Any] | None = None
    env_ids: tuple[EnvId, ...] = ()
    tools: Mapping[str, Tool] = field(default_factory=dict)
    start_states: StartStates | None = None
    functional: str | FunctionalFactory | None = None
    presets: StudyPresets | None = None

    def __post_init__(self) -> None:
        if self.default_backend not in self.backends:
            raise ValueError(f"task {self.name!r}: default_backend {self.default_backend!r}")
        if not self.observations.models:
            raise ValueError(f"task {self.name!r} declares no observation model")

    @property
    def n_modes(self) -> int:
        """Number of operational modes (the size of the discrete action space)."""
        return len(self.mode_names)

    @property
    def obs_dims(self) -> dict[str, int]:
        """Observation model name -> dimension (derived from :attr:`observations`)."""
        return self.observations.dims

    def check_obs_model(self, obs_model: str) -> None:
        """ConfigError (field ``obs_model``) unless the task declares ``obs_model``."""
        if obs_model not in self.observations.models:
            raise ConfigError(
                "obs_model",
                obs_model,
                f"task {self.name!r} has observation models {sorted(self.observations.models)}",
            )

    def obs_summary(self, obs: Any, obs_model: str, params: Params) -> dict[str, Any]:
        """The summary keys the shield's abstraction reads, recovered from an observation batch.

        The inverse of the observation model; numpy float64 arrays (N,).
        """
        self.check_obs_model(obs_model)
        return self.observations.invert(obs, obs_model, params)

    def safety_model(self, params: Params | None = None) -> Any:
        """The task's declared :class:`~opsrl.shields.synthesis.SafetyModel`."""
        f = self.safety_model_factory
        if f is None:
            raise ConfigError("task", self.name, "declares no safety model (no shield)")
        factory = load_object(f) if isinstance(f, str) else f
        return factory(params)

    def make_backend(self, params: Params, n_envs: int, backend: str | None = None) -> Backend:
        """A backend of N = ``n_envs`` spacecraft (``backend`` None: the task's default).

        Raises a ConfigError (field ``backend``) for a backend the task does not have.
        """
        name = backend or self.default_backend
        if name not in self.backends:
            raise ConfigError(
                "backend", name, f"task {self.name!r} has backends {sorted(self.backends)}"
            )
        return self.backends[name](params, n_envs)

    def functional_env(
        self,
        params: Params,
        obs_model: str,
        backend: str | None = None,
        seed: int = 0,
        ic_pool: int = 8192,
    ) -> FunctionalEnv:
        """The task's :class:`FunctionalEnv` (its :attr:`functional` factory, called now).

        ConfigError (field ``trainer``) naming the task if it declares none.
        """
        f = self.functional
        if f is None:
            raise ConfigError(
                "trainer", "jax", f"task {self.name!r} declares no functional form "
                "(Task.functional) for the jitted trainer; use trainer: sb3",
            )  # fmt: skip
        self.check_obs_model(obs_model)
        factory = load_object(f) if isinstance(f, str) else f
        return factory(params, obs_model, backend, seed, ic_pool)

    def study_presets(self) -> StudyPresets:
        """:attr:`presets`, or a ConfigError (field ``task``) naming a task without them."""
        if self.presets is None:
            raise ConfigError(
                "task", self.name, "declares no study presets (Task.presets: StudyPresets)"
            )
        return self.presets

    def compare_budget(self, preset: str) -> CompareBudget:
        """The ``opsrl compare`` budget of ``preset``; ConfigError naming the task if none."""
        table = self.study_presets().compare
        if preset not in table:
            raise ConfigError(
                "preset", preset, f"task {self.name!r} declares compare presets {sorted(table)}"
            )
        return table[preset]


_REGISTERED: dict[str, str | Callable[[], Task]] = {}
_LOADED: dict[str, Task] = {}


def register_task(name: str, factory: str | Callable[[], Task]) -> None:
    """Register (or replace) a task.

    ``factory`` is a no-argument callable returning the :class:`Task`, or its
    ``"package.module:function"`` (imported on first use).
    """
    _REGISTERED[name] = factory
    _LOADED.pop(name, None)


def _entry_points() -> dict[str, str]:
    """Task name -> "module:factory" of the ``opsrl.tasks`` entry-point group."""
    return {ep.name: ep.value for ep in entry_points(group="opsrl.tasks")}


def task_names() -> list[str]:
    """Every task: built-ins, entry-point plugins and tasks registered in this process."""
    return sorted({*BUILTIN_TASKS, *_entry_points(), *_REGISTERED})


def _factory(name: str) -> str | Callable[[], Task]:
    if name in _REGISTERED:
        return _REGISTERED[name]
    if name in BUILTIN_TASKS:
        return BUILTIN_TASKS[name]
    plugins = _entry_points()
    if name in plugins:
        return plugins[name]
    raise ConfigError("task", name, f"known tasks: {task_names()}")


def loads_in_a_fresh_process(name: str) -> bool:
    """Whether a fresh interpreter finds task ``name`` by itself.

    True for a built-in, an entry point or a factory registered as an importable
    ``"module:object"`` string, so work on it can run in worker processes; a factory object
    registered in this process cannot be found there.
    """
    return isinstance(_factory(name), str)


def get_task(name: str) -> Task:
    """The task registered under ``name`` (its module is imported on first use)."""
    if name in _LOADED:
        return _LOADED[name]
    factory = _factory(name)
    task = (load_object(factory) if isinstance(factory, str) else factory)()
    if not isinstance(task, Task) or task.name != name:
        raise ConfigError(
            "task", name, f"its factory {factory!r} returned {task!r:.80}, not Task(name={name!r})"
        )
    _LOADED[name] = task
    return task


def loaded_tasks(names: Sequence[str] | None = None) -> list[Task]:
    """The tasks named (default: all of :func:`task_names`).

    Skips with a warning any plugin that fails to load, so one broken package cannot break
    every command.
    """
    out = []
    for name in task_names() if names is None else names:
        try:
            out.append(get_task(name))
        except Exception as e:  # a third-party plugin may raise anything
            warnings.warn(f"opsrl task {name!r} could not be loaded: {e}", stacklevel=2)
    return out

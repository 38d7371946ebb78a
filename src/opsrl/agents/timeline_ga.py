"""Timeline-optimising genetic algorithm (paper Sec. V intro, V.B, Table 2) and its policy.

The GA optimises an *open-loop timeline*: one gene per decision interval, each gene a mode
index, of the task's episode length (LEO: 540 genes of 180 s; stationkeeping: 100 of 300 s).
DEAP (``deap==1.4.4``) supplies the operators, with Table 2's values as defaults:
tournament selection of size 3, no crossover, uniform integer mutation with per-gene
probability ``indpb`` = 0.01, mutation probability 0.75 per individual, population 24.
The generation loop is DEAP's ``eaSimple`` (select, ``varAnd``, evaluate, replace), without
elitism; the best timeline ever evaluated is kept (a hall of fame of one).

Fitness is the episode reward from the demonstration IC (Table 4 "Demonstration"), i.e. the
sum of the task's per-decision rewards, -1 on failure, which also ends the episode.

**Noise (stationkeeping's orbit determination draws sensor noise).** Fitness is the mean
episode reward over ``noise_seeds`` = K fixed noise seeds, the same K for every individual
and every generation (common random numbers). Arguments: (1) fitness is then a deterministic
function of the genome, so tournament comparisons measure the timelines and not the noise
draws, the best-so-far curve of Fig. 9 is monotone and meaningful, and a run is reproducible;
(2) the alternative, a fresh seed per evaluation, makes the hall of fame keep the luckiest
draw (the maximum of noisy estimates is biased upward) unless the elite is re-evaluated,
which costs interactions of its own. The price of fixed seeds is that the GA may overfit
those K draws; the seeds are drawn from ``SeedSequence(seed)`` (32-bit values, disjoint
from the evaluation seeds 1000-1099 used by ``opsrl compare``), and the comparison evaluates
the timeline on 100 other noise seeds, which measures any such overfit. On tasks without
noise (LEO: ``Task.noise_dim == 0``) K is 1.

**Batched evaluation.** Each generation's whole population is evaluated in one batched call
of the task's vector backend: one :class:`~opsrl.envs.core.BatchCore` with
``n_envs = population * K`` and ``autoreset=False``, stepped column by column through the
timelines, with a done mask (failed episodes stop counting and stop earning).

**Interactions** (Fig. 9's x axis) are the decisions simulated: for each evaluated episode
its length (the failing decision included, decisions after it excluded), summed over
individuals and noise seeds. Every individual of every generation is simulated, including
the ~25 % of offspring that ``varAnd`` leaves unmutated (their fitness under common random
numbers is the same); ``interactions_new`` counts only the episodes of individuals whose
fitness DEAP had invalidated, i.e. the cost of a GA that caches fitness.

A run directory holds ``ga_state.json`` (written atomically after every generation:
population, fitness, best, the GA's random state as plain JSON, history) and, when done,
``timeline.json`` (schema ``opsrl-timeline/1``). ``run_ga(..., resume=True)`` continues from
the last finished generation after Ctrl-C; the same seed gives the same result, resumed or
not. Nothing here is ever unpickled.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import random
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from deap import algorithms, base, tools
from numpy.typing import NDArray

from opsrl.agents import rundir
from opsrl.envs.core import BatchCore
from opsrl.tasks.base import ConfigError, Task, get_task

TIMELINE_SCHEMA = "opsrl-timeline/1"
STATE_SCHEMA = "opsrl-ga-state/1"
_STATE_KEYS = ("generation", "interactions", "interactions_new", "history", "best", "rng_state")


@dataclass(frozen=True)
class GAConfig:
    """Everything that defines a GA run (saved in its state file)."""

    task: str
    """Registered task name (required: a GA run is of one task)."""
    population: int = 24
    """Individuals per generation (Table 2 'generation size')."""
    generations: int = 100
    """Generations after the initial population (generation 0)."""
    tournament_size: int = 3
    """Tournament selection size (Table 2)."""
    mutation_prob: float = 0.75
    """Probability that an offspring is mutated (Table 2)."""
    indpb: float = 0.01
    """Per-gene probability of a uniform integer mutation (Table 2)."""
    noise_seeds: int = 8
    """K fixed noise seeds averaged per fitness on noisy tasks (module docstring); 1 if the
    task draws no noise."""
    seed: int = 0
    """Seeds the GA's random state and the noise seeds."""
    backend: str | None = None
    """Task backend (must be batched); None picks the task's default."""
    task_params: dict[str, Any] = field(default_factory=dict)
    """Overrides of the demonstration parameters (e.g. ``{n_decisions: 20}``)."""

    def __post_init__(self) -> None:
        task = get_task(self.task)
        for name, lo in (
            ("population", 2),
            ("generations", 0),
            ("tournament_size", 1),
            ("noise_seeds", 1),
            ("seed", 0),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ConfigError(name, v, f"must be an integer >= {lo}")
        for name in ("mutation_prob", "indpb"):
            x = getattr(self, name)
            if isinstance(x, bool) or not isinstance(x, int | float) or not 0 <= x <= 1:
                raise ConfigError(name, x, "must be a probability in [0, 1]")
        if (self.backend or task.default_backend) in task.process_backends:
            raise ConfigError(
                "backend", self.backend, "the GA needs a batched backend (one call per generation)"
            )
        if not isinstance(self.task_params, dict):
            raise ConfigError("task_params", self.task_params, "must be a mapping")
        self.params()  # validates the overrides

    def params(self) -> Any:
        """Demonstration-IC parameters with the overrides applied."""
        return get_task(self.task).params_type.demonstration().replace(**self.task_params)

    @property
    def horizon(self) -> int:
        """Genes per timeline: the episode's decisions."""
        return int(self.params().n_decisions)

    @property
    def k(self) -> int:
        """Noise seeds actually used (1 on deterministic tasks)."""
        return self.noise_seeds if get_task(self.task).noise_dim else 1

    def to_dict(self) -> dict[str, Any]:
        """Plain data of the config (saved in the GA state and in ``timeline.json``)."""
        return dataclasses.asdict(self)


# -- the policy --------------------------------------------------------------------------


class TimelinePolicy:
    """An open-loop timeline as a :class:`~opsrl.agents.policy.Policy`.

    ``act`` returns ``modes[step]`` whatever it observes (the last mode past the end).
    Shielding happens in the environment core, so a timeline is shieldable like any policy.
    """

    def __init__(
        self,
        task: str,
        modes: list[int] | NDArray[np.int64],
        fitness: float = math.nan,
        interactions: int = 0,
        history: list[dict[str, Any]] | None = None,
        config: dict[str, Any] | None = None,
        name: str = "GA timeline",
    ) -> None:
        self.name = name
        self.task = task
        self.modes = np.asarray(modes, dtype=np.int64)
        self.fitness = float(fitness)
        self.interactions = int(interactions)
        self.history = list(history or [])
        self.config = dict(config or {})

    def act(self, obs: NDArray[np.float32], step: NDArray[np.int64]) -> NDArray[np.int64]:
        """``modes[step]`` for every spacecraft (the last mode once past the timeline's end)."""
        idx = np.clip(np.asarray(step, dtype=np.int64), 0, len(self.modes) - 1)
        return np.broadcast_to(self.modes[idx], (len(obs),)).astype(np.int64)

    def to_dict(self) -> dict[str, Any]:
        """The ``opsrl-timeline/1`` document that :func:`load_timeline` reads back."""
        return {
            "schema": TIMELINE_SCHEMA,
            "task": self.task,
            "modes": self.modes.tolist(),
            "fitness": self.fitness,
            "interactions": self.interactions,
            "history": self.history,
            "config": self.config,
        }

    def save(self, path: Path) -> None:
        """Write :meth:`to_dict` to ``path`` as JSON (through a temporary file, then renamed)."""
        _write_json(Path(path), self.to_dict())


def load_timeline(path: Path) -> TimelinePolicy:
    """Read and validate a ``timeline.json`` (ConfigError naming file, field and value)."""
    path = Path(path)
    where = str(path)
    d = _read_timeline_json(path)
    task = _timeline_task(d, where)
    modes = _timeline_modes(d, where, task.n_modes)
    fitness, inter, history, config = _timeline_record(d, where)
    return TimelinePolicy(task.name, modes, fitness, inter, history, config)


def _read_timeline_json(path: Path) -> dict[str, Any]:
    """The file's top-level JSON object (ConfigError: missing, not JSON, not an object)."""
    where = str(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError as e:
        raise ConfigError("timeline", where, "file not found") from e
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigError("timeline", where, f"not valid JSON: {e}") from e
    if not isinstance(d, dict):
        raise ConfigError("timeline", where, "must hold a JSON object")
    return d


def _timeline_task(d: dict[str, Any], where: str) -> Task:
    """The registered task a timeline document names (after checking its schema tag)."""
    if d.get("schema") != TIMELINE_SCHEMA:
        raise ConfigError(f"{where}: schema", d.get("schema"), f"expected {TIMELINE_SCHEMA!r}")
    task_name = d.get("task")
    if not isinstance(task_name, str):
        raise ConfigError(f"{where}: task", task_name, "must be a task name")
    try:
        return get_task(task_name)
    except ConfigError as e:
        raise ConfigError(f"{where}: task", task_name, e.why) from e


def _timeline_modes(d: dict[str, Any], where: str, n_modes: int) -> list[int]:
    """The open-loop mode sequence: a non-empty list of integers in ``[0, n_modes)``."""
    modes = d.get("modes")
    if not isinstance(modes, list) or not modes:
        raise ConfigError(f"{where}: modes", modes, "must be a non-empty list of mode indices")
    for i, m in enumerate(modes):
        if isinstance(m, bool) or not isinstance(m, int) or not 0 <= m < n_modes:
            raise ConfigError(f"{where}: modes[{i}]", m, f"must be an integer in [0, {n_modes})")
    return modes


def _timeline_record(
    d: dict[str, Any], where: str
) -> tuple[float, int, list[dict[str, Any]], dict[str, Any]]:
    """The search record: fitness (NaN if absent), interactions, history and GA config."""
    fitness = d.get("fitness", math.nan)
    if fitness is None:
        fitness = math.nan
    if isinstance(fitness, bool) or not isinstance(fitness, int | float):
        raise ConfigError(f"{where}: fitness", fitness, "must be a number")
    inter = d.get("interactions", 0)
    if isinstance(inter, bool) or not isinstance(inter, int) or inter < 0:
        raise ConfigError(f"{where}: interactions", inter, "must be an integer >= 0")
    history = d.get("history", [])
    if not isinstance(history, list) or not all(isinstance(h, dict) for h in history):
        raise ConfigError(f"{where}: history", "...", "must be a list of objects")
    config = d.get("config", {})
    if not isinstance(config, dict):
        raise ConfigError(f"{where}: config", config, "must be an object")
    return float(fitness), inter, history, config


# -- batched fitness ---------------------------------------------------------------------


@dataclass
class Evaluation:
    """Fitness of a population (mean over noise seeds) and the episodes behind it."""

    fitness: NDArray[np.float64]  # (P,)
    returns: NDArray[np.float64]  # (P, K)
    lengths: NDArray[np.int64]  # (P, K) decisions simulated per episode
    failures: NDArray[np.int64]  # (P, K) failure codes (0 = none)


def evaluate_timelines(
    core: BatchCore, genomes: NDArray[np.int64], noise_seeds: list[int]
) -> Evaluation:
    """Play P timelines x K noise seeds in one batch (``core.n_envs == P * K``).

    Row ``i * K + j`` plays timeline ``i`` with noise seed ``j``. ``core`` must not
    auto-reset; episodes that fail stop earning and stop counting decisions.
    """
    genomes = np.asarray(genomes, dtype=np.int64)
    p, h = genomes.shape
    k = len(noise_seeds)
    if core.n_envs != p * k:
        raise ValueError(f"core has {core.n_envs} envs, need {p} x {k}")
    if core.autoreset:
        raise ValueError("evaluate_timelines needs BatchCore(autoreset=False)")
    core.seed([int(noise_seeds[j]) for _ in range(p) for j in range(k)])
    core.reset()
    rows = np.repeat(genomes, k, axis=0)
    active = np.ones(p * k, dtype=bool)
    returns = np.zeros(p * k)
    lengths = np.zeros(p * k, dtype=np.int64)
    failures = np.zeros(p * k, dtype=np.int64)
    for t in range(min(h, core.max_steps)):
        out = core.step(rows[:, t])
        returns += np.where(active, out.reward, 0.0)
        lengths += active
        failures = np.where(active & out.terminated, out.failure, failures)
        active &= ~(out.terminated | out.truncated)
        if not active.any():
            break
    r = returns.reshape(p, k)
    return Evaluation(r.mean(axis=1), r, lengths.reshape(p, k), failures.reshape(p, k))


# -- DEAP plumbing -----------------------------------------------------------------------


class _Fitness(base.Fitness):
    weights = (1.0,)


class _Individual(list):
    """A timeline genome with a DEAP fitness (DEAP's ``creator`` would make global classes)."""

    def __init__(self, genes: Any = ()) -> None:
        super().__init__(genes)
        self.fitness = _Fitness()


@contextlib.contextmanager
def _own_random(state: list[Any]) -> Iterator[None]:
    """Run DEAP's operators (which draw from the global ``random``) on the GA's own state.

    The caller's global random state is restored afterwards, and ``state`` is updated in
    place with the GA's new state: no global RNG is consumed or left changed.
    """
    saved = random.getstate()
    random.setstate(_state_from_json(state))
    try:
        yield
    finally:
        state[:] = _state_to_json(random.getstate())
        random.setstate(saved)


def _state_to_json(s: tuple[Any, ...]) -> list[Any]:
    version, internal, gauss = s
    return [version, list(internal), gauss]


def _state_from_json(s: list[Any]) -> tuple[Any, ...]:
    if not isinstance(s, list) or len(s) != 3 or not isinstance(s[1], list):
        raise ConfigError("rng_state", "...", "malformed random state in the GA state file")
    return (int(s[0]), tuple(int(v) for v in s[1]), s[2])


def _toolbox(cfg: GAConfig, n_modes: int) -> base.Toolbox:
    tb = base.Toolbox()
    tb.register("select", tools.selTournament, tournsize=cfg.tournament_size)
    tb.register("mutate", tools.mutUniformInt, low=0, up=n_modes - 1, indpb=cfg.indpb)
    tb.register("mate", tools.cxTwoPoint)  # never used: Table 2 has no crossover (cxpb = 0)
    return tb


def noise_seeds_for(cfg: GAConfig) -> list[int]:
    """The K fixed noise seeds of a run (from ``SeedSequence(seed)``)."""
    return [int(s) for s in np.random.SeedSequence(cfg.seed).generate_state(cfg.k)]


# -- the run -----------------------------------------------------------------------------


def _write_json(path: Path, data: dict[str, Any]) -> None:
    rundir.atomic_write(path, json.dumps(data))


def _load_state(path: Path, cfg: GAConfig) -> dict[str, Any]:
    try:
        st = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigError("ga_state", str(path), f"not valid JSON: {e}") from e
    if not isinstance(st, dict) or st.get("schema") != STATE_SCHEMA:
        raise ConfigError("ga_state", str(path), f"not an {STATE_SCHEMA} file")
    saved = dict(st.get("config", {}))
    mine = cfg.to_dict()
    saved.pop("generations", None)
    mine.pop("generations", None)
    if saved != mine:
        diff = sorted(k for k in set(saved) | set(mine) if saved.get(k) != mine.get(k))
        raise ConfigError("resume", str(path), f"GA config differs from the saved run in {diff}")
    return st


def run_ga(
    cfg: GAConfig,
    out: Path | None = None,
    *,
    resume: bool = False,
    force: bool = False,
    progress: Callable[[dict[str, Any]], None] | None = None,
) -> TimelinePolicy:
    """Optimise a timeline per ``cfg``; with ``out``, save state per generation there.

    ``resume=True`` continues the run in ``out`` from its last finished generation (the
    config must match except ``generations``, which may grow). Without ``resume``/``force``
    an existing state file is an error. ``progress`` receives each generation's history row.
    """
    task = get_task(cfg.task)
    state_path = Path(out) / "ga_state.json" if out is not None else None
    st: dict[str, Any] | None = None
    if state_path is not None:
        if state_path.exists() and resume:
            st = _load_state(state_path, cfg)
        elif state_path.exists() and not force:
            raise ConfigError("out", str(out), "holds a GA run; pass resume or force")
        elif resume:
            raise ConfigError("resume", str(out), "no ga_state.json to resume from")
        Path(out).mkdir(parents=True, exist_ok=True)  # type: ignore[arg-type]
    seeds = noise_seeds_for(cfg)
    core = BatchCore(
        task,
        cfg.population * cfg.k,
        params=cfg.params(),
        backend=cfg.backend,
        autoreset=False,
    )
    h = cfg.horizon
    tb = _toolbox(cfg, task.n_modes)

    def evaluate(pop: list[_Individual]) -> tuple[int, int]:
        """Fitness for the whole population in one batch; returns (decisions, new ones)."""
        invalid = np.array([not ind.fitness.valid for ind in pop])
        ev = evaluate_timelines(core, np.array(pop, dtype=np.int64), seeds)
        for ind, f in zip(pop, ev.fitness, strict=True):
            ind.fitness.values = (float(f),)
        per_ind = ev.lengths.sum(axis=1)
        return int(per_ind.sum()), int(per_ind[invalid].sum())

    if st is None:
        rng_state = _state_to_json(random.Random(cfg.seed).getstate())
        with _own_random(rng_state):
            pop = [
                _Individual(random.randint(0, task.n_modes - 1) for _ in range(h))
                for _ in range(cfg.population)
            ]
        n, n_new = evaluate(pop)
        st = {"generation": 0, "interactions": n, "interactions_new": n_new, "history": []}
        best = max(pop, key=lambda ind: ind.fitness.values[0])
        st["best"] = {"modes": list(best), "fitness": best.fitness.values[0]}
        st["rng_state"] = rng_state
        _record(st, pop, progress)
        _save(state_path, cfg, st, pop, "running")
    else:
        saved_pop = zip(st["population"], st["fitness"], strict=True)
        st = {k: st[k] for k in _STATE_KEYS}
        rng_state = st["rng_state"]
        pop = []
        for genes, f in saved_pop:
            ind = _Individual(int(g) for g in genes)
            ind.fitness.values = (float(f),)
            pop.append(ind)
    while st["generation"] < cfg.generations:
        with _own_random(rng_state):
            offspring = tb.select(pop, len(pop))
            offspring = algorithms.varAnd(offspring, tb, 0.0, cfg.mutation_prob)
        n, n_new = evaluate(offspring)
        pop = offspring
        st["generation"] += 1
        st["interactions"] += n
        st["interactions_new"] += n_new
        gen_best = max(pop, key=lambda ind: ind.fitness.values[0])
        if gen_best.fitness.values[0] > st["best"]["fitness"]:
            st["best"] = {"modes": list(gen_best), "fitness": gen_best.fitness.values[0]}
        st["rng_state"] = rng_state
        _record(st, pop, progress)
        _save(state_path, cfg, st, pop, "running")
    policy = TimelinePolicy(
        task.name,
        st["best"]["modes"],
        st["best"]["fitness"],
        st["interactions"],
        st["history"],
        {**cfg.to_dict(), "noise_seeds_used": seeds},
    )
    if state_path is not None:
        _save(state_path, cfg, st, pop, "done")
        policy.save(state_path.with_name("timeline.json"))
    return policy


def _record(
    st: dict[str, Any], pop: list[_Individual], progress: Callable[[dict[str, Any]], None] | None
) -> None:
    fit = np.array([ind.fitness.values[0] for ind in pop])
    row = {
        "generation": st["generation"],
        "interactions": st["interactions"],
        "interactions_new": st["interactions_new"],
        "best": float(fit.max()),
        "mean": float(fit.mean()),
        "best_so_far": float(st["best"]["fitness"]),
    }
    st["history"].append(row)
    if progress is not None:
        progress(row)


def _save(
    path: Path | None, cfg: GAConfig, st: dict[str, Any], pop: list[_Individual], status: str
) -> None:
    if path is None:
        return
    data = {
        "schema": STATE_SCHEMA,
        "status": status,
        "config": cfg.to_dict(),
        **{k: st[k] for k in _STATE_KEYS},
        "population": [list(map(int, ind)) for ind in pop],
        "fitness": [float(ind.fitness.values[0]) for ind in pop],
    }
    _write_json(path, data)

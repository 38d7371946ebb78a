"""The studies' results: sensitivity (Table 3), robustness (Table 5), intrinsic dimension (Table 6).

Each is the ``results.json`` of its study (:mod:`opsrl.studies.sensitivity`,
:mod:`~opsrl.studies.robustness`, :mod:`~opsrl.studies.intrinsic_dim`): ``to_json`` writes
the document the study has always written (same keys, same order), ``from_json`` reads it,
including files written before a key was added (``trainer`` and ``projection``: absent from
studies run before the jax trainer; they stay absent when such a file is written back).
Entries whose keys are data (a grid point's parameter names, a Gaussian-process fit's arrays,
per-seed job records) stay plain dicts. :func:`read_study` picks the type by ``schema``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from opsrl.errors import ConfigError
from opsrl.results.base import need, opt_float

SENSITIVITY_SCHEMA = "opsrl-sensitivity/1"
ROBUSTNESS_SCHEMA = "opsrl-robustness/1"
INTRINSIC_DIM_SCHEMA = "opsrl-intrinsic-dim/1"


@dataclass(frozen=True)
class JobWall:
    """Process time of a study's jobs [s]: mean per job and sum."""

    mean: float | None
    sum: float

    @classmethod
    def from_json(cls, doc: Any) -> JobWall:
        """Read ``job_wall_s``."""
        return cls(opt_float(doc.get("mean")), float(need(doc, "sum", "job_wall_s")))

    def to_json(self) -> dict[str, Any]:
        """``job_wall_s`` as results.json holds it."""
        return {"mean": self.mean, "sum": self.sum}


# -- sensitivity (paper Sec. V.A, Table 3) ------------------------------------------------


@dataclass(frozen=True)
class SensitivityValue:
    """One value of a hyperparameter: the evaluated reward over its seeds."""

    value: float
    """The hyperparameter's value (an int for integer hyperparameters such as n_steps)."""
    mean: float
    """Mean over seeds of the evaluated mean reward."""
    std: float
    """1 sigma over seeds."""
    n: int
    """Seeds that finished."""

    def to_json(self) -> dict[str, Any]:
        """The entry as results.json holds it."""
        return {"value": self.value, "mean": self.mean, "std": self.std, "n": self.n}


@dataclass(frozen=True)
class LinearFit:
    """Least-squares line through every (value, seed reward) point (Figs. 10-11)."""

    slope: float | None = None
    intercept: float | None = None
    r2: float | None = None
    """None: fewer than two distinct values finished."""

    def to_json(self) -> dict[str, Any]:
        """The fit as results.json holds it."""
        return {"slope": self.slope, "intercept": self.intercept, "r2": self.r2}


@dataclass(frozen=True)
class HyperparameterResult:
    """One hyperparameter of the grid: per-value results and the linear fit."""

    values: list[SensitivityValue]
    fit: LinearFit

    @classmethod
    def from_json(cls, doc: Any) -> HyperparameterResult:
        """Read one entry of ``hyperparameters``."""
        vals = [SensitivityValue(v["value"], float(v["mean"]), float(v["std"]), int(v["n"]))
                for v in need(doc, "values", "hyperparameter")]  # fmt: skip
        f = need(doc, "fit", "hyperparameter")
        fit = LinearFit(opt_float(f.get("slope")), opt_float(f.get("intercept")),
                        opt_float(f.get("r2")))  # fmt: skip
        return cls(vals, fit)

    def to_json(self) -> dict[str, Any]:
        """The entry as results.json holds it."""
        return {"values": [v.to_json() for v in self.values], "fit": self.fit.to_json()}


@dataclass(frozen=True)
class SensitivityResult:
    """``results.json`` of ``opsrl study sensitivity`` (Table 3, Figs. 10-11)."""

    task: str
    preset: str
    preset_values: dict[str, Any]
    hyperparameters: dict[str, HyperparameterResult]
    jobs: int
    """Jobs of the grid (one per value and seed)."""
    finished: int
    failed: list[str]
    """Ids of the jobs that failed."""
    job_wall_s: JobWall | None
    """Process time of the finished jobs."""
    trainer: str | None = None
    """``jax`` or ``sb3``; None in files written before the jax trainer."""
    eval_seed: int | None = None
    schema: str = SENSITIVITY_SCHEMA

    @classmethod
    def from_json(cls, doc: Any) -> SensitivityResult:
        """Read the study's results.json."""
        w = "sensitivity result"
        hps = need(doc, "hyperparameters", w)
        return cls(
            schema=str(doc.get("schema", SENSITIVITY_SCHEMA)),
            task=str(need(doc, "task", w)),
            preset=str(doc.get("preset", "custom")),
            preset_values=dict(doc.get("preset_values") or {}),
            trainer=doc.get("trainer"),
            eval_seed=doc.get("eval_seed"),
            hyperparameters={k: HyperparameterResult.from_json(v) for k, v in hps.items()},
            jobs=int(doc.get("jobs", 0)),
            finished=int(doc.get("finished", 0)),
            failed=list(doc.get("failed") or []),
            job_wall_s=None if "job_wall_s" not in doc else JobWall.from_json(doc["job_wall_s"]),
        )

    def to_json(self) -> dict[str, Any]:
        """The document results.json holds."""
        out: dict[str, Any] = {"schema": self.schema, "task": self.task, "preset": self.preset,
                               "preset_values": self.preset_values}  # fmt: skip
        if self.trainer is not None:
            out["trainer"] = self.trainer
        return {
            **out,
            "eval_seed": self.eval_seed,
            "hyperparameters": {k: v.to_json() for k, v in self.hyperparameters.items()},
            "jobs": self.jobs,
            "finished": self.finished,
            "failed": self.failed,
            **({} if self.job_wall_s is None else {"job_wall_s": self.job_wall_s.to_json()}),
        }


# -- robustness (paper Sec. V.C, Table 5) -------------------------------------------------


@dataclass(frozen=True)
class RobustAgent:
    """One agent over the Table 5 grid: the Gaussian-process summary and every point."""

    nominal_reward: float
    """The GP mean reward at the nominal parameters."""
    share_keep90: float
    """Share of the fine grid where the GP mean stays within 10 % of the nominal reward."""
    share_failing_points: float
    """Share of the sampled points where an episode failed."""
    failure_rate: float
    """Share of all episodes that failed."""
    gp: dict[str, Any]
    """The fit: ``axes``, ``mean`` (fine grid), ``nominal``, ``kernel``."""
    points: list[dict[str, Any]]
    """Per sampled point: its parameters, ``mean`` and ``failure_rate``."""

    @classmethod
    def from_json(cls, doc: Any) -> RobustAgent:
        """Read one entry of ``agents``."""
        w = "robustness agent"
        return cls(
            nominal_reward=float(need(doc, "nominal_reward", w)),
            share_keep90=float(need(doc, "share_keep90", w)),
            share_failing_points=float(need(doc, "share_failing_points", w)),
            failure_rate=float(need(doc, "failure_rate", w)),
            gp=dict(doc.get("gp") or {}),
            points=list(doc.get("points") or []),
        )

    def to_json(self) -> dict[str, Any]:
        """The entry as results.json holds it."""
        return {
            "nominal_reward": self.nominal_reward,
            "share_keep90": self.share_keep90,
            "share_failing_points": self.share_failing_points,
            "failure_rate": self.failure_rate,
            "gp": self.gp,
            "points": self.points,
        }


@dataclass(frozen=True)
class BackendCell:
    """One agent at one point: surrogate and Basilisk mean reward, same seeds."""

    surrogate: float
    basilisk: float
    diff: float
    """Basilisk - surrogate."""
    surrogate_failure_rate: float
    basilisk_failure_rate: float
    basilisk_wall_s: float

    @property
    def failed(self) -> bool:
        """Whether an episode failed on either backend."""
        return self.basilisk_failure_rate > 0 or self.surrogate_failure_rate > 0

    def to_json(self) -> dict[str, Any]:
        """The cell as results.json holds it."""
        return {"surrogate": self.surrogate, "basilisk": self.basilisk, "diff": self.diff,
                "surrogate_failure_rate": self.surrogate_failure_rate,
                "basilisk_failure_rate": self.basilisk_failure_rate,
                "basilisk_wall_s": self.basilisk_wall_s}  # fmt: skip


@dataclass(frozen=True)
class BackendPoint:
    """One point of the Basilisk grid: its parameters and every agent's cell."""

    params: dict[str, float]
    agents: dict[str, BackendCell]

    @classmethod
    def from_json(cls, doc: Any) -> BackendPoint:
        """Read one entry of ``basilisk.points`` (parameters beside ``agents``)."""
        cells = need(doc, "agents", "basilisk point")
        return cls(
            {k: v for k, v in doc.items() if k != "agents"},
            {a: BackendCell(**{k: float(x) for k, x in c.items()}) for a, c in cells.items()},
        )

    def to_json(self) -> dict[str, Any]:
        """The point as results.json holds it."""
        return {**self.params, "agents": {a: c.to_json() for a, c in self.agents.items()}}


@dataclass(frozen=True)
class BackendAgent:
    """One agent over the Basilisk grid: mean and largest |Basilisk - surrogate|."""

    mean_abs_diff: float
    max_abs_diff: float
    worst_point: dict[str, float]

    def to_json(self) -> dict[str, Any]:
        """The entry as results.json holds it."""
        return {"mean_abs_diff": self.mean_abs_diff, "max_abs_diff": self.max_abs_diff,
                "worst_point": self.worst_point}  # fmt: skip


@dataclass(frozen=True)
class BasiliskComparison:
    """The agents re-evaluated on Basilisk at a few points of the grid (LEO)."""

    grid: str
    samples: int
    """Episodes per point and agent."""
    points: list[BackendPoint]
    agents: dict[str, BackendAgent]
    job_wall_s: JobWall | None = None
    """Process time of the Basilisk jobs."""

    @property
    def param_names(self) -> list[str]:
        """The grid's parameter names, in the points' order."""
        return list(self.points[0].params) if self.points else []

    @classmethod
    def from_json(cls, doc: Any) -> BasiliskComparison:
        """Read ``basilisk``."""
        w = "basilisk comparison"
        wall = doc.get("job_wall_s")
        return cls(
            grid=str(need(doc, "grid", w)),
            samples=int(need(doc, "samples", w)),
            points=[BackendPoint.from_json(p) for p in need(doc, "points", w)],
            agents={
                a: BackendAgent(
                    float(d["mean_abs_diff"]), float(d["max_abs_diff"]), dict(d["worst_point"])
                )
                for a, d in need(doc, "agents", w).items()
            },
            job_wall_s=None if wall is None else JobWall.from_json(wall),
        )

    def to_json(self) -> dict[str, Any]:
        """``basilisk`` as results.json holds it."""
        out: dict[str, Any] = {
            "grid": self.grid,
            "samples": self.samples,
            "points": [p.to_json() for p in self.points],
            "agents": {a: d.to_json() for a, d in self.agents.items()},
        }
        if self.job_wall_s is not None:
            out["job_wall_s"] = self.job_wall_s.to_json()
        return out


@dataclass(frozen=True)
class RobustnessResult:
    """``results.json`` of ``opsrl study robustness`` (Table 5, Figs. 12-13)."""

    task: str
    preset: str
    preset_values: dict[str, Any]
    agents: dict[str, RobustAgent]
    job_wall_s: JobWall
    task_params: dict[str, Any] | None = None
    """Task parameters fixed at every point (None: the nominal ones)."""
    basilisk: BasiliskComparison | None = None
    """The Basilisk re-evaluation, when one was run and finished."""
    schema: str = ROBUSTNESS_SCHEMA

    @classmethod
    def from_json(cls, doc: Any) -> RobustnessResult:
        """Read the study's results.json."""
        w = "robustness result"
        bsk = doc.get("basilisk")
        return cls(
            schema=str(doc.get("schema", ROBUSTNESS_SCHEMA)),
            task=str(need(doc, "task", w)),
            preset=str(doc.get("preset", "custom")),
            preset_values=dict(doc.get("preset_values") or {}),
            agents={a: RobustAgent.from_json(d) for a, d in need(doc, "agents", w).items()},
            job_wall_s=JobWall.from_json(need(doc, "job_wall_s", w)),
            task_params=doc.get("task_params"),
            basilisk=None if not bsk else BasiliskComparison.from_json(bsk),
        )

    def to_json(self) -> dict[str, Any]:
        """The document results.json holds."""
        out: dict[str, Any] = {
            "schema": self.schema,
            "task": self.task,
            "preset": self.preset,
            "preset_values": self.preset_values,
            "agents": {a: d.to_json() for a, d in self.agents.items()},
            "job_wall_s": self.job_wall_s.to_json(),
        }
        if self.task_params is not None:
            out["task_params"] = self.task_params
        if self.basilisk is not None:
            out["basilisk"] = self.basilisk.to_json()
        return out


# -- intrinsic dimension (paper Sec. II.C / V.D, Table 6) ---------------------------------


@dataclass(frozen=True)
class MeanStd:
    """Mean and 1 sigma over seeds of the evaluated reward."""

    mean: float
    std: float


@dataclass(frozen=True)
class SubspacePoint:
    """Reward of random-subspace PPO at subspace dimension ``d`` (Fig. 14)."""

    d: int
    mean: float
    std: float


@dataclass(frozen=True)
class ObsModelResult:
    """One observation model of the survey: D, the full network's reward, the d sweep."""

    D: int
    """Parameters of the full network."""
    baseline: MeanStd
    """The full network (100 %)."""
    curve: list[SubspacePoint]
    d_int90: int | None
    """Smallest d whose mean reward reaches 90 % of the baseline's (None: none did)."""
    per_seed: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    """``str(d)`` (``"None"``: the full network) -> the per-seed job results."""
    projections: dict[str, str | None] | None = None
    """jax trainer: ``str(d)`` -> the projection used (dense or fastfood)."""

    @property
    def largest_d(self) -> int:
        """The largest d swept."""
        return max(c.d for c in self.curve)

    @classmethod
    def from_json(cls, doc: Any) -> ObsModelResult:
        """Read one entry of ``obs_models``."""
        w = "obs model result"
        b = need(doc, "baseline", w)
        di = doc.get("d_int90")
        return cls(
            D=int(need(doc, "D", w)),
            baseline=MeanStd(float(b["mean"]), float(b["std"])),
            curve=[
                SubspacePoint(int(c["d"]), float(c["mean"]), float(c["std"]))
                for c in need(doc, "curve", w)
            ],
            d_int90=None if di is None else int(di),
            per_seed=dict(doc.get("per_seed") or {}),
            projections=doc.get("projections"),
        )

    def to_json(self) -> dict[str, Any]:
        """The entry as results.json holds it."""
        out: dict[str, Any] = {
            "D": self.D,
            "baseline": {"mean": self.baseline.mean, "std": self.baseline.std},
            "curve": [{"d": c.d, "mean": c.mean, "std": c.std} for c in self.curve],
            "d_int90": self.d_int90,
            "per_seed": self.per_seed,
        }
        if self.projections is not None:
            out["projections"] = self.projections
        return out


@dataclass(frozen=True)
class IntrinsicDimResult:
    """``results.json`` of ``opsrl study intrinsic-dim`` (Table 6, Fig. 14)."""

    task: str
    preset_values: dict[str, Any]
    obs_models: dict[str, ObsModelResult]
    paper_table6: dict[str, str] = field(default_factory=dict)
    """The paper's Table 6 (problem -> d_int90 as printed there)."""
    eval_seed: int | None = None
    trainer: str | None = None
    """``jax`` or ``sb3``; None in files written before the jax trainer."""
    projection: str | None = None
    """The projection asked for (``auto``, ``dense``, ``fastfood``); None as ``trainer``."""
    schema: str = INTRINSIC_DIM_SCHEMA

    @property
    def preset(self) -> str | None:
        """The survey records its preset's values only."""
        return None

    @property
    def job_wall_s(self) -> JobWall | None:
        """The survey records no job process time."""
        return None

    @classmethod
    def from_json(cls, doc: Any) -> IntrinsicDimResult:
        """Read the study's results.json."""
        w = "intrinsic-dim result"
        oms = need(doc, "obs_models", w)
        return cls(
            schema=str(doc.get("schema", INTRINSIC_DIM_SCHEMA)),
            task=str(need(doc, "task", w)),
            trainer=doc.get("trainer"),
            projection=doc.get("projection"),
            eval_seed=doc.get("eval_seed"),
            preset_values=dict(doc.get("preset_values") or {}),
            obs_models={k: ObsModelResult.from_json(v) for k, v in oms.items()},
            paper_table6=dict(doc.get("paper_table6") or {}),
        )

    def to_json(self) -> dict[str, Any]:
        """The document results.json holds."""
        out: dict[str, Any] = {"schema": self.schema, "task": self.task}
        if self.trainer is not None:
            out["trainer"] = self.trainer
        if self.projection is not None:
            out["projection"] = self.projection
        return {
            **out,
            "eval_seed": self.eval_seed,
            "preset_values": self.preset_values,
            "obs_models": {k: v.to_json() for k, v in self.obs_models.items()},
            "paper_table6": self.paper_table6,
        }


StudyResult = SensitivityResult | RobustnessResult | IntrinsicDimResult
STUDY_TYPES: dict[str, type[SensitivityResult] | type[RobustnessResult] |
                  type[IntrinsicDimResult]] = {
    SENSITIVITY_SCHEMA: SensitivityResult,
    ROBUSTNESS_SCHEMA: RobustnessResult,
    INTRINSIC_DIM_SCHEMA: IntrinsicDimResult,
}  # fmt: skip


def read_study(doc: Any, where: str = "results.json") -> StudyResult:
    """The typed result of a study's results.json document, by its ``schema``.

    Raises:
        ConfigError: not a study result (naming ``where`` and the schema found).
    """
    schema = doc.get("schema") if isinstance(doc, dict) else None
    kind = STUDY_TYPES.get(str(schema))
    if kind is None:
        raise ConfigError("study", where, f"not an opsrl study result (schema {schema!r})")
    return kind.from_json(doc)

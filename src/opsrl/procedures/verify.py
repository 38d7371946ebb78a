"""``opsrl verify-procedure``: replay a procedure open loop and check it against the limits.

The replay starts from the procedure's own start state, runs its modes as written (no agent,
no shield: what the spacecraft would execute after uplink) on the chosen backend, typically
the high-fidelity Basilisk model, and reports every limit crossed (the first decision per
limit), the worst margins and the largest predicted-vs-replayed difference per quantity. A
hand-edited procedure is verified the same way: only its modes are replayed.

Under parameter dispersions (``mass_kg=300:360,load_w=4:6``) it replays ``samples`` times
with parameters drawn uniformly from the ranges and estimates, per limit, the probability of
crossing it with a Clopper-Pearson 95 % interval: Beta(alpha/2; k, n - k + 1) and
Beta(1 - alpha/2; k + 1, n - k) quantiles for k crossings in n samples (exact for a binomial
count; lower bound 0 at k = 0, upper bound 1 at k = n).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from opsrl.jobs import Job, run_jobs
from opsrl.procedures.limits import Limit
from opsrl.procedures.plan import Trace, propagate
from opsrl.procedures.procedure import check, limits_of
from opsrl.procedures.start import from_doc
from opsrl.tasks.base import ConfigError, Params, Task

MAX_SAMPLES = 100_000
"""Most dispersion samples in one verification."""


@dataclass
class Crossing:
    """The first decision at which one limit is crossed, and how often it is."""

    limit: str
    kind: str
    decision: int
    value: float
    margin: float
    count: int

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (JSON)."""
        return dataclasses.asdict(self)


@dataclass
class Verification:
    """Result of one open-loop replay.

    Attributes:
        backend: the backend replayed on.
        decisions: decisions replayed (fewer than planned after a failure).
        planned: decisions in the procedure.
        failure: the task's failure reason if the replay failed ("" otherwise).
        crossings: one entry per limit crossed (first decision, count).
        worst_margins: limit name -> (minimum margin, its decision).
        differences: quantity -> max |predicted - replayed| over the decisions.
    """

    backend: str
    decisions: int
    planned: int
    failure: str
    crossings: list[Crossing]
    worst_margins: dict[str, tuple[float, int]]
    differences: dict[str, float] = field(default_factory=dict)

    @property
    def safety_crossed(self) -> bool:
        """True if a safety limit is crossed or the task failed."""
        return bool(self.failure) or any(c.kind == "safety" for c in self.crossings)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (JSON)."""
        return {
            "backend": self.backend,
            "decisions": self.decisions,
            "planned": self.planned,
            "failure": self.failure,
            "safety_crossed": self.safety_crossed,
            "crossings": [c.to_dict() for c in self.crossings],
            "worst_margins": {
                k: {"margin": m, "decision": i} for k, (m, i) in self.worst_margins.items()
            },
            "differences": self.differences,
        }


def assess(
    trace: Trace, limits: list[Limit]
) -> tuple[list[Crossing], dict[str, tuple[float, int]]]:
    """Crossings and worst margins of a trace (decision i is the state at its end)."""
    crossings, worst = [], {}
    for lim in limits:
        if lim.key not in trace.summary:
            continue
        v = np.asarray(trace.summary[lim.key][1:], dtype=float)
        if not len(v):
            continue
        m = lim.margin(v)
        worst[lim.name] = (float(m.min()), int(np.argmin(m)))
        hit = np.flatnonzero(lim.crossed(v))
        if len(hit):
            i = int(hit[0])
            crossings.append(Crossing(lim.name, lim.kind, i, float(v[i]), float(m[i]), len(hit)))
    return crossings, worst


def _params(task: Task, doc: dict[str, Any], overrides: dict[str, float] | None) -> Params:
    try:
        return task.params_type.nominal().replace(**doc["task_params"], **(overrides or {}))
    except ConfigError as e:
        raise ConfigError(f"task_params.{e.field}", e.value, e.why) from e


def replay(
    doc: dict[str, Any],
    backend: str | None = None,
    overrides: dict[str, float] | None = None,
    where: str = "procedure",
) -> tuple[Verification, Trace]:
    """Replay a procedure document open loop and assess it (see the module docstring).

    Args:
        doc: a procedure document (validated here).
        backend: the backend (None: the one it was planned with).
        overrides: parameter values replacing the procedure's (a dispersion sample).
        where: the file name for messages.
    """
    doc, task, modes = check(doc, where)
    backend = backend or doc["backend"]
    start = from_doc(task, doc["start"], _params(task, doc, overrides), where, "start")
    trace = propagate(
        task, start, len(modes), modes=modes, obs_model=doc["obs_model"], backend=backend
    )
    limits = limits_of(doc)
    crossings, worst = assess(trace, limits)
    diffs = {}
    for k, rep in trace.summary.items():
        pred = [d.get("predicted", {}).get(k) for d in doc["decisions"][: len(rep) - 1]]
        pairs = [(p, r) for p, r in zip(pred, rep[1:], strict=False) if p is not None]
        if pairs:
            diffs[k] = float(max(abs(p - r) for p, r in pairs))
    v = Verification(backend, len(trace.modes), len(modes), trace.failure, crossings, worst, diffs)
    return v, trace


# -- dispersions -------------------------------------------------------------------------


def parse_dispersions(text: str, task: Task) -> dict[str, tuple[float, float]]:
    """``name=lo:hi,...`` -> {name: (lo, hi)}: real-valued parameters of the task, lo <= hi.

    Raises:
        ConfigError: unknown or non-real parameter, malformed or empty range, NaN.
    """
    fields = {
        f.name: f
        for f in dataclasses.fields(task.params_type)
        if f.init and isinstance(f.default, float) and not isinstance(f.default, bool)
    }
    out: dict[str, tuple[float, float]] = {}
    for part in (p.strip() for p in text.split(",")):
        name, sep, rng = part.partition("=")
        name = name.strip()
        if not sep or ":" not in rng:
            raise ConfigError("dispersions", part, "expected NAME=LO:HI, e.g. mass_kg=300:360")
        if name not in fields:
            raise ConfigError(
                f"dispersions.{name}", rng, f"not a real-valued parameter of {task.name!r}"
            )
        if name in out:
            raise ConfigError(f"dispersions.{name}", rng, "given twice")
        lo_s, _, hi_s = rng.partition(":")
        try:
            lo, hi = float(lo_s), float(hi_s)
        except ValueError as e:
            raise ConfigError(f"dispersions.{name}", rng, "LO and HI must be numbers") from e
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise ConfigError(f"dispersions.{name}", rng, "need finite LO <= HI")
        task.params_type.nominal().replace(**{name: lo})  # validates the range ends
        task.params_type.nominal().replace(**{name: hi})
        out[name] = (lo, hi)
    if not out:
        raise ConfigError("dispersions", text, "no parameter given")
    return out


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) confidence interval of a binomial proportion k / n."""
    from scipy.stats import beta

    if not 0 <= k <= n or n < 1:
        raise ValueError(f"need 0 <= k <= n, n >= 1; got k={k}, n={n}")
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


@dataclass
class DispersionResult:
    """Per-limit crossing counts over dispersion samples, with Clopper-Pearson intervals."""

    backend: str
    ranges: dict[str, tuple[float, float]]
    samples: list[dict[str, float]]
    crossed: dict[str, list[bool]]  # limit name (and "failure") -> per sample

    def table(self, confidence: float = 0.95) -> list[dict[str, Any]]:
        """Rows: limit, crossings k, samples n, p = k / n, interval (lo, hi)."""
        n = len(self.samples)
        rows = []
        for name, hits in self.crossed.items():
            k = int(sum(hits))
            lo, hi = clopper_pearson(k, n, confidence)
            rows.append({"limit": name, "k": k, "n": n, "p": k / n, "lo": lo, "hi": hi})
        return rows

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (JSON)."""
        return {
            "backend": self.backend,
            "ranges": {k: list(v) for k, v in self.ranges.items()},
            "samples": self.samples,
            "table": self.table(),
        }


SAMPLE_JOB = "opsrl.procedures.verify:sample_job"
"""The job function of one dispersion sample (run by :func:`opsrl.jobs.run_jobs`)."""


def sample_job(cfg: dict[str, Any]) -> dict[str, bool]:
    """Replay one sample (``cfg``: doc, backend, overrides).

    Returns:
        Limit name -> whether the replay crossed it, and ``failure`` -> whether it failed.
    """
    doc = cfg["doc"]
    v, _ = replay(doc, cfg["backend"], cfg["overrides"])
    hit = {c.limit for c in v.crossings}
    out = {lim["name"]: lim["name"] in hit for lim in doc["limits"]}
    out["failure"] = bool(v.failure)
    return out


def disperse(
    doc: dict[str, Any],
    ranges: dict[str, tuple[float, float]],
    samples: int,
    seed: int = 0,
    backend: str | None = None,
    jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> DispersionResult:
    """Replay under ``samples`` uniform draws of the parameter ranges.

    Args:
        doc: a procedure document.
        ranges: parameter -> (lo, hi) (:func:`parse_dispersions`).
        samples: number of draws, 1..:data:`MAX_SAMPLES`.
        seed: seeds the one ``numpy.random.Generator`` that draws them.
        backend: the backend (None: the procedure's).
        jobs: worker processes of the job runner (:func:`opsrl.jobs.run_jobs`: Ctrl-C stops
            them at once) (default: 2 for one-simulation-per-process backends such as
            Basilisk, else 1, in this process).
        progress: called with (done, total) after each sample.
    """
    doc, task, _ = check(doc, "procedure")
    backend = backend or doc["backend"]
    if isinstance(samples, bool) or not isinstance(samples, int) or not 1 <= samples <= MAX_SAMPLES:
        raise ConfigError("samples", samples, f"must be an integer in 1..{MAX_SAMPLES:,}")
    rng = np.random.default_rng(seed)
    draws = [
        {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in ranges.items()} for _ in range(samples)
    ]
    if jobs is None:
        jobs = 2 if backend in task.process_backends else 1
    if (
        isinstance(jobs, bool)
        or not isinstance(jobs, int)
        or not 1 <= jobs <= (os.cpu_count() or 1) * 4
    ):
        raise ConfigError("jobs", jobs, "must be a positive integer")
    work = [
        Job(SAMPLE_JOB, {"doc": doc, "backend": backend, "overrides": d}, name=f"sample-{i}")
        for i, d in enumerate(draws)
    ]
    results: list[dict[str, bool]] = []
    if jobs == 1:
        for w in work:
            results.append(sample_job(w.config))
            if progress:
                progress(len(results), samples)
    else:
        res = run_jobs(work, workers=jobs, progress=progress or False)
        res.raise_if_failed("dispersions")
        keys = [*(lim["name"] for lim in doc["limits"]), "failure"]  # not run_job's wall_s
        results = [{k: res.results[w.key][k] for k in keys} for w in work]
    crossed = {name: [r[name] for r in results] for name in results[0]}
    return DispersionResult(backend, dict(ranges), draws, crossed)

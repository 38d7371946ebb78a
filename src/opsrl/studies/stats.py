"""Statistics for Table 4 that follow the field's convention, and verdicts on the paper's claims.

The convention is Agarwal et al. 2021, "Deep reinforcement learning at the edge of the
statistical precipice" (NeurIPS 2021): interquartile mean, percentile bootstrap confidence
intervals over runs, probability of improvement and performance profiles, here over the
episodes of paper Sec. V.B's comparison (Table 4).

Data layout: ``scores[agent]`` is an array of episode rewards shaped ``(n_seeds, n_ics)``; row
``i`` is training seed ``i`` (a deterministic agent such as the heuristic has one row), column
``j`` is initial condition (IC) ``j``, the same IC for every agent and seed of one IC set.
``failures[agent]`` is the matching boolean array (the episode ended in a failure state).

Paired bootstrap (:func:`draw_resamples`): each replicate draws the IC columns with
replacement ONCE, the same column indices for every agent, and the seed rows of every agent
with more than one row independently (agents in sorted name order, so the draw does not depend
on the order of a dict). A statistic of the replicate is the statistic of the resampled
``(n_seeds, n_ics)`` array; a comparison of two agents (probability of improvement) compares
them on the same resampled ICs. The interval is the percentile interval of the replicates
(numpy's linear interpolation between order statistics), ``B = 2000`` replicates by default.

Why numpy + scipy and not ``rliable==1.2.0``: rliable's ``StratifiedBootstrap`` resamples the
runs of each task independently and ``get_interval_estimates`` bootstraps each algorithm on its
own, so it cannot draw one set of IC columns shared by all agents (the pairing that makes
"X = Y + 1 on every IC" give a probability of improvement of exactly 1 in every replicate);
with ICs as tasks it never resamples the ICs at all, and with ICs as runs it loses the seeds'
rows. It also requires ``arch``, ``seaborn``, ``pandas`` and ``absl-py`` for what is here a
few lines of index arithmetic. The point statistics are rliable's definitions, and the tests
check them against ``scipy.stats`` (rliable's own ``aggregate_iqm`` is ``scipy.stats.trim_mean``
and its probability of improvement is ``scipy.stats.mannwhitneyu``'s U over run pairs).

Everything here is a pure function of numpy arrays; randomness comes only from the
``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from matplotlib.figure import Figure
from scipy import stats as sps

from opsrl.errors import ConfigError
from opsrl.figures import improvement_intervals_figure, performance_profile_figure

__all__ = [
    "PAPER_CLAIMS",
    "STATISTICS",
    "AgentStats",
    "Claim",
    "Estimate",
    "FailureRate",
    "Interval",
    "Profile",
    "Resamples",
    "Verdict",
    "agent_stats",
    "bootstrap_estimates",
    "draw_resamples",
    "failure_rate",
    "improvement_figure",
    "improvement_pairs",
    "improvement_verdict",
    "interquartile_mean",
    "judge_claim",
    "judge_claims",
    "mean_score",
    "performance_profile",
    "probabilities_of_improvement",
    "probability_of_improvement",
    "profile_figure",
    "seed_spread",
]

Array = np.ndarray
N_BOOT = 2000
"""Bootstrap replicates by default (Agarwal et al. 2021 use 2000 for their intervals)."""
CONFIDENCE = 0.95
_CHUNK_ELEMS = 4_000_000
"""Elements of one batch of replicates held at once (memory bound, not a result)."""


# ---------------------------------------------------------------- typed results


@dataclass(frozen=True)
class Interval:
    """A closed interval ``[lo, hi]`` (a confidence interval)."""

    lo: float
    hi: float

    def straddles(self, x: float) -> bool:
        """Whether ``lo <= x <= hi``."""
        return self.lo <= x <= self.hi

    def to_json(self) -> dict[str, float]:
        """As a plain dict ``{"lo", "hi"}``."""
        return {"lo": self.lo, "hi": self.hi}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Interval:
        """From :meth:`to_json`'s dict."""
        return cls(float(d["lo"]), float(d["hi"]))


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its 95 % (or ``confidence``) bootstrap interval."""

    value: float
    interval: Interval

    def to_json(self) -> dict[str, Any]:
        """As a plain dict ``{"value", "interval": {"lo", "hi"}}``."""
        return {"value": self.value, "interval": self.interval.to_json()}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Estimate:
        """From :meth:`to_json`'s dict."""
        return cls(float(d["value"]), Interval.from_json(d["interval"]))


@dataclass(frozen=True)
class FailureRate:
    """Failed episodes of all seed x IC episodes, with the Clopper-Pearson (exact) interval."""

    failures: int
    episodes: int
    interval: Interval

    @property
    def rate(self) -> float:
        """``failures / episodes``."""
        return self.failures / self.episodes

    def to_json(self) -> dict[str, Any]:
        """As a plain dict (``rate`` included for readers; ignored by :meth:`from_json`)."""
        return {
            "failures": self.failures,
            "episodes": self.episodes,
            "rate": self.rate,
            "interval": self.interval.to_json(),
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> FailureRate:
        """From :meth:`to_json`'s dict."""
        return cls(int(d["failures"]), int(d["episodes"]), Interval.from_json(d["interval"]))


@dataclass(frozen=True)
class AgentStats:
    """One agent on one IC set: sizes, mean and IQM with intervals, failure rate."""

    n_seeds: int
    n_ics: int
    mean: Estimate
    iqm: Estimate
    failure: FailureRate | None

    def to_json(self) -> dict[str, Any]:
        """As a plain dict."""
        return {
            "n_seeds": self.n_seeds,
            "n_ics": self.n_ics,
            "mean": self.mean.to_json(),
            "iqm": self.iqm.to_json(),
            "failure": None if self.failure is None else self.failure.to_json(),
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> AgentStats:
        """From :meth:`to_json`'s dict."""
        f = d.get("failure")
        return cls(
            int(d["n_seeds"]),
            int(d["n_ics"]),
            Estimate.from_json(d["mean"]),
            Estimate.from_json(d["iqm"]),
            None if f is None else FailureRate.from_json(f),
        )


@dataclass(frozen=True)
class Profile:
    """A performance profile: fraction of (seed, IC) runs with episode reward > tau, banded."""

    taus: tuple[float, ...]
    fraction: tuple[float, ...]
    lo: tuple[float, ...]
    hi: tuple[float, ...]

    def to_json(self) -> dict[str, list[float]]:
        """As a plain dict of lists."""
        return {k: list(getattr(self, k)) for k in ("taus", "fraction", "lo", "hi")}

    @classmethod
    def from_json(cls, d: Mapping[str, Sequence[float]]) -> Profile:
        """From :meth:`to_json`'s dict."""
        t, f, lo, hi = (tuple(float(v) for v in d[k]) for k in ("taus", "fraction", "lo", "hi"))
        return cls(t, f, lo, hi)


ClaimKind = Literal["improvement", "never_fails"]


@dataclass(frozen=True)
class Claim:
    """One claim of the paper, as data.

    Attributes:
        text: the claim in words, with where the paper makes it.
        kind: ``"improvement"``: agent ``x`` beats agent ``y`` (judged on the probability of
            improvement P(x > y), :func:`improvement_verdict`); ``"never_fails"``: agent ``x``
            fails on no episode (``y`` is None).
        x: the agent the claim is about (a key of ``scores``).
        y: the agent it is compared with, or None.
        ic_set: the IC set the claim is judged on (``"demo"`` or ``"random"``: the keys
            compare uses for the demonstration IC's noise seeds and the random ICs).
    """

    text: str
    kind: ClaimKind
    x: str
    y: str | None
    ic_set: str

    def to_json(self) -> dict[str, Any]:
        """As a plain dict."""
        return {
            "text": self.text,
            "kind": self.kind,
            "x": self.x,
            "y": self.y,
            "ic_set": self.ic_set,
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Claim:
        """From :meth:`to_json`'s dict."""
        return cls(str(d["text"]), d["kind"], str(d["x"]), d.get("y"), str(d["ic_set"]))


Word = Literal["reproduced", "not reproduced", "inconclusive"]


@dataclass(frozen=True)
class Verdict:
    """A claim, what was measured for it, and one word.

    ``estimate`` is the probability of improvement with its interval (``"improvement"``
    claims); ``failure`` is the failure rate with its Clopper-Pearson interval, whose upper
    bound is the number to show for ``"never_fails"`` claims.
    """

    claim: Claim
    word: Word
    estimate: Estimate | None = None
    failure: FailureRate | None = None

    def to_json(self) -> dict[str, Any]:
        """As a plain dict."""
        return {
            "claim": self.claim.to_json(),
            "word": self.word,
            "estimate": None if self.estimate is None else self.estimate.to_json(),
            "failure": None if self.failure is None else self.failure.to_json(),
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Verdict:
        """From :meth:`to_json`'s dict."""
        e, f = d.get("estimate"), d.get("failure")
        return cls(
            Claim.from_json(d["claim"]),
            d["word"],
            None if e is None else Estimate.from_json(e),
            None if f is None else FailureRate.from_json(f),
        )


_SEC_VB = "paper Sec. V.B, Table 4"
PAPER_CLAIMS: tuple[Claim, ...] = (
    Claim(
        f"shielded PPO beats the greedy-shield heuristic on random ICs ({_SEC_VB}: 'both the "
        "default PPO implementation and the S-PPO extension outperform the greedy heuristic')",
        "improvement",
        "shielded PPO",
        "heuristic",
        "random",
    ),
    Claim(
        f"PPO beats the greedy-shield heuristic on random ICs ({_SEC_VB})",
        "improvement",
        "PPO",
        "heuristic",
        "random",
    ),
    Claim(
        f"PPO beats the GA timeline on random ICs ({_SEC_VB}: 'the DRL approaches outperform "
        "the point solution produced by the GA in all circumstances')",
        "improvement",
        "PPO",
        "GA timeline",
        "random",
    ),
    Claim(
        f"shielded PPO beats the GA timeline on random ICs ({_SEC_VB})",
        "improvement",
        "shielded PPO",
        "GA timeline",
        "random",
    ),
    Claim(
        f"the GA timeline is within or above PPO on the demonstration IC ({_SEC_VB}: the GA "
        "timeline 'is treated as an upper bound', DRL 'produce[s] comparable mean rewards')",
        "improvement",
        "GA timeline",
        "PPO",
        "demo",
    ),
    Claim(
        f"the GA timeline is within or above shielded PPO on the demonstration IC ({_SEC_VB})",
        "improvement",
        "GA timeline",
        "shielded PPO",
        "demo",
    ),
    Claim(
        "shielded PPO never fails on random ICs (paper Sec. III.C: the shield enforces 'globally "
        "never allow the state to reach the failure state'; Sec. V.B: correct-by-construction)",
        "never_fails",
        "shielded PPO",
        None,
        "random",
    ),
    Claim(
        "shielded PPO never fails on the demonstration IC (paper Sec. III.C, Sec. V.B)",
        "never_fails",
        "shielded PPO",
        None,
        "demo",
    ),
)
"""Paper Sec. V.B's claims. "Within or above" is judged on P(GA > DRL) with the uniform
thresholds of :func:`improvement_verdict`: reproduced when the GA is above, not reproduced when
DRL is above, inconclusive when the interval straddles 0.5 (comparable at this data's
resolution; a bootstrap interval cannot show equivalence without a margin)."""


# ---------------------------------------------------------------- point statistics


def _check_scores(name: str, a: object) -> Array:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ConfigError(name, np.shape(arr), "scores must be shaped (n_seeds >= 1, n_ics >= 1)")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(name, "non-finite", "episode rewards must be finite")
    return arr


def _check_agents(scores: Mapping[str, object]) -> dict[str, Array]:
    if not scores:
        raise ConfigError("scores", {}, "no agents")
    out = {k: _check_scores(f"scores[{k!r}]", v) for k, v in scores.items()}
    n_ics = {k: v.shape[1] for k, v in out.items()}
    if len(set(n_ics.values())) != 1:
        raise ConfigError("scores", n_ics, "every agent must meet the same ICs (columns)")
    return out


def _mean_batched(a: Array) -> Array:
    """Mean over the last two axes (seed, IC) of ``(..., n_seeds, n_ics)``."""
    return a.mean(axis=(-2, -1))


def _iqm_batched(a: Array) -> Array:
    """Interquartile mean over the last two axes: ``scipy.stats.trim_mean(., 0.25)``."""
    flat = a.reshape(*a.shape[:-2], -1)
    return np.asarray(sps.trim_mean(flat, 0.25, axis=-1))


def mean_score(scores: object) -> float:
    """Mean episode reward over all (seed, IC) episodes of one agent."""
    return float(_mean_batched(_check_scores("scores", scores)))


def interquartile_mean(scores: object) -> float:
    """Interquartile mean (IQM) of all (seed, IC) episode rewards of one agent.

    Agarwal et al. 2021's IQM, with rliable's convention (``aggregate_iqm`` is
    ``scipy.stats.trim_mean(scores, 0.25, axis=None)``): of the ``n`` sorted scores,
    ``floor(0.25 n)`` are cut from each end and the rest averaged (whole scores only; for ``n``
    not a multiple of 4 the kept middle is slightly more than 50 %, not fractionally weighted).
    """
    return float(_iqm_batched(_check_scores("scores", scores)))


def seed_spread(scores: object) -> float:
    """Seed-to-seed spread: sample standard deviation (ddof 1) of the per-seed mean rewards.

    Each row's mean over the ICs is one seed's score; 0.0 for an agent with one row.
    """
    a = _check_scores("scores", scores)
    return float(a.mean(axis=1).std(ddof=1)) if a.shape[0] > 1 else 0.0


def improvement_pairs(
    agents: Sequence[str], baseline: str = "heuristic", shielded: tuple[str, str] | None = None
) -> list[tuple[str, str]]:
    """The comparisons the table reports (issue: each agent over the heuristic, S-PPO over PPO).

    Every other agent over ``baseline``, then shielded over plain (``shielded =
    ("shielded PPO", "PPO")`` by default) when both are present.
    """
    sh = ("shielded PPO", "PPO") if shielded is None else shielded
    pairs = [(a, baseline) for a in agents if a != baseline] if baseline in agents else []
    if sh[0] in agents and sh[1] in agents:
        pairs.append(sh)
    return pairs


STATISTICS: dict[str, Callable[[Array], Array]] = {"mean": _mean_batched, "iqm": _iqm_batched}
"""Batched statistics by name: ``(..., n_seeds, n_ics) -> (...)``."""


def probability_of_improvement(x: object, y: object) -> float:
    """P(X > Y) of agent X over agent Y on paired ICs (Agarwal et al. 2021, Sec. 5).

    Agarwal et al. define, for ``M`` tasks with ``N`` runs of X and ``K`` runs of Y,
    ``P(X > Y) = 1/M sum_m P(X_m > Y_m)`` with ``P(X_m > Y_m) = 1/(N K) sum_i sum_k
    S(x_{m,i}, y_{m,k})``, ``S(a, b) = 1`` if ``a > b``, ``1/2`` if ``a == b``, else 0 (the
    Mann-Whitney U over run pairs divided by ``N K``). Here the ICs play the tasks and the
    training seeds the runs: with ``x`` shaped ``(N, M)`` and ``y`` shaped ``(K, M)``,

        P(X > Y) = 1/(M N K) sum_j sum_i sum_k S(x[i, j], y[k, j]),

    the average over seed pairs (i, k) of the fraction of ICs on which X's episode beats Y's
    (ties 1/2). Scores are only compared within one IC, so the pairing is kept.
    """
    xa, ya = _check_scores("x", x), _check_scores("y", y)
    if xa.shape[1] != ya.shape[1]:
        raise ConfigError("y", ya.shape, f"must meet the same {xa.shape[1]} ICs as x")
    return float(_poi_batched(xa[None], ya[None])[0])


def _poi_batched(x: Array, y: Array) -> Array:
    """P(X > Y) per replicate: ``x`` (B, N, M), ``y`` (B, K, M) -> (B,)."""
    d = x[:, :, None, :] - y[:, None, :, :]
    return np.asarray((d > 0).mean(axis=(1, 2, 3)) + 0.5 * (d == 0).mean(axis=(1, 2, 3)))


def failure_rate(failures: object, confidence: float = CONFIDENCE) -> FailureRate:
    """Failure rate over all seed x IC episodes, with the Clopper-Pearson interval.

    The exact two-sided binomial interval (``scipy.stats.binomtest(k, n).proportion_ci(method=
    "exact")``): for 0 failures of 100 episodes the 95 % upper bound is
    ``1 - 0.025 ** (1 / 100) = 0.0362``. It treats the episodes as independent trials.
    """
    f = np.asarray(failures)
    if f.ndim != 2 or f.size == 0 or f.dtype != np.bool_:
        raise ConfigError("failures", (f.shape, str(f.dtype)), "must be a bool (n_seeds, n_ics)")
    k, n = int(f.sum()), int(f.size)
    ci = sps.binomtest(k, n).proportion_ci(confidence_level=confidence, method="exact")
    return FailureRate(k, n, Interval(float(ci.low), float(ci.high)))


# ---------------------------------------------------------------- paired bootstrap


@dataclass(frozen=True)
class Resamples:
    """The index draws of a paired bootstrap: one IC draw per replicate for all agents.

    Attributes:
        ic: ``(B, n_ics)`` column indices, shared by every agent.
        seeds: per agent ``(B, n_seeds)`` row indices, drawn independently per agent (all
            zeros for an agent with one row).
    """

    ic: Array
    seeds: Mapping[str, Array]

    @property
    def n_boot(self) -> int:
        """Replicates ``B``."""
        return int(self.ic.shape[0])

    def take(self, agent: str, scores: Array, sl: slice) -> Array:
        """The resampled arrays of replicates ``sl`` of one agent: ``(b, n_seeds, n_ics)``."""
        rows = self.seeds[agent][sl]
        return scores[rows[:, :, None], self.ic[sl][:, None, :]]


def draw_resamples(
    shapes: Mapping[str, tuple[int, int]], rng: np.random.Generator, n_boot: int = N_BOOT
) -> Resamples:
    """Draw ``n_boot`` paired-bootstrap replicates for agents of ``(n_seeds, n_ics)`` shapes.

    The IC columns are drawn first (``rng.integers(0, n_ics, (n_boot, n_ics))``), then each
    agent's seed rows in sorted name order. Draw once and pass the result to every function
    below so that all statistics of one table come from the same replicates.
    """
    if n_boot < 1:
        raise ConfigError("n_boot", n_boot, "must be >= 1")
    if not shapes:
        raise ConfigError("scores", {}, "no agents")
    n_ics = {s[1] for s in shapes.values()}
    if len(n_ics) != 1:
        raise ConfigError("scores", dict(shapes), "every agent must meet the same ICs (columns)")
    m = n_ics.pop()
    ic = rng.integers(0, m, size=(n_boot, m))
    seeds: dict[str, Array] = {}
    for name in sorted(shapes):
        n = shapes[name][0]
        seeds[name] = (
            rng.integers(0, n, size=(n_boot, n)) if n > 1 else np.zeros((n_boot, 1), np.intp)
        )
    return Resamples(ic, seeds)


def _resamples_for(
    scores: Mapping[str, Array],
    rng: np.random.Generator | None,
    n_boot: int,
    resamples: Resamples | None,
) -> Resamples:
    if resamples is not None:
        missing = [k for k in scores if k not in resamples.seeds]
        if missing or resamples.ic.shape[1] != next(iter(scores.values())).shape[1]:
            raise ConfigError("resamples", missing or resamples.ic.shape, "not drawn for these")
        return resamples
    if rng is None:
        raise ConfigError("rng", None, "a numpy Generator (or resamples) is needed")
    return draw_resamples({k: v.shape for k, v in scores.items()}, rng, n_boot)


def _chunks(n_boot: int, elems_per_replicate: int) -> Iterator[slice]:
    step = max(1, _CHUNK_ELEMS // max(1, elems_per_replicate))
    for start in range(0, n_boot, step):
        yield slice(start, min(n_boot, start + step))


def _percentile(reps: Array, confidence: float) -> tuple[Array, Array]:
    if not 0.0 < confidence < 1.0:
        raise ConfigError("confidence", confidence, "must be in (0, 1)")
    alpha = 100.0 * (1.0 - confidence) / 2.0
    lo, hi = np.percentile(reps, [alpha, 100.0 - alpha], axis=0)
    return lo, hi


def bootstrap_estimates(
    scores: Mapping[str, object],
    statistic: str,
    rng: np.random.Generator | None = None,
    n_boot: int = N_BOOT,
    resamples: Resamples | None = None,
    confidence: float = CONFIDENCE,
) -> dict[str, Estimate]:
    """Per agent: a statistic (``"mean"`` or ``"iqm"``) with its paired-bootstrap interval.

    Args:
        scores: agent -> episode rewards ``(n_seeds, n_ics)``, the same ICs for every agent.
        statistic: a key of :data:`STATISTICS`.
        rng: draws the replicates when ``resamples`` is not given.
        n_boot: replicates ``B`` when drawing.
        resamples: replicates from :func:`draw_resamples` (shared with other statistics).
        confidence: of the percentile interval.

    Returns:
        agent -> point estimate on the data and percentile interval over the replicates.
    """
    if statistic not in STATISTICS:
        raise ConfigError("statistic", statistic, f"one of {sorted(STATISTICS)}")
    stat = STATISTICS[statistic]
    arrays = _check_agents(scores)
    rs = _resamples_for(arrays, rng, n_boot, resamples)
    out: dict[str, Estimate] = {}
    for name, a in arrays.items():
        reps = np.concatenate([stat(rs.take(name, a, sl)) for sl in _chunks(rs.n_boot, a.size)])
        lo, hi = _percentile(reps, confidence)
        out[name] = Estimate(float(stat(a)), Interval(float(lo), float(hi)))
    return out


def probabilities_of_improvement(
    scores: Mapping[str, object],
    pairs: Sequence[tuple[str, str]],
    rng: np.random.Generator | None = None,
    n_boot: int = N_BOOT,
    resamples: Resamples | None = None,
    confidence: float = CONFIDENCE,
) -> dict[tuple[str, str], Estimate]:
    """P(X > Y) (:func:`probability_of_improvement`) with its paired-bootstrap interval.

    Each replicate resamples X's and Y's seed rows independently and both on the same IC
    columns, so the comparison stays within each IC.

    Returns:
        ``(x, y)`` -> point estimate and percentile interval, for each pair asked.
    """
    arrays = _check_agents(scores)
    for x, y in pairs:
        for k in (x, y):
            if k not in arrays:
                raise ConfigError("pairs", (x, y), f"no scores for agent {k!r}")
    rs = _resamples_for(arrays, rng, n_boot, resamples)
    out: dict[tuple[str, str], Estimate] = {}
    for x, y in pairs:
        xa, ya = arrays[x], arrays[y]
        per = xa.shape[0] * ya.shape[0] * xa.shape[1]
        reps = np.concatenate(
            [_poi_batched(rs.take(x, xa, sl), rs.take(y, ya, sl)) for sl in _chunks(rs.n_boot, per)]
        )
        lo, hi = _percentile(reps, confidence)
        point = float(_poi_batched(xa[None], ya[None])[0])
        out[(x, y)] = Estimate(point, Interval(float(lo), float(hi)))
    return out


def performance_profile(
    scores: Mapping[str, object],
    taus: Sequence[float],
    rng: np.random.Generator | None = None,
    n_boot: int = N_BOOT,
    resamples: Resamples | None = None,
    confidence: float = CONFIDENCE,
) -> dict[str, Profile]:
    """Per agent: the fraction of (seed, IC) runs whose episode reward exceeds each tau.

    Agarwal et al. 2021's run-score distribution, ``F(tau) = 1/(N M) sum_{i,j} [x_ij > tau]``
    (strictly greater), with pointwise percentile bands from the paired bootstrap.
    """
    t = np.asarray(taus, dtype=np.float64)
    if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)):
        raise ConfigError("taus", taus, "must be a non-empty 1-D grid of finite rewards")
    arrays = _check_agents(scores)
    rs = _resamples_for(arrays, rng, n_boot, resamples)

    def frac(a: Array) -> Array:  # (b, N, M) -> (b, T)
        return np.asarray((a[:, None] > t[None, :, None, None]).mean(axis=(-2, -1)))

    out: dict[str, Profile] = {}
    for name, a in arrays.items():
        reps = np.concatenate(
            [frac(rs.take(name, a, sl)) for sl in _chunks(rs.n_boot, a.size * t.size)]
        )
        lo, hi = _percentile(reps, confidence)
        point = frac(a[None])[0]
        out[name] = Profile(
            tuple(t.tolist()), tuple(point.tolist()), tuple(lo.tolist()), tuple(hi.tolist())
        )
    return out


def agent_stats(
    scores: Mapping[str, object],
    failures: Mapping[str, object] | None,
    rng: np.random.Generator | None = None,
    n_boot: int = N_BOOT,
    resamples: Resamples | None = None,
    confidence: float = CONFIDENCE,
) -> dict[str, AgentStats]:
    """Per agent of one IC set: mean and IQM with paired-bootstrap intervals, failure rate.

    Both statistics come from the same replicates. ``failures`` (agent -> bool array of the
    scores' shape) may be None or lack agents; their ``failure`` is then None.
    """
    arrays = _check_agents(scores)
    rs = _resamples_for(arrays, rng, n_boot, resamples)
    mean = bootstrap_estimates(arrays, "mean", resamples=rs, confidence=confidence)
    iqm = bootstrap_estimates(arrays, "iqm", resamples=rs, confidence=confidence)
    out: dict[str, AgentStats] = {}
    for name, a in arrays.items():
        fr = None
        if failures is not None and name in failures:
            f = np.asarray(failures[name])
            if f.shape != a.shape:
                raise ConfigError(f"failures[{name!r}]", f.shape, f"must match scores {a.shape}")
            fr = failure_rate(f, confidence)
        out[name] = AgentStats(a.shape[0], a.shape[1], mean[name], iqm[name], fr)
    return out


# ---------------------------------------------------------------- verdicts


def improvement_verdict(estimate: Estimate, threshold: float = 0.5) -> Word:
    """One word for "X beats Y" from P(X > Y) and its interval.

    ``"reproduced"`` when the lower bound exceeds 0.5, ``"not reproduced"`` when the upper
    bound is below 0.5, ``"inconclusive"`` when the interval contains 0.5.
    """
    if estimate.interval.lo > threshold:
        return "reproduced"
    if estimate.interval.hi < threshold:
        return "not reproduced"
    return "inconclusive"


def judge_claim(
    claim: Claim,
    scores: Mapping[str, Mapping[str, object]],
    failures: Mapping[str, Mapping[str, object]] | None,
    rng: np.random.Generator | None = None,
    n_boot: int = N_BOOT,
    resamples: Mapping[str, Resamples] | None = None,
) -> Verdict:
    """Measure one claim and give its word.

    Args:
        claim: the claim.
        scores: IC set -> agent -> episode rewards ``(n_seeds, n_ics)``.
        failures: IC set -> agent -> bool failures of the same shape (``"never_fails"``).
        rng: draws the replicates when ``resamples`` lacks the claim's IC set.
        n_boot: replicates when drawing.
        resamples: IC set -> replicates drawn for that set's agents (shared with the table).

    Returns:
        For ``"improvement"``: P(x > y) with its interval and :func:`improvement_verdict`'s
        word. For ``"never_fails"``: the failure rate with its Clopper-Pearson interval,
        ``"reproduced"`` when no seed fails on any IC, else ``"not reproduced"``.
    """
    if claim.kind == "never_fails":
        f = (failures or {}).get(claim.ic_set, {}).get(claim.x)
        if f is None:
            raise ConfigError("failures", (claim.ic_set, claim.x), f"needed for {claim.text!r}")
        fr = failure_rate(f)
        return Verdict(claim, "reproduced" if fr.failures == 0 else "not reproduced", failure=fr)
    if claim.kind != "improvement" or claim.y is None:
        raise ConfigError("claim.kind", claim.kind, "'improvement' (with y) or 'never_fails'")
    s = scores.get(claim.ic_set, {})
    for k in (claim.x, claim.y):
        if k not in s:
            raise ConfigError("scores", (claim.ic_set, k), f"needed for {claim.text!r}")
    rs = (resamples or {}).get(claim.ic_set)
    est = probabilities_of_improvement(s, [(claim.x, claim.y)], rng, n_boot, rs)[(claim.x, claim.y)]
    return Verdict(claim, improvement_verdict(est), estimate=est)


def _measurable(claim: Claim, scores: Mapping[str, Mapping[str, object]], failures: Any) -> bool:
    if claim.kind == "never_fails":
        return claim.x in (failures or {}).get(claim.ic_set, {})
    s = scores.get(claim.ic_set, {})
    return claim.x in s and claim.y in s


def judge_claims(
    claims: Sequence[Claim],
    scores: Mapping[str, Mapping[str, object]],
    failures: Mapping[str, Mapping[str, object]] | None,
    rng: np.random.Generator | None = None,
    n_boot: int = N_BOOT,
    resamples: Mapping[str, Resamples] | None = None,
) -> list[Verdict]:
    """:func:`judge_claim` for each claim whose agents and IC set are in the data.

    Claims about an agent or IC set that was not measured (a task without a GA, say) are left
    out, not judged; the caller can compare ``len`` with ``claims`` to say so.
    """
    return [
        judge_claim(c, scores, failures, rng, n_boot, resamples)
        for c in claims
        if _measurable(c, scores, failures)
    ]


# ---------------------------------------------------------------- figures


def profile_figure(profiles: Mapping[str, Profile], title: str) -> Figure:
    """Performance profiles (fraction of runs with reward > tau) with their bootstrap bands."""
    return performance_profile_figure(
        {k: (p.taus, p.fraction, p.lo, p.hi) for k, p in profiles.items()}, title
    )


def improvement_figure(estimates: Mapping[tuple[str, str], Estimate], title: str) -> Figure:
    """Probabilities of improvement P(X > Y): a point and its interval per pair, 0.5 marked."""
    items = [(f"P({x} > {y})", e.value, e.interval.lo, e.interval.hi)
             for (x, y), e in estimates.items()]  # fmt: skip
    return improvement_intervals_figure(items, title)

"""The comparison's results (paper Table 4, Fig. 9) and the one data model of Table 4.

:class:`CompareResult` is ``results.json`` of ``opsrl compare``
(:func:`opsrl.studies.compare.compare`), schema ``opsrl-compare/2`` (several training seeds,
the per-(seed, IC) episode rewards, the statistics of :mod:`opsrl.studies.stats` and the
verdicts on the paper's claims); a ``opsrl-compare/1`` document (one seed, written before) is
read too, its rows without intervals and without verdicts. :class:`Table4` holds
what each cell of Table 4 shows, built once from a result (:meth:`Table4.from_result`), and
renders it as Markdown (``table4.md``) and as HTML (report.html's table, whose cells carry
their values for tests): the two renderers share every number and every rounding.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from opsrl.results.base import need, opt_float, slug

__all__ = [
    "AgentResult",
    "CompareResult",
    "Curve",
    "Evaluation",
    "Fig9",
    "Fig9Ratio",
    "GACurve",
    "Table4",
    "Table4Cell",
    "Table4Row",
    "slug",
]

SCHEMA = "opsrl-compare/2"
SCHEMAS = ("opsrl-compare/1", SCHEMA)
"""The schemas :meth:`CompareResult.from_json` reads."""
IC_SETS = ("demo", "random")


@dataclass(frozen=True)
class Est:
    """A statistic with its 95 % interval (``opsrl.studies.stats.Estimate``'s JSON)."""

    value: float
    lo: float
    hi: float

    @classmethod
    def from_json(cls, doc: Any) -> Est:
        """Read ``{"value", "interval": {"lo", "hi"}}``."""
        iv = need(doc, "interval", "estimate")
        return cls(float(need(doc, "value", "estimate")), float(iv["lo"]), float(iv["hi"]))

    def text(self, digits: int = 4) -> str:
        """``value [lo, hi]``."""
        return f"{self.value:.{digits}f} [{self.lo:.{digits}f}, {self.hi:.{digits}f}]"


@dataclass(frozen=True)
class Stats:
    """One agent's statistics on one IC set (``opsrl.studies.stats.AgentStats``'s JSON)."""

    n_seeds: int
    n_ics: int
    mean: Est
    iqm: Est
    failures: int | None
    """Failed episodes of all seed x IC episodes (None: not recorded)."""
    episodes: int | None
    failure_ci: tuple[float, float] | None
    """Clopper-Pearson 95 % interval of the failure rate."""

    @classmethod
    def from_json(cls, doc: Any) -> Stats:
        """Read ``stats`` of an evaluation entry."""
        f = doc.get("failure")
        return cls(
            n_seeds=int(need(doc, "n_seeds", "stats")),
            n_ics=int(need(doc, "n_ics", "stats")),
            mean=Est.from_json(need(doc, "mean", "stats")),
            iqm=Est.from_json(need(doc, "iqm", "stats")),
            failures=None if f is None else int(f["failures"]),
            episodes=None if f is None else int(f["episodes"]),
            failure_ci=None if f is None else (float(f["interval"]["lo"]),
                                                float(f["interval"]["hi"])),
        )  # fmt: skip


@dataclass(frozen=True)
class Evaluation:
    """One agent on one backend and IC set: episode reward statistics and rates."""

    mean: float
    """Mean episode reward."""
    std: float
    """Standard deviation of the episode reward (1 sigma)."""
    episodes: int
    """Episodes evaluated."""
    failure_rate: float | None = None
    """Share of episodes that failed."""
    intervention_rate: float | None = None
    """Shield interventions per decision (None: no shield)."""
    backend: str | None = None
    """The task backend evaluated on."""
    ic: str | None = None
    """``demo`` or ``random``."""
    wall_s: float | None = None
    """Wall time of the evaluation [s] (summed over the members)."""
    n_seeds: int = 1
    """Training seeds (members) behind the numbers."""
    seeds: list[int | None] | None = None
    """The members' seeds (None: a deterministic baseline's one member)."""
    returns: list[list[float]] | None = None
    """Episode rewards ``(n_seeds, n_ics)``: row = member, column = episode (the same ICs for
    every agent); None in an ``opsrl-compare/1`` document."""
    failed: list[list[bool]] | None = None
    """Whether each of those episodes failed."""
    stats: dict[str, Any] | None = None
    """The agent's statistics as written (:class:`Stats` reads them)."""
    spread: float | None = None
    """Seed-to-seed spread: sample std (ddof 1) of the per-seed mean rewards."""

    @property
    def statistics(self) -> Stats | None:
        """:attr:`stats` typed (None in an ``opsrl-compare/1`` document)."""
        return None if self.stats is None else Stats.from_json(self.stats)

    @classmethod
    def from_json(cls, doc: Any) -> Evaluation:
        """Read one evaluation entry of ``agents.<name>.evaluations``."""
        w = "evaluation"
        return cls(
            n_seeds=int(doc.get("n_seeds", 1)),
            seeds=doc.get("seeds"),
            returns=doc.get("returns"),
            failed=doc.get("failed"),
            stats=doc.get("stats"),
            spread=opt_float(doc.get("spread")),
            mean=float(need(doc, "mean", w)),
            std=float(need(doc, "std", w)),
            episodes=int(need(doc, "episodes", w)),
            failure_rate=opt_float(doc.get("failure_rate")),
            intervention_rate=opt_float(doc.get("intervention_rate")),
            backend=doc.get("backend"),
            ic=doc.get("ic"),
            wall_s=opt_float(doc.get("wall_s")),
        )

    def to_json(self) -> dict[str, Any]:
        """The entry as results.json holds it."""
        return {
            "mean": self.mean,
            "std": self.std,
            "failure_rate": self.failure_rate,
            "intervention_rate": self.intervention_rate,
            "backend": self.backend,
            "ic": self.ic,
            "wall_s": self.wall_s,
            "episodes": self.episodes,
            **(
                {}
                if self.returns is None
                else {
                    "n_seeds": self.n_seeds,
                    "seeds": self.seeds,
                    "returns": self.returns,
                    "failed": self.failed,
                    "stats": self.stats,
                    "spread": self.spread,
                }
            ),
        }


@dataclass(frozen=True)
class AgentResult:
    """One agent of Table 4: its training interactions and its evaluations."""

    interactions: int
    """Environment interactions spent training it (0 for the baselines)."""
    evaluations: dict[str, Evaluation]
    """``"<backend>-<ic>"`` -> the evaluation there."""
    seeds: list[int | None] | None = None
    """The agent's members' seeds (None in an ``opsrl-compare/1`` document)."""

    @classmethod
    def from_json(cls, doc: Any) -> AgentResult:
        """Read one entry of ``agents``."""
        evs = need(doc, "evaluations", "agent")
        return cls(
            interactions=int(need(doc, "interactions", "agent")),
            evaluations={k: Evaluation.from_json(v) for k, v in evs.items()},
            seeds=doc.get("seeds"),
        )

    def to_json(self) -> dict[str, Any]:
        """The entry as results.json holds it."""
        return {
            "interactions": self.interactions,
            **({} if self.seeds is None else {"seeds": self.seeds}),
            "evaluations": {k: v.to_json() for k, v in self.evaluations.items()},
        }


@dataclass(frozen=True)
class GACurve:
    """The GA's best fitness so far against environment interactions (Fig. 9)."""

    interactions: list[int]
    best_so_far: list[float]

    @classmethod
    def from_json(cls, doc: Any) -> GACurve:
        """Read ``fig9.ga``."""
        return cls(list(need(doc, "interactions", "fig9.ga")),
                   list(need(doc, "best_so_far", "fig9.ga")))  # fmt: skip

    def to_json(self) -> dict[str, Any]:
        """``fig9.ga`` as results.json holds it."""
        return {"interactions": self.interactions, "best_so_far": self.best_so_far}


@dataclass(frozen=True)
class Curve:
    """PPO's learning curve from its ``metrics.csv`` (reward, failure rate when logged)."""

    column: str
    """The metrics column of the reward."""
    interactions: list[int]
    reward: list[float]
    failure_column: str | None = None
    failure_interactions: list[int] | None = None
    failure_rate: list[float] | None = None

    @classmethod
    def from_json(cls, doc: Any) -> Curve | None:
        """Read ``fig9.PPO`` or ``fig9."shielded PPO"`` (None stays None)."""
        if doc is None:
            return None
        return cls(
            column=str(need(doc, "column", "fig9 curve")),
            interactions=list(need(doc, "interactions", "fig9 curve")),
            reward=list(need(doc, "reward", "fig9 curve")),
            failure_column=doc.get("failure_column"),
            failure_interactions=doc.get("failure_interactions"),
            failure_rate=doc.get("failure_rate"),
        )

    def to_json(self) -> dict[str, Any]:
        """The curve as results.json holds it (failure entries only when logged)."""
        out: dict[str, Any] = {
            "column": self.column,
            "interactions": self.interactions,
            "reward": self.reward,
        }
        if self.failure_column is not None:
            out["failure_column"] = self.failure_column
            out["failure_interactions"] = self.failure_interactions
            out["failure_rate"] = self.failure_rate
        return out


@dataclass(frozen=True)
class Fig9Ratio:
    """Interactions PPO needed to reach the GA's best reward / the GA's (paper Fig. 9).

    When PPO never reaches it (``reached`` False), both are taken at ``level``, the lower of
    the two best rewards; ``note`` says why there is no ratio when there is no PPO curve.
    """

    ga_best: float
    ga_interactions_to_best: float | None
    ratio: float | None = None
    ppo_best: float | None = None
    ppo_interactions: float | None = None
    level: float | None = None
    reached: bool | None = None
    note: str | None = None

    @classmethod
    def from_json(cls, doc: Any) -> Fig9Ratio:
        """Read ``fig9.ratio`` / ``fig9.ratio_shielded``."""
        return cls(
            ga_best=float(need(doc, "ga_best", "fig9 ratio")),
            ga_interactions_to_best=opt_float(doc.get("ga_interactions_to_best")),
            ratio=opt_float(doc.get("ratio")),
            ppo_best=opt_float(doc.get("ppo_best")),
            ppo_interactions=doc.get("ppo_interactions"),
            level=opt_float(doc.get("level")),
            reached=doc.get("reached"),
            note=doc.get("note"),
        )

    def to_json(self) -> dict[str, Any]:
        """The ratio as results.json holds it (the keys ``fig9_ratio`` writes)."""
        out: dict[str, Any] = {
            "ga_best": self.ga_best,
            "ga_interactions_to_best": self.ga_interactions_to_best,
        }
        if self.note is not None:
            return {**out, "ratio": self.ratio, "note": self.note}
        return {**out, "ppo_best": self.ppo_best, "ppo_interactions": self.ppo_interactions,
                "ratio": self.ratio, "level": self.level, "reached": self.reached}  # fmt: skip


@dataclass(frozen=True)
class Fig9:
    """Fig. 9's curves and ratios: the GA's, PPO's and shielded PPO's."""

    ga: GACurve
    ppo: Curve | None
    shielded_ppo: Curve | None
    ratio: Fig9Ratio
    ratio_shielded: Fig9Ratio
    per_seed: dict[str, Any] | None = None
    """Every seed's curves (``seeds``, ``ga_seeds``, ``ga``, ``PPO``, ``shielded PPO``); the
    fields above are the first seed's. None in an ``opsrl-compare/1`` document."""

    def seed_curves(self, agent: str) -> list[Curve]:
        """Every seed's learning curve of ``"PPO"`` or ``"shielded PPO"`` (logged ones)."""
        if self.per_seed is None:
            c = self.curve(agent)
            return [] if c is None else [c]
        return [c for d in self.per_seed[agent] if (c := Curve.from_json(d)) is not None]

    def ga_curves(self) -> list[GACurve]:
        """Every GA seed's best-so-far curve."""
        if self.per_seed is None:
            return [self.ga]
        return [GACurve.from_json(d) for d in self.per_seed["ga"]]

    def curve(self, agent: str) -> Curve | None:
        """The learning curve of ``"PPO"`` or ``"shielded PPO"``."""
        return {"PPO": self.ppo, "shielded PPO": self.shielded_ppo}[agent]

    @classmethod
    def from_json(cls, doc: Any) -> Fig9:
        """Read ``fig9``."""
        return cls(
            ga=GACurve.from_json(need(doc, "ga", "fig9")),
            ppo=Curve.from_json(doc.get("PPO")),
            shielded_ppo=Curve.from_json(doc.get("shielded PPO")),
            ratio=Fig9Ratio.from_json(need(doc, "ratio", "fig9")),
            ratio_shielded=Fig9Ratio.from_json(need(doc, "ratio_shielded", "fig9")),
            per_seed=doc.get("per_seed"),
        )

    def to_json(self) -> dict[str, Any]:
        """``fig9`` as results.json holds it."""
        return {
            "ga": self.ga.to_json(),
            "PPO": None if self.ppo is None else self.ppo.to_json(),
            "shielded PPO": None if self.shielded_ppo is None else self.shielded_ppo.to_json(),
            "ratio": self.ratio.to_json(),
            "ratio_shielded": self.ratio_shielded.to_json(),
            **({} if self.per_seed is None else {"per_seed": self.per_seed}),
        }


@dataclass(frozen=True)
class CompareResult:
    """``results.json`` of a comparison (paper Table 4 and Fig. 9)."""

    task: str
    preset: str
    preset_values: dict[str, Any]
    """The budget (:class:`opsrl.studies.compare.Preset` as a dict)."""
    seed: int
    """Training seed."""
    backends: list[str]
    """The task's default backend first, then its process backends that were run."""
    agents: dict[str, AgentResult]
    """Agent name -> its row of Table 4, in the table's order."""
    fig9: Fig9
    paper_table4: dict[str, tuple[float, float]] = field(default_factory=dict)
    """The paper's Table 4 (demonstration, random ICs) of the agents it lists."""
    wall_s: dict[str, float] = field(default_factory=dict)
    """Wall time per part [s]."""
    eval_seed: int | None = None
    """Seed of the first evaluation episode."""
    schema: str = SCHEMA
    seeds: list[int] = field(default_factory=list)
    """Training seeds of PPO and shielded PPO ([seed] in an ``opsrl-compare/1`` document)."""
    ga_seeds: list[int] = field(default_factory=list)
    """The GA's seeds."""
    stats: dict[str, Any] = field(default_factory=dict)
    """``"<backend>-<ic>"`` -> ``n_boot``, ``improvement`` (P(x > y) with intervals) and
    ``profile`` (performance profiles), as :func:`opsrl.studies.compare.compare_statistics`
    writes them."""
    verdicts: list[dict[str, Any]] = field(default_factory=list)
    """The verdicts on paper Sec. V.B's claims (``opsrl.studies.stats.Verdict``'s JSON)."""

    def verdict_lines(self) -> list[VerdictLine]:
        """The verdicts typed, in the claims' order."""
        return [VerdictLine.from_json(v) for v in self.verdicts]

    @classmethod
    def from_json(cls, doc: Any) -> CompareResult:
        """Read ``results.json`` as :func:`opsrl.studies.compare.compare` writes it.

        Raises:
            ConfigError: a key the result needs is missing (naming it).
        """
        w = "compare result"
        paper = doc.get("paper_table4") or {}
        schema = str(doc.get("schema", SCHEMA))
        if schema not in SCHEMAS:
            from opsrl.errors import ConfigError

            raise ConfigError("schema", schema, f"a compare result reads {list(SCHEMAS)}")
        seed = int(doc.get("seed", 0))
        return cls(
            schema=schema,
            seeds=list(doc.get("seeds") or [seed]),
            ga_seeds=list(doc.get("ga_seeds") or [seed]),
            stats=dict(doc.get("stats") or {}),
            verdicts=list(doc.get("verdicts") or []),
            task=str(need(doc, "task", w)),
            preset=str(need(doc, "preset", w)),
            preset_values=dict(doc.get("preset_values") or {}),
            seed=seed,
            eval_seed=doc.get("eval_seed"),
            backends=list(need(doc, "backends", w)),
            agents={k: AgentResult.from_json(v) for k, v in need(doc, "agents", w).items()},
            fig9=Fig9.from_json(need(doc, "fig9", w)),
            paper_table4={k: (float(v[0]), float(v[1])) for k, v in paper.items()},
            wall_s={k: float(v) for k, v in (doc.get("wall_s") or {}).items()},
        )

    def to_json(self) -> dict[str, Any]:
        """The document results.json holds (an ``opsrl-compare/1`` one keeps its keys)."""
        v2 = self.schema != "opsrl-compare/1"
        return {
            "schema": self.schema,
            "task": self.task,
            "preset": self.preset,
            "preset_values": self.preset_values,
            "seed": self.seed,
            **({"seeds": self.seeds, "ga_seeds": self.ga_seeds} if v2 else {}),
            "eval_seed": self.eval_seed,
            "backends": self.backends,
            "agents": {k: v.to_json() for k, v in self.agents.items()},
            **({"stats": self.stats, "verdicts": self.verdicts} if v2 else {}),
            "fig9": self.fig9.to_json(),
            "paper_table4": {k: list(v) for k, v in self.paper_table4.items()},
            "wall_s": self.wall_s,
        }

    def improvements(self, key: str) -> list[tuple[str, str, Est]]:
        """P(x > y) with its interval on ``"<backend>-<ic>"``: ``(x, y, estimate)``."""
        return [(d["x"], d["y"], Est.from_json(d))
                for d in (self.stats.get(key) or {}).get("improvement", [])]  # fmt: skip

    def table4(self) -> Table4:
        """Table 4 of this result (:meth:`Table4.from_result`)."""
        return Table4.from_result(self)


@dataclass(frozen=True)
class VerdictLine:
    """One verdict on a claim of paper Sec. V.B (``opsrl.studies.stats.Verdict``'s JSON)."""

    text: str
    """The claim in words, with where the paper makes it."""
    kind: str
    """``improvement`` (judged on P(x > y)) or ``never_fails`` (on the failure count)."""
    x: str
    y: str | None
    ic_set: str
    word: str
    """``reproduced``, ``not reproduced`` or ``inconclusive``."""
    estimate: Est | None
    """P(x > y) with its interval (improvement claims)."""
    failures: tuple[int, int, float, float] | None
    """(failed, episodes, Clopper-Pearson lo, hi) (never-fails claims)."""

    @classmethod
    def from_json(cls, doc: Any) -> VerdictLine:
        """Read one entry of ``verdicts``."""
        c = need(doc, "claim", "verdict")
        e, f = doc.get("estimate"), doc.get("failure")
        return cls(
            text=str(c["text"]), kind=str(c["kind"]), x=str(c["x"]), y=c.get("y"),
            ic_set=str(c["ic_set"]), word=str(need(doc, "word", "verdict")),
            estimate=None if e is None else Est.from_json(e),
            failures=None if f is None else (int(f["failures"]), int(f["episodes"]),
                                             float(f["interval"]["lo"]),
                                             float(f["interval"]["hi"])),
        )  # fmt: skip

    def measured(self) -> str:
        """What was measured: ``P(x > y) = p [lo, hi]`` or the failures and their bound."""
        if self.estimate is not None:
            return f"P({self.x} > {self.y}) = {self.estimate.text(3)}"
        if self.failures is not None:
            k, n, _, hi = self.failures
            return (f"{k} of {n} episodes failed ({pct(k / n)}; Clopper-Pearson 95 % upper "
                    f"bound {pct(hi)})")  # fmt: skip
        return "-"

    def to_markdown(self) -> str:
        """``- **word**: claim: measured`` (one line of table4.md)."""
        return f"- **{self.word}**: {self.text}: {self.measured()}"


# -- Table 4 -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Table4Cell:
    """One agent on one backend and IC set: mean +/- 1 sigma over its episodes."""

    key: str
    """``"<backend>-<ic>"``."""
    mean: float
    std: float
    episodes: int
    """Episodes (ICs) per seed."""
    n_seeds: int = 1
    stats: Stats | None = None
    """Mean and IQM with their intervals (None in an ``opsrl-compare/1`` document)."""
    spread: float | None = None
    """Seed-to-seed spread (sample std of the per-seed means)."""

    def text(self) -> str:
        """``mean [lo, hi], IQM v [lo, hi], spread s``; ``mean +/- std`` without statistics."""
        st = self.stats
        if st is None:
            return f"{self.mean:.4f} +/- {self.std:.4f}"
        spread = "-" if self.spread is None or self.n_seeds < 2 else f"{self.spread:.4f}"
        return f"{st.mean.text()}, IQM {st.iqm.text()}, spread {spread}"


@dataclass(frozen=True)
class Table4Row:
    """One agent's row of Table 4."""

    agent: str
    cells: tuple[Table4Cell | None, ...]
    """Per backend, demonstration then random ICs (None: not evaluated there)."""
    failure_rate: tuple[float | None, float | None]
    """On the first backend, demonstration / random ICs."""
    intervention_rate: tuple[float | None, float | None]
    """Shield interventions per decision on the first backend (None: no shield)."""
    interactions: int
    """Environment interactions spent training the agent."""
    paper: tuple[float, float] | None
    """The paper's Table 4 (demonstration, random ICs), None where it has no row."""
    n_seeds: int = 1
    """Training seeds (members) behind the row."""
    failure_ci: tuple[tuple[float, float] | None, tuple[float, float] | None] = (None, None)
    """Clopper-Pearson 95 % intervals of the failure rates (demo / random ICs)."""


@dataclass(frozen=True)
class Table4:
    """Paper Table 4: per agent, mean +/- 1 sigma per backend and IC set, rates, budget."""

    backends: tuple[str, ...]
    rows: tuple[Table4Row, ...]
    ratio: Fig9Ratio
    """Fig. 9's ratio (PPO / GA interactions), printed below the table."""
    verdicts: tuple[VerdictLine, ...] = ()
    """The verdicts on paper Sec. V.B's claims, printed below the table."""
    improvements: tuple[tuple[str, str, str, Est], ...] = ()
    """``(ic set, x, y, P(x > y))`` on the first backend, printed below the table."""
    seeds: tuple[int, ...] = ()
    """The training seeds."""

    @property
    def with_stats(self) -> bool:
        """Whether the rows carry intervals (``opsrl-compare/2``), else the old table."""
        return any(c is not None and c.stats is not None for r in self.rows for c in r.cells)

    @classmethod
    def from_result(cls, result: CompareResult) -> Table4:
        """The table of a comparison's result."""
        main = result.backends[0]
        rows = [_row(name, agent, result, main) for name, agent in result.agents.items()]
        imps = tuple((ic, x, y, e) for ic in IC_SETS
                     for x, y, e in result.improvements(f"{main}-{ic}"))  # fmt: skip
        return cls(tuple(result.backends), tuple(rows), result.fig9.ratio,
                   tuple(result.verdict_lines()), imps, tuple(result.seeds))  # fmt: skip

    def to_markdown(self) -> str:
        """``table4.md``: per row seeds, mean and IQM with intervals, spread and rates.

        Below the table: the probabilities of improvement, the verdicts and Fig. 9's ratio
        (the old table for an ``opsrl-compare/1`` result).
        """
        if not self.with_stats:
            return self._markdown_v1()
        head = ["algorithm", "seeds"]
        for b in self.backends:
            head += [f"{b} demonstration", f"{b} random"]
        head += ["failures [95 % CI] (demo / random)", "shield interventions (demo / random)",
                 "env interactions", "paper (demo / random)"]  # fmt: skip
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for row in self.rows:
            cells = [row.agent, str(row.n_seeds)]
            cells += ["n/a" if c is None else c.text() for c in row.cells]
            fails = zip(row.failure_rate, row.failure_ci, strict=True)
            cells.append(" / ".join(_rate_ci(r, ci) for r, ci in fails))
            cells.append(_pair(row.intervention_rate))
            cells.append(f"{row.interactions:,}")
            p = row.paper
            cells.append(f"{p[0]:.4g} / {p[1]:.4g}" if p else "-")
            lines.append("| " + " | ".join(cells) + " |")
        lines += ["", _legend(self.backends, self.seeds, self.rows)]
        if self.improvements:
            lines += ["", f"Probability of improvement on {self.backends[0]} (paired bootstrap "
                      "over seeds and ICs, 95 % interval):", ""]  # fmt: skip
            lines += [f"- {IC_LABELS[ic]}: P({x} > {y}) = {e.text(3)}"
                      for ic, x, y, e in self.improvements]  # fmt: skip
        if self.verdicts:
            lines += ["", "Verdicts on paper Sec. V.B's claims:", ""]
            lines += [v.to_markdown() for v in self.verdicts]
        fig9 = _ratio_line(self.ratio)
        return "\n".join(lines + (["", fig9] if fig9 else [])) + "\n"

    def _markdown_v1(self) -> str:
        """The table of an ``opsrl-compare/1`` result, as it was written then."""
        head = ["algorithm"]
        for b in self.backends:
            head += [f"{b} demonstration", f"{b} random"]
        head += ["failures (demo / random)", "shield interventions (demo / random)",
                 "env interactions", "paper (demo / random)"]  # fmt: skip
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for row in self.rows:
            cells = [row.agent]
            cells += ["n/a" if c is None else f"{c.mean:.4f} +/- {c.std:.4f}" for c in row.cells]
            cells.append(_pair(row.failure_rate))
            cells.append(_pair(row.intervention_rate))
            cells.append(f"{row.interactions:,}")
            p = row.paper
            cells.append(f"{p[0]:.4g} / {p[1]:.4g}" if p else "-")
            lines.append("| " + " | ".join(cells) + " |")
        fig9 = _ratio_line(self.ratio)
        if fig9:
            lines += ["", fig9]
        return "\n".join(lines) + "\n"

    def to_html(self) -> str:
        """Report.html's Table 4 beside the paper's numbers (cells carry their values)."""
        v2 = self.with_stats
        head = ["algorithm", *(["seeds"] if v2 else [])]
        for b in self.backends:
            head += [f"{b}<br>demonstration", f"{b}<br>random ICs"]
        head += ["failures<br>demo / random", "shield interventions<br>demo / random",
                 "env interactions", "paper<br>demonstration", "paper<br>random"]  # fmt: skip
        rows = ["<tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>"]
        for row in self.rows:
            cells = [f"<td>{html.escape(row.agent)}</td>"]
            if v2:
                cells.append(f"<td class='num' data-seeds='{row.n_seeds}'>{row.n_seeds}</td>")
            cells += [_html_cell(c) for c in row.cells]
            if v2:
                fails = zip(row.failure_rate, row.failure_ci, strict=True)
                text = " /<br>".join(_rate_ci(r, ci) for r, ci in fails)
                cells.append(f'<td style="white-space:nowrap">{text}</td>')
            else:
                cells.append(f"<td>{_pair(row.failure_rate)}</td>")
            cells.append(f"<td>{_pair(row.intervention_rate)}</td>")
            cells.append(f"<td class='num'>{row.interactions:,}</td>")
            p = row.paper
            cells.append(
                f"<td class='paper'>{p[0]:.4g}</td><td class='paper'>{p[1]:.4g}</td>"
                if p
                else "<td>-</td><td>-</td>"
            )
            rows.append(f'<tr data-agent="{html.escape(row.agent)}">' + "".join(cells) + "</tr>")
        return '<table id="table4">' + "\n".join(rows) + "</table>"

    def verdicts_html(self) -> str:
        """The probabilities of improvement and the verdicts as HTML lists ('' for none)."""
        out = []
        if self.improvements:
            items = "".join(
                f'<li data-x="{html.escape(x)}" data-y="{html.escape(y)}" data-ic="{ic}" '
                f'data-value="{e.value!r}">{IC_LABELS[ic]}: P({html.escape(x)} &gt; '
                f"{html.escape(y)}) = {e.text(3)}</li>"
                for ic, x, y, e in self.improvements
            )
            out.append(f"<h3>Probability of improvement ({self.backends[0]})</h3>"
                       f'<ul id="improvements">{items}</ul>')  # fmt: skip
        if self.verdicts:
            items = "".join(
                f'<li class="verdict" data-word="{v.word}"><b>{v.word}</b>: '
                f"{html.escape(v.text)}: {html.escape(v.measured())}</li>"
                for v in self.verdicts
            )
            out.append(f'<h3>Verdicts on paper Sec. V.B</h3><ul id="verdicts">{items}</ul>')
        return "\n".join(out)


IC_LABELS = {"demo": "demonstration IC", "random": "random ICs"}


def _row(name: str, agent: AgentResult, result: CompareResult, main: str) -> Table4Row:
    evs = agent.evaluations
    cells = tuple(
        None
        if (ev := evs.get(f"{b}-{ic}")) is None
        else Table4Cell(
            f"{b}-{ic}", ev.mean, ev.std, ev.episodes, ev.n_seeds, ev.statistics, ev.spread
        )
        for b in result.backends
        for ic in IC_SETS
    )
    d, r = evs.get(f"{main}-demo"), evs.get(f"{main}-random")
    sd, sr = (None if e is None else e.statistics for e in (d, r))
    return Table4Row(
        agent=name,
        cells=cells,
        failure_rate=(_get(d, "failure_rate"), _get(r, "failure_rate")),
        intervention_rate=(_get(d, "intervention_rate"), _get(r, "intervention_rate")),
        interactions=agent.interactions,
        paper=result.paper_table4.get(name),
        n_seeds=max([e.n_seeds for e in evs.values()] or [1]),
        failure_ci=(None if sd is None else sd.failure_ci, None if sr is None else sr.failure_ci),
    )


def _html_cell(c: Table4Cell | None) -> str:
    if c is None:
        return "<td>n/a</td>"
    attrs = f'class="num" data-key="{c.key}" data-mean="{c.mean!r}"'
    st = c.stats
    nowrap = 'style="white-space:nowrap"'
    if st is None:
        return (f"<td {attrs}>{c.mean:.4f} &plusmn; {c.std:.4f}<small> ({c.episodes})</small>"
                "</td>")  # fmt: skip
    spread = "-" if c.spread is None or c.n_seeds < 2 else f"{c.spread:.4f}"
    return (
        f'<td {attrs} {nowrap} data-lo="{st.mean.lo!r}" data-hi="{st.mean.hi!r}" '
        f'data-iqm="{st.iqm.value!r}" data-seeds="{c.n_seeds}">{st.mean.text()}<br>'
        f"<small>IQM {st.iqm.text()}<br>spread {spread} ({c.n_seeds} x {c.episodes})</small></td>"
    )


def _legend(backends: tuple[str, ...], seeds: tuple[int, ...], rows: Sequence[Table4Row]) -> str:
    text = (
        "Each cell: mean episode reward over seeds x episodes [95 % paired bootstrap interval "
        "over training seeds and ICs], interquartile mean (IQM) [interval], seed-to-seed spread "
        f"(sample std of the per-seed means). Training seeds {_seed_text(seeds)}; every agent "
        "and seed meets the same episodes (demonstration-IC noise seeds, random ICs); the GA "
        "rows are over the GA's seeds, the heuristic and random have one run."
    )
    for b in backends[1:]:
        cells = [c for r in rows for c in r.cells if c is not None and c.key.startswith(f"{b}-")]
        if not cells:
            continue
        ics = sorted({c.key.removeprefix(f"{b}-") for c in cells}, key=IC_SETS.index)
        eps = sorted({c.episodes for c in cells})
        text += (f" {b}: {'/'.join(str(e) for e in eps)} episode(s) per seed on "
                 f"{' and '.join(IC_LABELS[ic] for ic in ics)}"
                 + ("" if len(ics) == len(IC_SETS) else " only (n/a: not re-run there)")
                 + ".")  # fmt: skip
    return text


def _seed_text(seeds: tuple[int, ...]) -> str:
    if seeds and list(seeds) == list(range(seeds[0], seeds[0] + len(seeds))) and len(seeds) > 1:
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(str(s) for s in seeds) or "-"


def _rate_ci(rate: float | None, ci: tuple[float, float] | None) -> str:
    if rate is None:
        return "-"
    if ci is None:
        return pct(rate)
    return f"{pct(rate)} [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def _ratio_line(ratio: Fig9Ratio) -> str:
    """Fig. 9's ratio below the table ('' without a ratio)."""
    if ratio.ratio is None:
        return ""
    how = (
        "reaching the GA's best"
        if ratio.reached
        else f"at the common level {ratio.level:.4f} (PPO never reached the GA's best)"
    )
    return (f"Fig. 9: PPO needed {ratio.ratio:.3g}x the GA's environment interactions "
            f"{how} (paper: 0.01-0.1x).")  # fmt: skip


def pct(x: float | None) -> str:
    """A share as a percentage with one decimal; ``-`` for None."""
    return "-" if x is None else f"{100 * x:.1f} %"


def _get(ev: Evaluation | None, name: str) -> float | None:
    return None if ev is None else getattr(ev, name)


def _pair(xs: tuple[float | None, float | None]) -> str:
    return f"{pct(xs[0])} / {pct(xs[1])}"

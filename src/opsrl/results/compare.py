"""The comparison's results (paper Table 4, Fig. 9) and the one data model of Table 4.

:class:`CompareResult` is ``results.json`` of ``opsrl compare``
(:func:`opsrl.studies.compare.compare`), schema ``opsrl-compare/1``. :class:`Table4` holds
what each cell of Table 4 shows, built once from a result (:meth:`Table4.from_result`), and
renders it as Markdown (``table4.md``) and as HTML (report.html's table, whose cells carry
their values for tests): the two renderers share every number and every rounding.
"""

from __future__ import annotations

import html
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

SCHEMA = "opsrl-compare/1"
IC_SETS = ("demo", "random")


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
    """Wall time of the evaluation [s]."""

    @classmethod
    def from_json(cls, doc: Any) -> Evaluation:
        """Read one evaluation entry of ``agents.<name>.evaluations``."""
        w = "evaluation"
        return cls(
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
        }


@dataclass(frozen=True)
class AgentResult:
    """One agent of Table 4: its training interactions and its evaluations."""

    interactions: int
    """Environment interactions spent training it (0 for the baselines)."""
    evaluations: dict[str, Evaluation]
    """``"<backend>-<ic>"`` -> the evaluation there."""

    @classmethod
    def from_json(cls, doc: Any) -> AgentResult:
        """Read one entry of ``agents``."""
        evs = need(doc, "evaluations", "agent")
        return cls(
            interactions=int(need(doc, "interactions", "agent")),
            evaluations={k: Evaluation.from_json(v) for k, v in evs.items()},
        )

    def to_json(self) -> dict[str, Any]:
        """The entry as results.json holds it."""
        return {
            "interactions": self.interactions,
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
        )

    def to_json(self) -> dict[str, Any]:
        """``fig9`` as results.json holds it."""
        return {
            "ga": self.ga.to_json(),
            "PPO": None if self.ppo is None else self.ppo.to_json(),
            "shielded PPO": None if self.shielded_ppo is None else self.shielded_ppo.to_json(),
            "ratio": self.ratio.to_json(),
            "ratio_shielded": self.ratio_shielded.to_json(),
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

    @classmethod
    def from_json(cls, doc: Any) -> CompareResult:
        """Read ``results.json`` as :func:`opsrl.studies.compare.compare` writes it.

        Raises:
            ConfigError: a key the result needs is missing (naming it).
        """
        w = "compare result"
        paper = doc.get("paper_table4") or {}
        return cls(
            schema=str(doc.get("schema", SCHEMA)),
            task=str(need(doc, "task", w)),
            preset=str(need(doc, "preset", w)),
            preset_values=dict(doc.get("preset_values") or {}),
            seed=int(doc.get("seed", 0)),
            eval_seed=doc.get("eval_seed"),
            backends=list(need(doc, "backends", w)),
            agents={k: AgentResult.from_json(v) for k, v in need(doc, "agents", w).items()},
            fig9=Fig9.from_json(need(doc, "fig9", w)),
            paper_table4={k: (float(v[0]), float(v[1])) for k, v in paper.items()},
            wall_s={k: float(v) for k, v in (doc.get("wall_s") or {}).items()},
        )

    def to_json(self) -> dict[str, Any]:
        """The document results.json holds (same keys, same order as ever)."""
        return {
            "schema": self.schema,
            "task": self.task,
            "preset": self.preset,
            "preset_values": self.preset_values,
            "seed": self.seed,
            "eval_seed": self.eval_seed,
            "backends": self.backends,
            "agents": {k: v.to_json() for k, v in self.agents.items()},
            "fig9": self.fig9.to_json(),
            "paper_table4": {k: list(v) for k, v in self.paper_table4.items()},
            "wall_s": self.wall_s,
        }

    def table4(self) -> Table4:
        """Table 4 of this result (:meth:`Table4.from_result`)."""
        return Table4.from_result(self)


# -- Table 4 -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Table4Cell:
    """One agent on one backend and IC set: mean +/- 1 sigma over its episodes."""

    key: str
    """``"<backend>-<ic>"``."""
    mean: float
    std: float
    episodes: int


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


@dataclass(frozen=True)
class Table4:
    """Paper Table 4: per agent, mean +/- 1 sigma per backend and IC set, rates, budget."""

    backends: tuple[str, ...]
    rows: tuple[Table4Row, ...]
    ratio: Fig9Ratio
    """Fig. 9's ratio (PPO / GA interactions), printed below the table."""

    @classmethod
    def from_result(cls, result: CompareResult) -> Table4:
        """The table of a comparison's result."""
        rows = []
        main = result.backends[0]
        for name, agent in result.agents.items():
            evs = agent.evaluations
            cells = tuple(
                None
                if (ev := evs.get(f"{b}-{ic}")) is None
                else Table4Cell(f"{b}-{ic}", ev.mean, ev.std, ev.episodes)
                for b in result.backends
                for ic in IC_SETS
            )
            d, r = evs.get(f"{main}-demo"), evs.get(f"{main}-random")
            rows.append(
                Table4Row(
                    agent=name,
                    cells=cells,
                    failure_rate=(_get(d, "failure_rate"), _get(r, "failure_rate")),
                    intervention_rate=(_get(d, "intervention_rate"), _get(r, "intervention_rate")),
                    interactions=agent.interactions,
                    paper=result.paper_table4.get(name),
                )
            )
        return cls(tuple(result.backends), tuple(rows), result.fig9.ratio)

    def to_markdown(self) -> str:
        """``table4.md``: mean +/- 1 sigma per IC set, failures, shield, interactions."""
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
        ratio = self.ratio
        if ratio.ratio is not None:
            how = (
                "reaching the GA's best"
                if ratio.reached
                else f"at the common level {ratio.level:.4f} (PPO never reached the GA's best)"
            )
            lines.append("")
            lines.append(
                f"Fig. 9: PPO needed {ratio.ratio:.3g}x the GA's environment interactions "
                f"{how} (paper: 0.01-0.1x)."
            )
        return "\n".join(lines) + "\n"

    def to_html(self) -> str:
        """Report.html's Table 4 beside the paper's numbers (cells carry their values)."""
        head = ["algorithm"]
        for b in self.backends:
            head += [f"{b}<br>demonstration", f"{b}<br>random ICs"]
        head += ["failures<br>demo / random", "shield interventions<br>demo / random",
                 "env interactions", "paper<br>demonstration", "paper<br>random"]  # fmt: skip
        rows = ["<tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>"]
        for row in self.rows:
            cells = [f"<td>{html.escape(row.agent)}</td>"]
            for c in row.cells:
                cells.append(
                    "<td>n/a</td>"
                    if c is None
                    else f'<td class="num" data-key="{c.key}" data-mean="{c.mean!r}">'
                    f"{c.mean:.4f} &plusmn; {c.std:.4f}<small> ({c.episodes})</small></td>"
                )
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


def pct(x: float | None) -> str:
    """A share as a percentage with one decimal; ``-`` for None."""
    return "-" if x is None else f"{100 * x:.1f} %"


def _get(ev: Evaluation | None, name: str) -> float | None:
    return None if ev is None else getattr(ev, name)


def _pair(xs: tuple[float | None, float | None]) -> str:
    return f"{pct(xs[0])} / {pct(xs[1])}"

"""A self-contained HTML report of a compare directory (paper Table 4, Fig. 9).

``write_report(dir)`` reads ``results.json`` and the demonstration traces in ``parts/``
(written by :func:`opsrl.studies.compare.compare`) and writes ``report.html`` with every
figure embedded as a base64 PNG (it opens offline: no network, no script or style from
elsewhere), plus the same figures as PNG files:

* ``table4.png``: the mean per agent and IC set with its 95 % bootstrap interval (an old
  single-seed result: +/- 1 sigma), the paper's Table 4 values marked; below the table the
  probabilities of improvement and the verdicts on paper Sec. V.B's claims;
* ``fig9.png``: best reward so far against environment interactions (log x), GA and PPO: the
  median over seeds and the min-max band over seeds;
* ``profile-<ic>.png``, ``improvement-<ic>.png``: performance profiles (fraction of runs with
  reward > tau, with bootstrap bands) and probabilities of improvement with their intervals;
* ``training.png``: PPO's training reward (and failure rate, when logged) against steps;
* ``trace-<agent>.png``: one demonstration-IC episode per agent: modes as coloured bands
  over time (eclipse shaded, shield overrides marked), stacked over every quantity of the
  state summary with the task's Table 1 thresholds (operational and safety) drawn.

With study directories (``studies``: ``opsrl report DIR --study SDIR``, repeatable; a study
directory inside DIR is found by itself; or DIR itself a study directory) the report adds,
per study, its table and the figure the study wrote:

* sensitivity (paper Sec. V.A, Table 3, Fig. 10): per hyperparameter and value the evaluated
  reward, mean +/- 1 sigma over seeds, and the linear fit's slope and r^2; ``fig10.png``;
* robustness (Sec. V.C, Table 5, Figs. 12-13): per agent the nominal reward, the share of the
  grid keeping 90 % of it and the failing share; ``fig12.png``; for LEO with a Basilisk grid
  the surrogate and Basilisk mean reward per point and their difference,
  ``fig12_basilisk.png``;
* intrinsic dimension (Sec. II.C / V.D, Table 6, Fig. 14): d_int90 per observation model
  beside the paper's Table 6; ``fig14.png``.

A study directory that has job records but no ``results.json`` (interrupted, or with failed
jobs), or whose results say jobs are missing, is reported as incomplete, with the command
that finishes it.

The report reads files only, through the typed results of :mod:`opsrl.results` (Table 4 from
the same :class:`~opsrl.results.compare.Table4` model as ``table4.md``); it never imports
agents or re-runs anything.
"""

from __future__ import annotations

import base64
import html
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from opsrl.figures import (
    improvement_intervals_figure,
    mode_timeline_figure,
    performance_profile_figure,
)
from opsrl.results.base import slug
from opsrl.results.compare import CompareResult, pct
from opsrl.results.studies import (
    IntrinsicDimResult,
    RobustnessResult,
    SensitivityResult,
    read_study,
)
from opsrl.tasks.base import ConfigError, get_task

IC_LABELS = {"demo": "demonstration", "random": "random ICs"}


def _load(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError as e:
        raise ConfigError("report", str(path), "file not found (run `opsrl compare` first)") from e
    except json.JSONDecodeError as e:
        raise ConfigError("report", str(path), f"not valid JSON: {e}") from e


def _png(fig: Figure, path: Path) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    data = buf.getvalue()
    path.write_bytes(data)
    return base64.b64encode(data).decode("ascii")


# -- figures -----------------------------------------------------------------------------


def table4_figure(results: CompareResult) -> Figure:
    """Grouped bars per agent and IC set; the paper's values as diamonds.

    Error bars: the mean's 95 % paired bootstrap interval (``opsrl-compare/2``), else 1 sigma.
    """
    agents = list(results.agents)
    cols = [f"{b}-{ic}" for b in results.backends for ic in ("demo", "random")]
    fig, ax = plt.subplots(figsize=(10, 4.2))
    width = 0.8 / len(cols)
    x = np.arange(len(agents))

    def offset(j: int) -> float:
        return (j - (len(cols) - 1) / 2) * width

    for j, c in enumerate(cols):
        evs = [results.agents[a].evaluations.get(c) for a in agents]
        means = [np.nan if ev is None else ev.mean for ev in evs]
        stds: Any = [0.0 if ev is None else ev.std for ev in evs]
        if results.stats:  # the 95 % bootstrap interval of the mean instead of 1 sigma
            sts = [None if ev is None else ev.statistics for ev in evs]
            stds = np.array([[0.0, 0.0] if s is None else [s.mean.value - s.mean.lo,
                              s.mean.hi - s.mean.value] for s in sts]).T  # fmt: skip
        b, ic = c.rsplit("-", 1)
        ax.bar(
            x + (j - (len(cols) - 1) / 2) * width,
            means,
            width,
            yerr=stds,
            capsize=2,
            label=f"{b}, {IC_LABELS[ic]}",
            alpha=0.85,
        )
    paper = results.paper_table4
    first = True
    for i, a in enumerate(agents):
        for k, v in enumerate(paper.get(a, ())):  # beside the first backend's demo / random
            ax.plot(i + offset(k), v, "kD", ms=6, label="paper Table 4" if first else None)
            first = False
    ax.legend(fontsize=8, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.18))
    ax.set_xticks(x, agents, rotation=15)
    ax.set_ylabel("episode reward (max 1, failure -1)")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_title(f"Table 4 reproduction: {results.task} ({results.preset} preset)")
    return fig


def _best_so_far_on(grid: np.ndarray, xs: Sequence[float], ys: Sequence[float]) -> np.ndarray:
    """A curve's running maximum at each ``grid`` point (NaN before its first point)."""
    x = np.asarray(xs, dtype=np.float64)
    best = np.maximum.accumulate(np.asarray(ys, dtype=np.float64))
    idx = np.searchsorted(x, grid, side="right") - 1
    return np.where(idx >= 0, best[np.clip(idx, 0, None)], np.nan)


def _band(
    ax: Any, curves: Sequence[tuple[Sequence[float], Sequence[float]]], colour: str, label: str
) -> None:
    """The median over seeds of the best reward so far and its min-max band over seeds."""
    lo = min(float(c[0][0]) for c in curves)
    hi = max(float(c[0][-1]) for c in curves)
    grid = np.geomspace(max(lo, 1.0), max(hi, lo + 1.0), 200)
    m = np.stack([_best_so_far_on(grid, x, y) for x, y in curves])
    ok = ~np.isnan(m).any(axis=0)
    n = len(curves)
    ax.plot(grid[ok], np.median(m[:, ok], axis=0), color=colour,
            label=f"{label}, median of {n} seed{'s' if n > 1 else ''}")  # fmt: skip
    if n > 1:
        ax.fill_between(grid[ok], m[:, ok].min(axis=0), m[:, ok].max(axis=0), color=colour,
                        alpha=0.2, lw=0, label=f"{label}, min-max over seeds")  # fmt: skip


def fig9_figure(results: CompareResult) -> Figure:
    """Best reward so far against environment interactions (paper Fig. 9, log x).

    Per agent the median over its seeds and the min-max band over seeds (GA: its seeds on the
    demonstration IC; PPO: each seed's logged training reward on random ICs).
    """
    f9 = results.fig9
    fig, ax = plt.subplots(figsize=(7.5, 4.4))
    gas = [(g.interactions, g.best_so_far) for g in f9.ga_curves() if g.interactions]
    if gas:
        _band(ax, gas, "C3", "GA timeline (demo IC)")
    for name, colour in (("PPO", "C0"), ("shielded PPO", "C2")):
        cs = [(c.interactions, c.reward) for c in f9.seed_curves(name) if c.reward]
        if cs:
            col = f9.seed_curves(name)[0].column
            _band(ax, cs, colour, f"{name} ({col}, random ICs)")
    r = f9.ratio
    ax.axhline(r.ga_best, color="C3", ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("environment interactions (decisions simulated)")
    ax.set_ylabel("best episode reward so far")
    seed = results.seeds[0] if results.seeds else results.seed
    if r.ratio is not None:
        what = "reach GA best" if r.reached else f"reach {r.level:.3f}"
        ax.set_title(f"Fig. 9: PPO/GA interactions to {what} = {r.ratio:.3g} (seed {seed})")
    else:
        ax.set_title("Fig. 9: best reward so far")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=2)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return fig


def stats_figures(results: CompareResult, d: Path) -> list[tuple[str, str, str]]:
    """The performance profiles and probabilities of improvement of the first backend."""
    main = results.backends[0]
    figs: list[tuple[str, str, str]] = []
    for ic in ("random", "demo"):
        st = results.stats.get(f"{main}-{ic}")
        if not st:
            continue
        label = IC_LABELS[ic]
        prof = {a: (p["taus"], p["fraction"], p["lo"], p["hi"]) for a, p in st["profile"].items()}
        fig = performance_profile_figure(prof, f"Performance profile, {label} ({main})")
        figs.append((f"profile-{ic}", f"Performance profile: {label}",
                     _png(fig, d / f"profile-{ic}.png")))  # fmt: skip
        items = [(f"P({x} > {y})", e.value, e.lo, e.hi) for x, y, e in results.improvements(
            f"{main}-{ic}")]  # fmt: skip
        fig = improvement_intervals_figure(items, f"Probability of improvement, {label}")
        figs.append((f"improvement-{ic}", f"Probability of improvement: {label}",
                     _png(fig, d / f"improvement-{ic}.png")))  # fmt: skip
    return figs


def training_figure(results: CompareResult) -> Figure:
    """PPO training curves from metrics.csv (reward, failure rate when logged)."""
    f9 = results.fig9
    curves = {n: f9.curve(n) for n in ("PPO", "shielded PPO")}
    has_fail = any(c is not None and c.failure_rate for c in curves.values())
    fig, axes = plt.subplots(
        2 if has_fail else 1, 1, figsize=(7.5, 5 if has_fail else 3.2), sharex=True, squeeze=False
    )
    for name, colour in (("PPO", "C0"), ("shielded PPO", "C2")):
        c = curves[name]
        if c is None:
            continue
        axes[0, 0].plot(c.interactions, c.reward, color=colour, label=name)
        if has_fail and c.failure_rate:
            axes[1, 0].plot(c.failure_interactions, c.failure_rate, color=colour, label=name)
    col = next((c.column for c in curves.values() if c is not None), "reward")
    axes[0, 0].set_ylabel(col)
    if axes[0, 0].get_legend_handles_labels()[0]:
        axes[0, 0].legend(fontsize=8)
    else:
        axes[0, 0].text(
            0.5,
            0.5,
            "no finished training episode logged",
            ha="center",
            transform=axes[0, 0].transAxes,
        )
    axes[0, 0].grid(alpha=0.3)
    if has_fail:
        axes[1, 0].set_ylabel("failure rate")
        axes[1, 0].grid(alpha=0.3)
    axes[-1, 0].set_xlabel("environment steps")
    axes[0, 0].set_title("PPO training curves (metrics.csv)")
    return fig


def trace_figure(trace: dict[str, Any]) -> Figure:
    """One episode: mode bands (+ eclipse, shield overrides) over the state summary."""
    fail = f", failed: {trace['failure']}" if trace["failure"] else ""
    title = f"{trace['agent']}: demonstration IC, return {trace['return']:.4f}{fail}"
    return mode_timeline_figure(trace, title)


# -- html --------------------------------------------------------------------------------


def _fmt(x: float | None, digits: int = 4) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


_STYLE = """
body{font-family:sans-serif;max-width:1100px;margin:1em auto;color:#222}
table{border-collapse:collapse;font-size:13px}td,th{border:1px solid #bbb;padding:3px 6px}
th{background:#eee}td.num{text-align:right}td.paper{color:#555;text-align:right}
img{max-width:100%;border:1px solid #ddd;margin:4px 0}small{color:#777}
p.incomplete{background:#fff3cd;border:1px solid #e0c36a;padding:6px}h2.study{margin-top:1.6em}
pre#render-check{display:none}
"""

_CHECK = """
<script>
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var out = imgs.map(function (im) { return {id: im.id, w: im.naturalWidth, h: im.naturalHeight,
                                             ok: im.complete && im.naturalWidth > 0}; });
  var pre = document.getElementById('render-check');
  pre.textContent = JSON.stringify(out);
  pre.setAttribute('data-all-ok', String(out.every(function (o) { return o.ok; })));
});
</script>
"""


STUDY_SCHEMAS = {
    "opsrl-sensitivity/1": "sensitivity",
    "opsrl-robustness/1": "robustness",
    "opsrl-intrinsic-dim/1": "intrinsic-dim",
}
STUDY_FIGURES = {
    "sensitivity": (("fig10.png", "Fig. 10: reward against each hyperparameter"),),
    "robustness": (
        ("fig12.png", "Figs. 12-13: GP mean reward over the Table 5 grid"),
        ("fig12_basilisk.png", "Basilisk - surrogate mean reward per point"),
    ),
    "intrinsic-dim": (("fig14.png", "Fig. 14: reward against subspace dimension d"),),
}


def is_study_dir(path: Path) -> bool:
    """A directory written by ``opsrl study`` (finished or not): results.json or jobs/."""
    p = Path(path)
    if (p / "results.json").is_file():
        try:
            return json.loads((p / "results.json").read_text()).get("schema") in STUDY_SCHEMAS
        except (json.JSONDecodeError, AttributeError):
            return False
    return (p / "jobs").is_dir() and not (p / "parts").is_dir()


def _job_counts(d: Path) -> tuple[int, int]:
    jobs = d / "jobs"
    failed = len(list(jobs.glob("*.failed.json")))
    done = len([f for f in jobs.glob("*.json") if not f.name.endswith(".failed.json")])
    return done, failed


def _first_failure(d: Path) -> str:
    for f in sorted((d / "jobs").glob("*.failed.json")):
        try:
            return str(json.loads(f.read_text()).get("error", ""))
        except json.JSONDecodeError:
            return f"{f.name}: not valid JSON"
    return ""


def _incomplete(d: Path, what: str) -> str:
    done, failed = _job_counts(d)
    first = _first_failure(d)
    fail = f", {failed} failed (first: {html.escape(first)})" if failed else ""
    return (
        f'<p class="incomplete" data-study-dir="{html.escape(str(d))}"><b>Incomplete:</b> '
        f"{html.escape(what)} ({done} job(s) finished{fail}). Rerun the same "
        f"<code>opsrl study ... --out {html.escape(str(d))}</code> to finish it: finished jobs "
        "are kept.</p>"
    )


def _signed(x: float) -> str:
    """4 decimals with the sign; ``0.0000`` when it rounds to zero (as the study's table)."""
    return "0.0000" if round(x, 4) == 0 else f"{x:+.4f}"


def sensitivity_html(r: SensitivityResult) -> str:
    """Table 3: per hyperparameter and value mean +/- 1 sigma over seeds; fits."""
    rows = ["<tr><th>hyperparameter</th><th>value</th><th>reward, mean &plusmn; 1 sigma</th>"
            "<th>seeds</th></tr>"]  # fmt: skip
    for name, d in r.hyperparameters.items():
        for v in d.values:
            rows.append(
                f'<tr data-hp="{html.escape(name)}" data-value="{v.value!r}">'
                f"<td>{html.escape(name)}</td><td class='num'>{v.value:g}</td>"
                f'<td class="num" data-mean="{v.mean!r}">{v.mean:.4f} &plusmn; '
                f"{v.std:.4f}</td><td class='num'>{v.n}</td></tr>"
            )
    fits = ["<tr><th>hyperparameter</th><th>slope</th><th>r<sup>2</sup></th></tr>"]
    for name, d in r.hyperparameters.items():
        f = d.fit
        cells = (
            "<td>-</td><td>-</td>"
            if f.slope is None
            else f'<td class="num" data-slope="{f.slope!r}">{f.slope:.4g}</td>'
            f"<td class='num'>{f.r2:.3f}</td>"
        )
        fits.append(f'<tr data-fit="{html.escape(name)}"><td>{html.escape(name)}</td>{cells}</tr>')
    return (
        '<table class="table3">' + "\n".join(rows) + "</table><p></p>"
        '<table class="table3-fit">' + "\n".join(fits) + "</table>"
    )


def robustness_html(r: RobustnessResult) -> str:
    """Table 5's summary per agent, then the Basilisk comparison per point (when run)."""
    rows = ["<tr><th>agent</th><th>nominal reward (GP)</th><th>grid keeping 90 %</th>"
            "<th>grid points failing</th><th>failure rate</th></tr>"]  # fmt: skip
    for a, d in r.agents.items():
        rows.append(
            f'<tr data-agent="{html.escape(a)}"><td>{html.escape(a)}</td>'
            f'<td class="num" data-nominal="{d.nominal_reward!r}">{d.nominal_reward:.4f}'
            f"</td><td class='num'>{d.share_keep90:.0%}</td>"
            f"<td class='num'>{d.share_failing_points:.0%}</td>"
            f"<td class='num'>{pct(d.failure_rate)}</td></tr>"
        )
    n = r.preset_values.get("points")
    pts = f"{n} x {n} points, " if n else ""
    out = (
        f"<p>Each agent from the demonstration IC over the Table 5 grid ({pts}"
        f"{r.preset_values.get('samples', '?')} episode(s) per point). A Gaussian "
        "process fitted to every episode's reward gives the mean reward over the grid (the "
        "contours below); <i>nominal reward</i> is its value at the nominal parameters, "
        "<i>grid keeping 90 %</i> the share of the grid where the mean stays within 10 % of "
        "it, <i>grid points failing</i> the share of sampled points where an episode failed "
        "(red dots), <i>failure rate</i> the share of all episodes that failed.</p>"
        '<table class="table5">' + "\n".join(rows) + "</table>"
    )
    bsk = r.basilisk
    if not bsk:
        return out
    agents = list(bsk.agents)
    names = bsk.param_names
    head = "".join(f"<th>{html.escape(n)}</th>" for n in names)
    head += "".join(f"<th>{html.escape(a)}<br>surrogate / Basilisk (diff)</th>" for a in agents)
    brows = [f"<tr>{head}</tr>"]
    for p in bsk.points:
        key = ",".join(f"{p.params[n]:g}" for n in names)
        cells = "".join(f"<td class='num'>{p.params[n]:g}</td>" for n in names)
        for a in agents:
            c = p.agents[a]
            fail = " F" if c.failed else ""
            cells += (
                f'<td class="num" data-agent="{html.escape(a)}" data-diff="{c.diff!r}">'
                f"{c.surrogate:.4f} / {c.basilisk:.4f} ({_signed(c.diff)}){fail}</td>"
            )
        brows.append(f'<tr data-point="{key}">{cells}</tr>')
    worst = "".join(f"<td class='num'>{bsk.agents[a].max_abs_diff:.4f}</td>" for a in agents)
    brows.append(f"<tr><td colspan='{len(names)}'>max |diff|</td>{worst}</tr>")
    wall = None if bsk.job_wall_s is None else bsk.job_wall_s.sum
    wall_txt = f" Basilisk process time {wall:.0f} s." if wall is not None else ""
    return (
        out + f"<p>LEO on Basilisk at the {html.escape(str(bsk.grid))} grid: mean "
        f"demonstration-IC reward on the surrogate and on Basilisk ({bsk.samples} "
        "episode(s) per point, the same seeds) and their difference, Basilisk minus "
        f"surrogate (F: an episode failed).{wall_txt}</p>"
        '<table class="table5-basilisk">' + "\n".join(brows) + "</table>"
    )


def intrinsic_dim_html(r: IntrinsicDimResult) -> str:
    """Table 6: d_int90 per observation model, the paper's Table 6 beside it."""
    rows = ["<tr><th>problem</th><th>D</th><th>baseline reward</th><th>d_int90 (ours)</th>"
            "</tr>"]  # fmt: skip
    for om, d in r.obs_models.items():
        di = d.d_int90
        cell = f"{di:,}" if di is not None else f"&gt; {d.largest_d:,}"
        rows.append(
            f'<tr data-obs="{html.escape(om)}"><td>{html.escape(r.task)} {html.escape(om)}'
            f"</td><td class='num'>{d.D:,}</td>"
            f'<td class="num" data-mean="{d.baseline.mean!r}">'
            f"{d.baseline.mean:.4f}</td><td class='num' data-dint90='{di}'>{cell}</td></tr>"
        )
    paper = ["<tr><th>paper Table 6</th><th>d_int90</th></tr>"]
    paper += [
        f"<tr><td>{html.escape(k)}</td><td class='paper'>{html.escape(v)}</td></tr>"
        for k, v in r.paper_table6.items()
    ]
    how = ""
    if r.trainer is not None:  # studies written since the jax trainer: trainer and projection
        proj = {p for d in r.obs_models.values() for p in (d.projections or {}).values()}
        used = f" (used: {', '.join(sorted(str(p) for p in proj))})" if proj else ""
        proj_txt = html.escape(f"{r.projection}{used}")
        how = f"<p><small>trainer {html.escape(r.trainer)}; projection {proj_txt}</small></p>"
    return (
        '<table class="table6">'
        + "\n".join(rows)
        + "</table><p></p>"
        + how
        + '<table class="table6-paper">'
        + "\n".join(paper)
        + "</table>"
    )


def _sensitivity_gaps(r: SensitivityResult) -> str:
    """What a sensitivity table lacks: failed jobs, values with fewer seeds than the preset's."""
    seeds = r.preset_values.get("seeds")
    short = [f"{name}={v.value:g} ({v.n} of {seeds} seeds)"
             for name, h in r.hyperparameters.items() for v in h.values
             if seeds is not None and v.n < seeds]  # fmt: skip
    if not r.failed and not short:
        return ""
    what = f"{len(r.failed)} job(s) of the table failed"
    return what + ("; values short of seeds: " + ", ".join(short) if short else "")


def _has_process_backend(task: str) -> bool:
    """Whether ``task`` declares a process backend (Basilisk: the robustness re-evaluation)."""
    try:
        return bool(get_task(task).process_backends)
    except ConfigError:  # a study of a task not installed here
        return False


def study_section(directory: Path) -> tuple[list[str], list[tuple[str, str, str]]]:
    """HTML blocks and (id, title, base64 PNG) figures of one study directory.

    Raises:
        ConfigError: ``directory`` is not a study directory.
    """
    d = Path(directory)
    label = html.escape(str(d))
    if not (d / "results.json").is_file():
        if (d / "jobs").is_dir():
            return [f"<h2>Study in {label}</h2>",
                    _incomplete(d, "no results.json yet")], []  # fmt: skip
        raise ConfigError("study", str(d), "not an opsrl study directory (no results.json, no "
                          "jobs/): pass the --out of `opsrl study`")  # fmt: skip
    r = read_study(_load(d / "results.json"), str(d / "results.json"))
    kind = STUDY_SCHEMAS[r.schema]
    pv = r.preset_values
    title = {"sensitivity": "Sensitivity (Table 3, Figs. 10-11)",
             "robustness": "Robustness (Table 5, Figs. 12-13)",
             "intrinsic-dim": "Intrinsic dimension (Table 6, Fig. 14)"}[kind]  # fmt: skip
    preset = r.preset
    sub = f", {html.escape(str(preset))} preset" if preset else ""
    blocks = [f'<h2 class="study" data-kind="{kind}">{title}: {html.escape(r.task)}{sub}</h2>',
              f"<p><small>study directory {label}; preset values "
              f"{html.escape(json.dumps(pv))}</small></p>"]  # fmt: skip
    if isinstance(r, SensitivityResult):
        gaps = _sensitivity_gaps(r)
        if gaps:
            blocks.append(_incomplete(d, gaps))
        blocks.append(sensitivity_html(r))
    elif isinstance(r, RobustnessResult):
        blocks.append(robustness_html(r))
        if pv.get("basilisk_grid") and _has_process_backend(r.task) and r.basilisk is None:
            blocks.append(_incomplete(d, "the Basilisk comparison of the "
                                      f"{pv['basilisk_grid']} grid has not finished"))  # fmt: skip
    else:
        blocks.append(intrinsic_dim_html(r))
    wall = None if r.job_wall_s is None else r.job_wall_s.sum
    if wall is not None:
        blocks.append(f"<p><small>job process time {wall:.0f} s</small></p>")
    figs = []
    for name, ftitle in STUDY_FIGURES[kind]:
        f = d / name
        if name == "fig12_basilisk.png" and getattr(r, "basilisk", None) is None:
            continue
        if f.is_file():
            fid = f"{kind}-{d.name}-{f.stem}"
            figs.append((fid, f"{ftitle} ({r.task})", base64.b64encode(f.read_bytes()).decode()))
        else:
            blocks.append(f"<p class='incomplete'>missing figure {html.escape(str(f))}</p>")
    return blocks, figs


def find_studies(directory: Path) -> list[Path]:
    """Study directories directly inside ``directory`` (sorted by name)."""
    return [p for p in sorted(Path(directory).iterdir()) if p.is_dir() and is_study_dir(p)]


def write_report(directory: Path, studies: Sequence[Path] = ()) -> Path:
    """Write ``report.html`` and the PNG figures into ``directory``; returns the HTML path.

    ``directory``: a compare directory (its study subdirectories are added by themselves) or
    a study directory; ``studies``: more study directories to add (module doc).
    """
    d = Path(directory)
    extra = [Path(x) for x in studies]
    body: list[str]
    if is_study_dir(d):
        body, title = [], "opsrl studies"
        dirs = [d, *extra]
    else:
        body, title = _compare_body(d)
        dirs = [*find_studies(d), *extra]
    seen: set[Path] = set()
    for sd in dirs:
        if sd.resolve() in seen:
            continue
        seen.add(sd.resolve())
        blocks, sfigs = study_section(sd)
        body += blocks
        for fid, ftitle, b64 in sfigs:
            body.append(f"<h3>{html.escape(ftitle)}</h3>")
            body.append(
                f'<img id="{html.escape(fid)}" alt="{html.escape(ftitle)}" '
                f'src="data:image/png;base64,{b64}">'
            )
    if not body:
        raise ConfigError("report", str(d), "nothing to report")
    if title == "opsrl studies":
        body.insert(0, "<h1>opsrl studies</h1>")
    body.append('<pre id="render-check" data-all-ok="pending"></pre>')
    page = (
        "<!DOCTYPE html><html><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title>"
        f"<style>{_STYLE}</style></head><body>" + "\n".join(body) + _CHECK + "</body></html>"
    )
    out = d / "report.html"
    tmp = d / "report.html.tmp"
    tmp.write_text(page)
    tmp.replace(out)
    return out


def _table_intro(results: CompareResult, eval_seed: Any) -> str:
    """The sentence above Table 4: what a cell shows (with or without intervals)."""
    if not results.stats:
        return ("<p>Mean episode reward &plusmn; 1 sigma (episodes in brackets); demonstration IC "
                "with different noise seeds and random ICs, seeds from "
                f"{eval_seed}. Paper values: Table 4.</p>")  # fmt: skip
    seeds = ", ".join(str(s) for s in results.seeds)
    return (
        "<p>Per cell: mean episode reward over training seeds x episodes with its 95 % paired "
        "bootstrap interval (seeds and ICs resampled, the same ICs for every agent); below it "
        "the interquartile mean (IQM) with its interval, the seed-to-seed spread (sample std "
        "of the per-seed means) and seeds x episodes. Demonstration IC with different noise "
        f"seeds and random ICs, seeds from {eval_seed}; training seeds {html.escape(seeds)}, "
        f"GA seeds {html.escape(', '.join(str(s) for s in results.ga_seeds))}. Paper values: "
        "Table 4.</p>"
    )


def _compare_body(d: Path) -> tuple[list[str], str]:
    """The compare directory's part of the page (Table 4, Fig. 9, training, traces)."""
    doc = _load(d / "results.json")
    if not isinstance(doc, dict) or "agents" not in doc or "fig9" not in doc:
        raise ConfigError("report", str(d / "results.json"), "not an opsrl compare result")
    results = CompareResult.from_json(doc)
    figs: list[tuple[str, str, str]] = []
    figs.append(("table4", "Table 4 reproduction", _png(table4_figure(results), d / "table4.png")))
    figs.append(("fig9", "Fig. 9: sample efficiency", _png(fig9_figure(results), d / "fig9.png")))
    figs += stats_figures(results, d)
    figs.append(
        ("training", "PPO training curves", _png(training_figure(results), d / "training.png"))
    )
    traces = []
    for path in sorted((d / "parts").glob("trace-*.json")):
        tr = _load(path)
        traces.append((path.stem, tr))
    order = {slug(a): i for i, a in enumerate(results.agents)}
    traces.sort(key=lambda x: order.get(x[0].removeprefix("trace-"), len(order)))
    for stem, tr in traces:
        figs.append(
            (
                stem,
                f"{tr['agent']}: demonstration-IC episode",
                _png(trace_figure(tr), d / f"{stem}.png"),
            )
        )
    ratio = results.fig9.ratio
    if ratio.ratio is not None:
        how = (
            "to reach the GA's best reward"
            if ratio.reached
            else f"to reach {ratio.level:.4f}, the lower of the two best rewards "
            "(PPO never reached the GA's best)"
        )
        ratio_txt = (
            f"PPO needed {ratio.ratio:.3g} times the GA's environment interactions "
            f"{how} (paper: 10-100x fewer, i.e. 0.01-0.1)."
        )
    else:
        ratio_txt = "Fig. 9 ratio: not available (no PPO learning curve logged)."
    walls = ", ".join(f"{k} {v:.0f} s" for k, v in results.wall_s.items())
    table = results.table4()
    eval_seed = "" if results.eval_seed is None else results.eval_seed
    body = [
        f"<h1>opsrl compare: {html.escape(results.task)} "
        f"({html.escape(str(results.preset))} preset)</h1>",
        _table_intro(results, eval_seed),
        table.to_html(),
        table.verdicts_html(),
        f"<p id='fig9-ratio'>{html.escape(ratio_txt)}</p>",
        f"<p><small>wall time: {html.escape(walls)}</small></p>",
    ]
    for fid, ftitle, b64 in figs:
        body.append(f"<h2>{html.escape(ftitle)}</h2>")
        body.append(
            f'<img id="{fid}" alt="{html.escape(ftitle)}" src="data:image/png;base64,{b64}">'
        )
    return body, f"opsrl compare {results.task}"

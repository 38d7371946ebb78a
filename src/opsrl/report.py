"""A self-contained HTML report of a compare directory (paper Table 4, Fig. 9).

``write_report(dir)`` reads ``results.json`` and the demonstration traces in ``parts/``
(written by :func:`opsrl.studies.compare.compare`) and writes ``report.html`` with every
figure embedded as a base64 PNG (it opens offline: no network, no script or style from
elsewhere), plus the same figures as PNG files:

* ``table4.png``: mean +/- 1 sigma per agent and IC set, the paper's Table 4 values marked;
* ``fig9.png``: best reward so far against environment interactions (log x), GA and PPO;
* ``training.png``: PPO's training reward (and failure rate, when logged) against steps;
* ``trace-<agent>.png``: one demonstration-IC episode per agent: modes as coloured bands
  over time (eclipse shaded, shield overrides marked), stacked over every quantity of the
  state summary with the task's Table 1 thresholds (operational and safety) drawn.

The report reads files only; it never imports agents or re-runs anything.
"""

from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from opsrl.figures import mode_timeline_figure
from opsrl.tasks.base import ConfigError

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


def table4_figure(results: dict[str, Any]) -> Figure:
    """Grouped bars (mean +/- 1 sigma) per agent and IC set; the paper's values as diamonds."""
    agents = list(results["agents"])
    cols = [f"{b}-{ic}" for b in results["backends"] for ic in ("demo", "random")]
    fig, ax = plt.subplots(figsize=(10, 4.2))
    width = 0.8 / len(cols)
    x = np.arange(len(agents))

    def offset(j: int) -> float:
        return (j - (len(cols) - 1) / 2) * width

    for j, c in enumerate(cols):
        means = [results["agents"][a]["evaluations"].get(c, {}).get("mean", np.nan) for a in agents]
        stds = [results["agents"][a]["evaluations"].get(c, {}).get("std", 0.0) for a in agents]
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
    paper = results.get("paper_table4", {})
    first = True
    for i, a in enumerate(agents):
        for k, v in enumerate(paper.get(a, ())):  # beside the first backend's demo / random
            ax.plot(i + offset(k), v, "kD", ms=6, label="paper Table 4" if first else None)
            first = False
    ax.legend(fontsize=8, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.18))
    ax.set_xticks(x, agents, rotation=15)
    ax.set_ylabel("episode reward (max 1, failure -1)")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_title(f"Table 4 reproduction: {results['task']} ({results['preset']} preset)")
    return fig


def fig9_figure(results: dict[str, Any]) -> Figure:
    """Best reward so far against environment interactions (paper Fig. 9, log x)."""
    f9 = results["fig9"]
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    ga = f9["ga"]
    ax.step(
        ga["interactions"],
        ga["best_so_far"],
        where="post",
        label="GA timeline (demo IC)",
        color="C3",
    )
    for name, colour in (("PPO", "C0"), ("shielded PPO", "C2")):
        c = f9.get(name)
        if c and c.get("reward"):
            ax.plot(
                c["interactions"],
                np.maximum.accumulate(c["reward"]),
                color=colour,
                label=f"{name} ({c['column']}, random ICs)",
            )
    r = f9.get("ratio", {})
    if r.get("ga_best") is not None:
        ax.axhline(r["ga_best"], color="C3", ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("environment interactions (decisions simulated)")
    ax.set_ylabel("best episode reward so far")
    if r.get("ratio") is not None:
        what = "reach GA best" if r.get("reached") else f"reach {r['level']:.3f}"
        ax.set_title(f"Fig. 9: PPO/GA interactions to {what} = {r['ratio']:.3g}")
    else:
        ax.set_title("Fig. 9: best reward so far")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=2)
    ax.grid(alpha=0.3, which="both")
    return fig


def training_figure(results: dict[str, Any]) -> Figure:
    """PPO training curves from metrics.csv (reward, failure rate when logged)."""
    f9 = results["fig9"]
    has_fail = any((f9.get(n) or {}).get("failure_rate") for n in ("PPO", "shielded PPO"))
    fig, axes = plt.subplots(
        2 if has_fail else 1, 1, figsize=(7.5, 5 if has_fail else 3.2), sharex=True, squeeze=False
    )
    for name, colour in (("PPO", "C0"), ("shielded PPO", "C2")):
        c = f9.get(name)
        if not c:
            continue
        axes[0, 0].plot(c["interactions"], c["reward"], color=colour, label=name)
        if has_fail and c.get("failure_rate"):
            axes[1, 0].plot(c["failure_interactions"], c["failure_rate"], color=colour, label=name)
    col = next((f9[n]["column"] for n in ("PPO", "shielded PPO") if f9.get(n)), "reward")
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


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def table4_html(results: dict[str, Any]) -> str:
    """Table 4 beside the paper's numbers (cells carry their values for tests)."""
    backends = results["backends"]
    head = ["algorithm"]
    for b in backends:
        head += [f"{b}<br>demonstration", f"{b}<br>random ICs"]
    head += [
        "failures<br>demo / random",
        "shield interventions<br>demo / random",
        "env interactions",
        "paper<br>demonstration",
        "paper<br>random",
    ]
    rows = ["<tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>"]
    paper = results.get("paper_table4", {})
    for name, row in results["agents"].items():
        evs = row["evaluations"]
        cells = [f"<td>{html.escape(name)}</td>"]
        for b in backends:
            for ic in ("demo", "random"):
                ev = evs.get(f"{b}-{ic}")
                if ev:
                    cells.append(
                        f'<td class="num" data-key="{b}-{ic}" data-mean="{ev["mean"]!r}">'
                        f"{ev['mean']:.4f} &plusmn; {ev['std']:.4f}"
                        f"<small> ({ev['episodes']})</small></td>"
                    )
                else:
                    cells.append("<td>n/a</td>")
        d, r = evs.get(f"{backends[0]}-demo", {}), evs.get(f"{backends[0]}-random", {})
        cells.append(f"<td>{_pct(d.get('failure_rate'))} / {_pct(r.get('failure_rate'))}</td>")
        cells.append(
            f"<td>{_pct(d.get('intervention_rate'))} / {_pct(r.get('intervention_rate'))}</td>"
        )
        cells.append(f"<td class='num'>{row['interactions']:,}</td>")
        p = paper.get(name)
        cells += [
            f"<td class='paper'>{p[0]:.4g}</td><td class='paper'>{p[1]:.4g}</td>"
            if p
            else "<td>-</td><td>-</td>"
        ]
        rows.append(f'<tr data-agent="{html.escape(name)}">' + "".join(cells) + "</tr>")
    return '<table id="table4">' + "\n".join(rows) + "</table>"


_STYLE = """
body{font-family:sans-serif;max-width:1100px;margin:1em auto;color:#222}
table{border-collapse:collapse;font-size:13px}td,th{border:1px solid #bbb;padding:3px 6px}
th{background:#eee}td.num{text-align:right}td.paper{color:#555;text-align:right}
img{max-width:100%;border:1px solid #ddd;margin:4px 0}small{color:#777}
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


def write_report(directory: Path) -> Path:
    """Write ``report.html`` and the PNG figures into ``directory``; returns the HTML path."""
    d = Path(directory)
    results = _load(d / "results.json")
    if not isinstance(results, dict) or "agents" not in results or "fig9" not in results:
        raise ConfigError("report", str(d / "results.json"), "not an opsrl compare result")
    figs: list[tuple[str, str, str]] = []
    figs.append(("table4", "Table 4 reproduction", _png(table4_figure(results), d / "table4.png")))
    figs.append(("fig9", "Fig. 9: sample efficiency", _png(fig9_figure(results), d / "fig9.png")))
    figs.append(
        ("training", "PPO training curves", _png(training_figure(results), d / "training.png"))
    )
    traces = []
    for path in sorted((d / "parts").glob("trace-*.json")):
        tr = _load(path)
        traces.append((path.stem, tr))
    order = {slugify(a): i for i, a in enumerate(results["agents"])}
    traces.sort(key=lambda x: order.get(x[0].removeprefix("trace-"), len(order)))
    for stem, tr in traces:
        figs.append(
            (
                stem,
                f"{tr['agent']}: demonstration-IC episode",
                _png(trace_figure(tr), d / f"{stem}.png"),
            )
        )
    ratio = results["fig9"].get("ratio", {})
    if ratio.get("ratio") is not None:
        how = (
            "to reach the GA's best reward"
            if ratio.get("reached")
            else f"to reach {ratio['level']:.4f}, the lower of the two best rewards "
            "(PPO never reached the GA's best)"
        )
        ratio_txt = (
            f"PPO needed {ratio['ratio']:.3g} times the GA's environment interactions "
            f"{how} (paper: 10-100x fewer, i.e. 0.01-0.1)."
        )
    else:
        ratio_txt = "Fig. 9 ratio: not available (no PPO learning curve logged)."
    walls = ", ".join(f"{k} {v:.0f} s" for k, v in results.get("wall_s", {}).items())
    body = [
        f"<h1>opsrl compare: {html.escape(results['task'])} "
        f"({html.escape(str(results['preset']))} preset)</h1>",
        "<p>Mean episode reward &plusmn; 1 sigma (episodes in brackets); demonstration IC "
        "with different noise seeds and random ICs, seeds from "
        f"{results.get('eval_seed', '')}. Paper values: Table 4.</p>",
        table4_html(results),
        f"<p id='fig9-ratio'>{html.escape(ratio_txt)}</p>",
        f"<p><small>wall time: {html.escape(walls)}</small></p>",
    ]
    for fid, title, b64 in figs:
        body.append(f"<h2>{html.escape(title)}</h2>")
        body.append(
            f'<img id="{fid}" alt="{html.escape(title)}" src="data:image/png;base64,{b64}">'
        )
    body.append('<pre id="render-check" data-all-ok="pending"></pre>')
    page = (
        "<!DOCTYPE html><html><head><meta charset='utf-8'>"
        f"<title>opsrl compare {html.escape(results['task'])}</title>"
        f"<style>{_STYLE}</style></head><body>" + "\n".join(body) + _CHECK + "</body></html>"
    )
    out = d / "report.html"
    tmp = d / "report.html.tmp"
    tmp.write_text(page)
    tmp.replace(out)
    return out


def slugify(name: str) -> str:
    """The part-file name of an agent (as ``opsrl.studies.compare.slug``)."""
    import re

    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")

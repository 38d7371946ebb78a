"""Figures shared by the report, the studies and the procedures.

The mode timeline (paper Fig. 5's output), and Table 4's statistics figures (performance
profiles, probabilities of improvement) that ``opsrl.studies.stats`` and the report draw.

It sits below both (imports only numpy and matplotlib), so ``opsrl report`` and ``opsrl plan``
draw one and the same figure.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

MODE_COLOURS = ("#4C72B0", "#DD8452", "#55A868", "#C44E52", "#8172B3", "#937860")
"""One colour per mode index (cycled)."""


def mode_timeline_figure(trace: dict[str, Any], title: str) -> Figure:
    """A mode timeline stacked over the predicted quantities, limits drawn, overrides marked.

    Args:
        trace: ``modes`` (n,), ``mode_names``, ``shield_intervened`` (n,), ``summary``
            (key -> n + 1 values: the start, then each interval's end; ``eclipse`` is shaded
            under the modes), ``limits`` (per abstraction variable: ``key``, ``thresholds``,
            ``labels``, ``failure``: Table 1's operational limits dashed, safety limits
            solid) and ``decision_dt_s`` [s] (the time axis is in hours when finite).
        title: the figure title.

    Returns:
        The matplotlib figure (used by the report's traces and ``opsrl plan``'s
        ``timeline.png``).
    """
    modes = np.asarray(trace["modes"])
    n = len(modes)
    dt = trace.get("decision_dt_s")
    scale, unit = (dt / 3600.0, "h") if dt and math.isfinite(dt) else (1.0, "decision")
    edges = np.arange(n + 1) * scale
    keys = [k for k in trace["summary"] if k != "eclipse"]
    fig, axes = plt.subplots(
        len(keys) + 1,
        1,
        figsize=(10, 1.5 + 1.6 * len(keys)),
        sharex=True,
        gridspec_kw={"height_ratios": [0.7] + [1.0] * len(keys)},
    )
    ax = axes[0]
    for m, name in enumerate(trace["mode_names"]):
        sel = np.flatnonzero(modes == m)
        ax.broken_barh(
            [(edges[i], scale) for i in sel],
            (0.35, 0.6),
            color=MODE_COLOURS[m % len(MODE_COLOURS)],
            label=name,
        )
    ecl = trace["summary"].get("eclipse")
    if ecl is not None:
        e = np.asarray(ecl[1:]) > 0.5
        ax.broken_barh(
            [(edges[i], scale) for i in np.flatnonzero(e)], (0.0, 0.3), color="0.4", label="eclipse"
        )
    iv = np.flatnonzero(np.asarray(trace["shield_intervened"], dtype=bool))
    if len(iv):
        ax.plot(
            edges[iv] + scale / 2,
            np.full(len(iv), 1.08),
            "v",
            color="red",
            ms=4,
            label=f"shield override ({len(iv)})",
            clip_on=False,
        )
    ax.set_yticks([])
    ax.set_ylim(0, 1.15)
    ax.legend(fontsize=7, ncol=6, loc="lower left", bbox_to_anchor=(0, 1.02), frameon=False)
    fig.suptitle(title)
    limits = {lim["key"]: lim for lim in trace["limits"]}
    t = np.arange(n + 1) * scale
    for ax, k in zip(axes[1:], keys, strict=True):
        y = np.asarray(trace["summary"][k])
        ax.plot(t[: len(y)], y, color="k", lw=1)
        lim = limits.get(k)
        if lim:
            failure = set(lim.get("failure", []))
            for j, th in enumerate(lim["thresholds"]):
                lo, hi = lim["labels"][j], lim["labels"][j + 1]
                safety = lo in failure or hi in failure
                ax.axhline(th, color="C3" if safety else "C1", ls="-" if safety else "--", lw=1)
                kind = "safety" if safety else "operational"
                ax.text(
                    t[-1],
                    th,
                    f"{kind} limit {th:g} ({lo} | {hi})",
                    fontsize=7,
                    color="C3" if safety else "C1",
                    va="bottom",
                    ha="right",
                )
        for i in iv:
            ax.axvline(edges[i] + scale / 2, color="red", alpha=0.15, lw=1)
        ax.set_ylabel(k, fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel(f"time ({unit})")
    return fig


def performance_profile_figure(
    profiles: Mapping[
        str, tuple[Sequence[float], Sequence[float], Sequence[float], Sequence[float]]
    ],
    title: str,
) -> Figure:
    """Performance profiles with bands: agent -> ``(taus, fraction, lo, hi)``.

    The fraction of (seed, IC) runs whose episode reward exceeds tau (Agarwal et al. 2021),
    with its pointwise 95 % bootstrap band (:func:`opsrl.studies.stats.performance_profile`).
    """
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for i, (name, (taus, frac, lo, hi)) in enumerate(profiles.items()):
        colour = MODE_COLOURS[i % len(MODE_COLOURS)]
        ax.plot(taus, frac, color=colour, lw=1.5, label=name)
        ax.fill_between(taus, lo, hi, color=colour, alpha=0.2, lw=0)
    ax.set_xlabel(r"episode reward $\tau$")
    ax.set_ylabel(r"fraction of runs with reward $> \tau$")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, frameon=False)
    ax.set_title(title)
    fig.tight_layout()
    return fig


def improvement_intervals_figure(
    items: Sequence[tuple[str, float, float, float]], title: str
) -> Figure:
    """Probabilities of improvement: per ``(label, value, lo, hi)`` a point and its interval."""
    fig, ax = plt.subplots(figsize=(6.4, 0.9 + 0.5 * max(1, len(items))))
    for row, (_, value, lo, hi) in enumerate(items):
        ax.plot([lo, hi], [row, row], color=MODE_COLOURS[0], lw=4, alpha=0.5)
        ax.plot([value], [row], "o", color=MODE_COLOURS[0])
    ax.set_yticks(range(len(items)), [label for label, *_ in items], fontsize=8)
    ax.axvline(0.5, color="0.4", ls="--", lw=1)
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.6, len(items) - 0.4)
    ax.invert_yaxis()
    ax.set_xlabel("probability of improvement")
    ax.grid(alpha=0.3, axis="x")
    ax.set_title(title)
    fig.tight_layout()
    return fig

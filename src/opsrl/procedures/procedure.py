"""The ``opsrl-procedure/1`` document: build, validate, load, and write a procedure directory.

A procedure holds, per decision interval, its UTC start and end, the mode (by name: what a
flight team reads and edits), the agent's proposal and whether the shield overrode it, and
the predicted state summary with its margins to every limit of :mod:`.limits`. It carries
its start state (an ``opsrl-start/1`` document), the task parameters and the backend, so
:mod:`.verify` can replay it from the same state. The format is published as a JSON Schema
(``opsrl/procedures/procedure.schema.json``); files are size-bounded before reading.

A procedure directory (``opsrl plan --out``) follows the run-directory rules
(:mod:`opsrl.agents.rundir`): the ``status.json`` marker, ``--force`` replaces only a
directory opsrl made, a lock against a second writer.
"""

from __future__ import annotations

import csv
import io
import json
import math
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np

from opsrl.procedures.jsonio import read_json, validate
from opsrl.procedures.limits import Limit
from opsrl.tasks.base import ConfigError, Task, get_task

SCHEMA = "opsrl-procedure/1"
SCHEMA_RESOURCE = "opsrl.procedures:procedure.schema.json"
MAX_PROCEDURE_BYTES = 64 * 1024 * 1024
"""Largest procedure.json read (64 MiB); refused from its size, unread."""
PROCEDURE_JSON, PROCEDURE_CSV, TIMELINE_PNG, SUMMARY_TXT = (
    "procedure.json",
    "procedure.csv",
    "timeline.png",
    "summary.txt",
)


def utc(epoch_utc: str, seconds: float) -> str:
    """ISO 8601 UTC time ``seconds`` after ``epoch_utc`` (millisecond resolution, ``Z``)."""
    t = datetime.fromisoformat(epoch_utc.removesuffix("Z")) + timedelta(seconds=seconds)
    return t.isoformat(timespec="milliseconds") + "Z"


def margins_of(limits: list[Limit], values: dict[str, float]) -> dict[str, float]:
    """Margin to each limit whose key is in ``values`` (limit name -> key's unit)."""
    return {lim.name: float(lim.margin(values[lim.key])) for lim in limits if lim.key in values}


def build(
    task: Task,
    trace: Any,
    start: Any,
    limits: list[Limit],
    *,
    backend: str,
    obs_model: str,
    task_params: dict[str, Any],
    policy: dict[str, Any],
) -> dict[str, Any]:
    """The procedure document of a propagated :class:`~opsrl.procedures.plan.Trace`.

    Args:
        task: the task.
        trace: the propagation (closed loop).
        start: its :class:`~opsrl.procedures.start.Start`.
        limits: the task's limits.
        backend: the backend that predicted it.
        obs_model: the policy's observation model.
        task_params: parameter overrides (JSON-able).
        policy: the policy's description.
    """
    if not hasattr(start.params, "decision_dt_s"):
        raise ConfigError("task", task.name, "its Params declare no decision_dt_s (seconds per "
                          "decision: a procedure's intervals are timed with it)")  # fmt: skip
    dt = float(start.params.decision_dt_s)
    names = task.mode_names
    keys = list(trace.summary)
    decisions = []
    for i, m in enumerate(trace.modes):
        pred = {k: trace.summary[k][i + 1] for k in keys}
        decisions.append(
            {
                "index": i,
                "utc_start": utc(start.epoch_utc, i * dt),
                "utc_end": utc(start.epoch_utc, (i + 1) * dt),
                "mode": names[m],
                "proposed": names[trace.proposed[i]],
                "shield_override": bool(trace.intervened[i]),
                "reward": trace.reward[i],
                "predicted": pred,
                "margins": margins_of(limits, pred),
            }
        )
    doc = {
        "schema": SCHEMA,
        "task": task.name,
        "backend": backend,
        "obs_model": obs_model,
        "task_params": _jsonable(task_params),
        "policy": policy,
        "start": start.doc,
        "epoch_utc": start.epoch_utc,
        "decision_dt_s": dt,
        "mode_names": list(names),
        "limits": [lim.to_dict() for lim in limits],
        "initial": {k: trace.summary[k][0] for k in keys},
        "decisions": decisions,
        "failure": trace.failure,
    }
    doc["summary"] = summarize(task, doc)
    return doc


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def limits_of(doc: dict[str, Any]) -> list[Limit]:
    """The limits a procedure document lists."""
    return [
        Limit(d.get("variable", d["key"]), d["key"], d["kind"], d["side"], float(d["value"]))
        for d in doc["limits"]
    ]


def summarize(task: Task, doc: dict[str, Any]) -> dict[str, Any]:
    """Time in the mission mode, minimum margin per limit, shield overrides, failure."""
    dec = doc["decisions"]
    mission = task.mode_names[task.safety_model().reward_mode] if task.safety_model_factory else ""
    n_mission = sum(d["mode"] == mission for d in dec)
    min_margin: dict[str, Any] = {}
    for lim in doc["limits"]:
        vals = [d["margins"][lim["name"]] for d in dec if lim["name"] in d.get("margins", {})]
        if vals:
            i = int(np.argmin(vals))
            min_margin[lim["name"]] = {"margin": float(vals[i]), "decision": i}
    return {
        "decisions": len(dec),
        "duration_h": len(dec) * doc["decision_dt_s"] / 3600.0,
        "mission_mode": mission,
        "time_in_mission_h": n_mission * doc["decision_dt_s"] / 3600.0,
        "fraction_in_mission": n_mission / max(len(dec), 1),
        "shield_overrides": sum(bool(d.get("shield_override")) for d in dec),
        "min_margins": min_margin,
        "failure": doc.get("failure", ""),
    }


def summary_text(doc: dict[str, Any]) -> str:
    """The short human summary printed by ``opsrl plan`` and saved as ``summary.txt``."""
    s = doc["summary"]
    lines = [
        f"procedure: {doc['task']} ({doc['backend']}), {s['decisions']} decisions "
        f"({s['duration_h']:.2f} h) from {doc['epoch_utc']} UTC, policy "
        f"{doc.get('policy', {}).get('name', '?')}",
        f"time in {s['mission_mode']}: {s['time_in_mission_h']:.2f} h "
        f"({100 * s['fraction_in_mission']:.1f} %)",
        f"shield overrides: {s['shield_overrides']}",
        "minimum margins:",
    ]
    by_name = {lim["name"]: lim for lim in doc["limits"]}
    for name, m in s["min_margins"].items():
        lim = by_name[name]
        lines.append(
            f"  {lim['kind']:<11} {lim['key']} {'<=' if lim['side'] == 'upper' else '>'} "
            f"{lim['value']:g}: margin {m['margin']:.4g} (decision {m['decision']})"
        )
    lines.append(f"failure: {s['failure'] or 'none'}")
    return "\n".join(lines)


def to_csv(doc: dict[str, Any]) -> str:
    """One row per decision: times, mode, proposal, override, reward, predictions, margins."""
    dec = doc["decisions"]
    keys = list(doc["initial"])
    names = [lim["name"] for lim in doc["limits"]]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        ["index", "utc_start", "utc_end", "mode", "proposed", "shield_override", "reward"]
        + keys
        + [f"margin:{n}" for n in names]
    )
    for d in dec:
        pred, marg = d.get("predicted", {}), d.get("margins", {})
        w.writerow(
            [d["index"], d.get("utc_start", ""), d.get("utc_end", ""), d["mode"]]
            + [d.get("proposed", ""), int(bool(d.get("shield_override"))), d.get("reward", "")]
            + [repr(pred[k]) if k in pred else "" for k in keys]
            + [repr(marg[n]) if n in marg else "" for n in names]
        )
    return buf.getvalue()


def check(doc: Any, where: str) -> tuple[dict[str, Any], Task, list[int]]:
    """Validate a parsed procedure (schema, then task, modes, indices, limits).

    Returns:
        ``(doc, task, modes)``: the mode index of every decision.

    Raises:
        ConfigError: naming the file, the JSON path and the value.
    """
    validate(doc, SCHEMA_RESOURCE, where)
    try:
        task = get_task(doc["task"])
    except ConfigError as e:
        raise ConfigError(f"{where}: task", doc["task"], e.why) from e
    if list(doc["mode_names"]) != list(task.mode_names):
        raise ConfigError(
            f"{where}: mode_names", doc["mode_names"], f"task {task.name!r} has {task.mode_names}"
        )
    if doc["start"].get("task") != task.name:
        raise ConfigError(f"{where}: start.task", doc["start"].get("task"), "differs from task")
    if task.start_states is not None:
        validate(doc["start"], task.start_states.schema, where, "start")
    modes = []
    for i, d in enumerate(doc["decisions"]):
        if d["index"] != i:
            raise ConfigError(f"{where}: decisions[{i}].index", d["index"], f"must be {i}")
        if d["mode"] not in task.mode_names:
            raise ConfigError(
                f"{where}: decisions[{i}].mode", d["mode"], f"modes are {list(task.mode_names)}"
            )
        modes.append(task.mode_names.index(d["mode"]))
    for i, lim in enumerate(doc["limits"]):
        if not math.isfinite(lim["value"]):
            raise ConfigError(f"{where}: limits[{i}].value", lim["value"], "must be finite")
    return doc, task, modes


def load(path: Path) -> tuple[dict[str, Any], Task, list[int]]:
    """Read and validate a ``procedure.json`` (size-bounded; see :func:`check`)."""
    doc = read_json(Path(path), "procedure", MAX_PROCEDURE_BYTES)
    return check(doc, str(path))


def write_dir(out: Path, doc: dict[str, Any], *, force: bool, figure: Any = None) -> Path:
    """Write ``procedure.json``, ``procedure.csv``, ``summary.txt`` (and ``timeline.png``).

    ``out`` is claimed like a run directory (marker, lock; ``force`` replaces only a directory
    opsrl made). ``figure`` is a matplotlib Figure saved as ``timeline.png`` if given.
    """
    from opsrl.agents import rundir

    out = Path(out)
    rundir.check_out(out, force=force)
    with rundir.claim(out, force=force):
        rundir.atomic_write(out / PROCEDURE_JSON, json.dumps(doc, indent=1))
        rundir.atomic_write(out / PROCEDURE_CSV, to_csv(doc))
        rundir.atomic_write(out / SUMMARY_TXT, summary_text(doc) + "\n")
        if figure is not None:
            import matplotlib.pyplot as plt

            figure.savefig(out / TIMELINE_PNG, dpi=110, bbox_inches="tight")
            plt.close(figure)
        rundir.write_status(out, "procedure", 0, schema_procedure=SCHEMA)
    return out


def timeline_figure(doc: dict[str, Any], replayed: dict[str, list[float]] | None = None) -> Any:
    """``timeline.png``: the report's mode timeline over the predicted quantities.

    :func:`opsrl.figures.mode_timeline_figure`, with the task's Table 1 limits and the shield
    overrides.

    ``replayed`` (key -> values, start included) is drawn over the prediction when given.
    """
    from opsrl.figures import mode_timeline_figure

    task = get_task(doc["task"])
    names = list(doc["mode_names"])
    dec = doc["decisions"]
    summary = {
        k: [v] + [d.get("predicted", {}).get(k, math.nan) for d in dec]
        for k, v in doc["initial"].items()
    }
    ab = task.safety_model().abstraction
    trace = {
        "mode_names": names,
        "modes": [names.index(d["mode"]) for d in dec],
        "shield_intervened": [bool(d.get("shield_override")) for d in dec],
        "summary": summary,
        "limits": [
            {
                "key": v.key,
                "thresholds": list(v.thresholds),
                "labels": list(v.labels),
                "failure": sorted(v.failure),
            }
            for v in ab.variables
        ],
        "decision_dt_s": doc["decision_dt_s"],
    }
    s = doc.get("summary") or summarize(task, doc)
    title = (
        f"procedure: {doc.get('policy', {}).get('name', '?')} on {doc['task']} "
        f"({doc['backend']}) from {doc['epoch_utc']} UTC; {s['shield_overrides']} overrides"
    )
    fig = mode_timeline_figure(trace, title)
    if replayed:
        keys = [k for k in summary if k != "eclipse"]
        t = np.arange(len(dec) + 1) * doc["decision_dt_s"] / 3600.0
        for ax, k in zip(fig.axes[1:], keys, strict=False):
            if k in replayed:
                ax.plot(t[: len(replayed[k])], replayed[k], color="C0", lw=1, ls=":")
    return fig

"""Start states of a procedure: an IC preset (``demo``, ``random``) or a user's state file.

A state file is an ``opsrl-start/1`` document in the task's published schema
(``Task.start_states.schema``, e.g. ``opsrl/tasks/leo/start_state.schema.json``): validated
with ``jsonschema`` (errors name the field), then turned into parameters and one initial
condition by the task's ``load``. A procedure stores its start as the same document, so a
replay starts from exactly the state the plan started from.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from opsrl.procedures.jsonio import read_json, validate
from opsrl.tasks.base import ConfigError, Params, StartStates, Task, load_object

PRESETS = ("demo", "random")
MAX_START_BYTES = 1024 * 1024
"""Largest start-state file read (1 MiB)."""
J2000_UTC = "2000-01-01T12:00:00"
"""Epoch labelling the intervals of tasks whose parameters carry none (stationkeeping)."""


@dataclass(frozen=True)
class Start:
    """A resolved start: parameters, one initial condition and its start-state document.

    Attributes:
        params: the task parameters (with what the start implies, e.g. the epoch).
        ic: the initial condition of the one spacecraft.
        doc: the ``opsrl-start/1`` document of ``ic`` (what a procedure stores).
        epoch_utc: UTC time of the start (ISO 8601).
    """

    params: Params
    ic: Any
    doc: dict[str, Any]
    epoch_utc: str


def _formats(task: Task) -> StartStates:
    if task.start_states is None:
        raise ConfigError("start", task.name, "this task declares no start-state format")
    return task.start_states


def from_doc(task: Task, doc: Any, params: Params, where: str = "start", prefix: str = "") -> Start:
    """Validate a start-state document against the task's schema and resolve it.

    Args:
        task: the task.
        doc: the parsed document.
        params: the parameters it modifies (task parameters of the policy's run).
        where: the file name for messages.
        prefix: the document's JSON path inside that file (``start`` in a procedure).

    Raises:
        ConfigError: a schema violation or a state the task refuses (naming the field).
    """
    fmt = _formats(task)
    validate(doc, fmt.schema, where, prefix)
    try:
        p, ic = load_object(fmt.load)(doc, params)
    except ConfigError as e:
        raise ConfigError(
            f"{where}: {prefix + '.' if prefix else ''}{e.field}", e.value, e.why
        ) from e
    epoch = str(getattr(p, "epoch_utc", None) or doc.get("epoch_utc") or J2000_UTC)
    return Start(p, ic, doc, epoch.removesuffix("Z"))


def resolve_start(task: Task, start: str, params: Params, seed: int = 0) -> Start:
    """A preset (``demo``: Table 4's IC; ``random``: ``params.sample`` seeded) or a file.

    The preset's initial condition is written as a document and read back, so the plan and
    every replay start from the same numbers.
    """
    fmt = _formats(task)
    if start in PRESETS:
        p = params.replace(ic=start)
        ic = p.sample(np.random.default_rng(seed))
        doc = load_object(fmt.dump)(ic, p)
        if getattr(p, "epoch_utc", None) is None and "epoch_utc" not in doc:
            doc["epoch_utc"] = J2000_UTC
        return from_doc(task, doc, p, where=f"start preset {start!r}")
    path = Path(start)
    if not path.exists():
        raise ConfigError("start", start, f"neither a preset {list(PRESETS)} nor an existing file")
    return from_doc(task, read_json(path, "start", MAX_START_BYTES), params, where=str(path))

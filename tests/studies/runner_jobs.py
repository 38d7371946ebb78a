"""Job functions for the runner tests (importable by worker processes and Ray workers)."""

from __future__ import annotations

import os
import signal
from pathlib import Path
from typing import Any


def square(cfg: dict[str, Any]) -> dict[str, Any]:
    """x^2; with ``kill_marker``, the first call kills its own worker process (SIGKILL)."""
    marker = cfg.get("kill_marker")
    if marker is not None and not Path(marker).exists():
        Path(marker).write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)
    if cfg.get("fail"):
        raise ValueError(f"job {cfg['x']} fails on purpose")
    log = cfg.get("log")
    if log is not None:
        with open(log, "a") as f:
            f.write(f"{cfg['x']}\n")
    return {"x": cfg["x"], "y": cfg["x"] ** 2, "pid": os.getpid()}


def sleepy(cfg: dict[str, Any]) -> dict[str, Any]:
    """Writes ``<dir>/<x>.started`` (its pid), then sleeps ``s`` seconds."""
    import time

    Path(cfg["dir"], f"{cfg['x']}.started").write_text(str(os.getpid()))
    time.sleep(cfg["s"])
    return {"x": cfg["x"]}


def sleepy_eval(cfg: dict[str, Any]) -> dict[str, Any]:
    """A stand-in for compare's evaluation job (``cfg``: spec, task, ic, episodes, backend).

    Appends ``<agent> <ic> <pid>`` to ``<spec dir>/started.log``, sleeps ``spec["s"]``
    seconds, returns an evaluation-shaped result (``mean``, ``returns``).
    """
    import time

    spec = cfg["spec"]
    with open(Path(spec["dir"], "started.log"), "a") as f:
        f.write(f"{spec['i']} {cfg['ic']} {os.getpid()}\n")
    time.sleep(spec["s"])
    return {"mean": float(spec["i"]), "returns": [float(spec["i"])] * cfg["episodes"]}


def on_node(cfg: dict[str, Any]) -> dict[str, Any]:
    """Appends ``<x> <pid> <parent pid>`` to ``<dir>/started.log`` (a Ray worker's parent is
    its node's raylet), sleeps ``s`` seconds, returns x^2."""
    import time

    with open(Path(cfg["dir"], "started.log"), "a") as f:
        f.write(f"{cfg['x']} {os.getpid()} {os.getppid()}\n")
    time.sleep(cfg["s"])
    return {"x": cfg["x"], "y": cfg["x"] ** 2}

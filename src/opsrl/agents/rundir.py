"""The run directory: what opsrl writes into it, who may write it, and how a checkpoint is data.

Layout (``opsrl train --out DIR``)::

    status.json              marker {"schema": "opsrl-run/1", "status": ..., "num_timesteps": ...}
    config.yaml              the resolved TrainConfig (a new --timesteps of a resume is recorded)
    checkpoint.safetensors   policy and optimizer tensors; the counters opsrl needs to resume
                             (JSON) sit in the same file's header, so one atomic rename saves both
    metrics.csv              one row per PPO iteration (stable-baselines3's CSV logger)
    tb/                      TensorBoard event files
    results.json             summary of the last training session
    members.json             jax trainer (``--trainer jax``): the members' configs, for a resume;
                             its checkpoint holds every member's state (opsrl.agents.jax_checkpoint)
    model.zip                only with ``--export-sb3``: a stable-baselines3 zip for SB3 users;
                             it contains pickles (trusted input only) and opsrl never reads it
    .opsrl.lock              the lock of the process writing the directory

Promises (each tested in tests/agents/test_rundir.py and tests/test_cli_rundir.py):

- Only a directory carrying the marker is ever replaced (and only with ``force``); a replace
  deletes only the entries listed in :data:`OPSRL_ENTRIES` and refuses a directory holding
  anything else.
- Loading never unpickles: tensors come from safetensors, everything else from JSON/YAML, and
  the policy is rebuilt from the resolved config.
- One process at a time writes a run directory (:class:`RunLock`).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import torch

from opsrl.tasks.base import ConfigError

SCHEMA = "opsrl-run/1"
CHECKPOINT_SCHEMA = "opsrl-checkpoint/1"
STATUS = "status.json"
CONFIG = "config.yaml"
CHECKPOINT = "checkpoint.safetensors"
METRICS = "metrics.csv"
RESULTS = "results.json"
TENSORBOARD = "tb"
SB3_EXPORT = "model.zip"
LOCK = ".opsrl.lock"
OPSRL_ENTRIES = frozenset(
    {STATUS, CONFIG, CHECKPOINT, METRICS, RESULTS, TENSORBOARD, SB3_EXPORT, LOCK}
    | {"demo_results.json"}
    | {"procedure.json", "procedure.csv", "timeline.png", "summary.txt"}  # opsrl plan
    | {"policy.safetensors", "members.json"}  # the jax trainer (opsrl.agents.jax_ppo)
)
"""Entries opsrl writes into a run directory: the only ones ``--force`` deletes."""


def _is_opsrl_entry(name: str) -> bool:
    return (
        name in OPSRL_ENTRIES
        or (name.startswith(".") and name.endswith(".tmp"))
        or (name.startswith("seed_") and name[5:].isdigit())  # jax trainer: one per seed
        or (name.startswith("member_") and name[7:].isdigit())  # jax trainer: grid members
    )


def atomic_write(path: Path, data: str | bytes) -> None:
    """Write ``path`` through a temporary file in the same directory and one rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    if isinstance(data, bytes):
        tmp.write_bytes(data)
    else:
        tmp.write_text(data)
    tmp.replace(path)


def read_status(run_dir: Path) -> dict[str, Any] | None:
    """The marker of an opsrl run directory, or None if ``run_dir`` carries none."""
    try:
        data = json.loads((Path(run_dir) / STATUS).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        return None
    return data


def is_run_dir(path: Path) -> bool:
    """True iff ``path`` is a directory whose ``status.json`` opsrl wrote."""
    return read_status(path) is not None


def write_status(run_dir: Path, status: str, num_timesteps: int, **extra: Any) -> None:
    """Write the marker (atomically): schema, status, checkpointed timesteps, writer's pid."""
    data = {
        "schema": SCHEMA,
        "status": status,
        "num_timesteps": int(num_timesteps),
        "pid": os.getpid(),
        **extra,
    }
    atomic_write(Path(run_dir) / STATUS, json.dumps(data, indent=2))


def _foreign(run_dir: Path) -> list[str]:
    return sorted(p.name for p in run_dir.iterdir() if not _is_opsrl_entry(p.name))


def _writable_ancestor(path: Path) -> None:
    """ConfigError unless the nearest existing ancestor of ``path`` is a writable directory."""
    anc = path.absolute()
    while not anc.exists():
        if anc.parent == anc:
            break
        anc = anc.parent
    if not anc.is_dir():
        raise ConfigError("out", str(path), f"{anc} is not a directory")
    try:
        with tempfile.TemporaryFile(dir=anc):
            pass
    except OSError as e:
        raise ConfigError("out", str(path), f"cannot write in {anc}: {e.strerror or e}") from e


def check_out(out: Path, *, force: bool) -> None:
    """Refuse (ConfigError, nothing written) an ``--out`` that opsrl may not create or replace."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError("out", str(out), "exists and is not a directory")
    if out.is_dir():
        entries = [p.name for p in out.iterdir() if p.name != LOCK]
        if entries:
            if not is_run_dir(out):
                raise ConfigError(
                    "out",
                    str(out),
                    "exists and is not an opsrl run directory (no status.json with schema "
                    f"{SCHEMA!r}); opsrl never replaces a directory it did not create: "
                    "choose another --out",
                )
            if not force:
                raise ConfigError(
                    "out",
                    str(out),
                    "run directory exists; pass --force to replace it or --resume to continue it",
                )
            foreign = _foreign(out)
            if foreign:
                raise ConfigError(
                    "out",
                    str(out),
                    f"holds files opsrl did not write ({', '.join(foreign)}); --force deletes "
                    "only opsrl's own files: move them away or choose another --out",
                )
    _writable_ancestor(out)


class RunLock:
    """Exclusive lock of a run directory.

    ``filelock`` on ``.opsrl.lock``; the OS releases it when the holder dies, so a killed run
    can be resumed at once.
    """

    def __init__(self, run_dir: Path) -> None:
        from filelock import FileLock

        self.run_dir = Path(run_dir)
        self._lock = FileLock(str(self.run_dir / LOCK), timeout=0)

    def acquire(self) -> RunLock:
        """Take the lock, not waiting: ConfigError (field ``out``) if another process holds it."""
        from filelock import Timeout

        try:
            self._lock.acquire()
        except Timeout as e:
            st = read_status(self.run_dir) or {}
            who = f" (pid {st['pid']})" if "pid" in st else ""
            raise ConfigError(
                "out",
                str(self.run_dir),
                f"another opsrl process{who} is writing this run directory; wait for it to "
                "finish or stop it (its Ctrl-C saves a checkpoint)",
            ) from e
        except OSError as e:
            raise ConfigError("out", str(self.run_dir), f"cannot lock: {e.strerror or e}") from e
        return self

    def release(self) -> None:
        """Release the lock (the lock file stays)."""
        self._lock.release()

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def claim(out: Path, *, force: bool) -> RunLock:
    """Create (or, with ``force``, empty) run directory ``out`` and hold its lock.

    Re-checks under the lock what :func:`check_out` checked, so a concurrent writer's directory
    is never emptied. Deletes only opsrl's own entries and writes the marker.
    """
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError("out", str(out), f"cannot create the run directory: {e.strerror}") from e
    lock = RunLock(out).acquire()
    try:
        check_out(out, force=force)
        for p in out.iterdir():
            if p.name == LOCK:
                continue
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
        write_status(out, "created", 0)
    except BaseException:
        lock.release()
        raise
    return lock


def open_for_resume(run_dir: Path) -> RunLock:
    """Hold the lock of an existing opsrl run directory (ConfigError if it is not one)."""
    run_dir = Path(run_dir)
    if not is_run_dir(run_dir):
        raise ConfigError(
            "resume",
            str(run_dir),
            f"not an opsrl run directory (no status.json with schema {SCHEMA!r})",
        )
    if not (run_dir / CONFIG).exists():
        raise ConfigError("resume", str(run_dir), "holds no config.yaml")
    return RunLock(run_dir).acquire()


def clear_progress(run_dir: Path) -> None:
    """Forget a run's training output (metrics, TensorBoard, results, exports).

    ``config.yaml`` and the marker stay: a resume without a checkpoint starts again from
    step 0.
    """
    for name in (METRICS, RESULTS, SB3_EXPORT, CHECKPOINT):
        with contextlib.suppress(FileNotFoundError):
            (run_dir / name).unlink()
    shutil.rmtree(run_dir / TENSORBOARD, ignore_errors=True)


# --- checkpoints: tensors in safetensors, the rest as JSON in the same file's header -------


def _digest(tensors: dict[str, torch.Tensor]) -> str:
    h = hashlib.sha256()
    for k in sorted(tensors):
        t = tensors[k].detach().cpu().contiguous()
        h.update(k.encode())
        h.update(str(t.dtype).encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.view(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def save_checkpoint(run_dir: Path, tensors: dict[str, torch.Tensor], state: dict[str, Any]) -> None:
    """Write ``checkpoint.safetensors`` atomically.

    It holds ``tensors`` and the JSON ``state``, with a SHA-256 of the tensors so that a
    corrupted file is detected on load.
    """
    from safetensors.torch import save

    tensors = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
    meta = {"schema": CHECKPOINT_SCHEMA, "sha256": _digest(tensors), "state": json.dumps(state)}
    atomic_write(Path(run_dir) / CHECKPOINT, save(tensors, metadata=meta))


def load_checkpoint(run_dir: Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]] | None:
    """Tensors and state of ``checkpoint.safetensors``; None if there is none.

    Reads only the safetensors format (a JSON header and raw little-endian arrays): nothing is
    unpickled or executed. A truncated, empty or altered file raises :class:`ConfigError`.
    """
    from safetensors import safe_open

    path = Path(run_dir) / CHECKPOINT
    if not path.exists():
        return None

    def bad(why: str) -> ConfigError:
        return ConfigError(
            "checkpoint", str(path), f"{why}; the run cannot be loaded (retrain it with --force)"
        )

    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as e:  # safetensors raises its own error types for every malformation
        raise bad(f"not a readable safetensors file ({e})") from e
    if meta.get("schema") != CHECKPOINT_SCHEMA:
        raise bad(f"schema is {meta.get('schema')!r}, expected {CHECKPOINT_SCHEMA!r}")
    if meta.get("sha256") != _digest(tensors):
        raise bad("tensor data does not match its SHA-256 (corrupted)")
    try:
        state = json.loads(meta["state"])
    except (KeyError, ValueError) as e:
        raise bad("state header is missing or not JSON") from e
    if not isinstance(state, dict) or not isinstance(state.get("num_timesteps"), int):
        raise bad("state header lacks num_timesteps")
    return tensors, state


def cut_metrics(run_dir: Path, num_timesteps: int) -> int:
    """Drop rows of ``metrics.csv`` logged after ``num_timesteps``.

    Those were written by a run that died after its last checkpoint.

    Returns:
        The number of rows kept.
    """
    path = Path(run_dir) / METRICS
    if not path.exists() or path.stat().st_size == 0:
        return 0
    lines = path.read_text().splitlines(keepends=True)
    header = next(csv.reader([lines[0]]))
    if "time/total_timesteps" not in header:
        atomic_write(path, lines[0])
        return 0
    col = header.index("time/total_timesteps")
    kept = [lines[0]]
    for line in lines[1:]:
        row = next(csv.reader([line]), [])
        try:
            steps = int(float(row[col]))
        except (IndexError, ValueError):
            continue  # a row cut short by a kill
        if steps <= num_timesteps and line.endswith("\n"):
            kept.append(line)
    atomic_write(path, "".join(kept))
    return len(kept) - 1


def check_writable(path: Path, field: str = "json") -> None:
    """Check before a long computation that ``path`` can be written (ConfigError otherwise)."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(field, str(path), "is a directory")
    parent = path.absolute().parent
    if not parent.is_dir():
        raise ConfigError(field, str(path), f"directory {parent} does not exist")
    try:
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as e:
        raise ConfigError(field, str(path), f"cannot write in {parent}: {e.strerror or e}") from e
    if path.exists() and not os.access(path, os.W_OK):
        raise ConfigError(field, str(path), "is not writable")

"""The run directory: what opsrl writes into it, who may write it, and how a checkpoint is data.

The one owner of a run directory for every trainer (:mod:`opsrl.agents.trainers`): marker,
lock, status, atomic writes, resume checks (:func:`config_diff`), members (seeds x grid
settings), the ``results.json`` document (:func:`results_document`, one JSON Schema for every
trainer, validated on write and on load; older layouts converted by :func:`read_results`) and
TensorBoard events written without torch (:func:`write_tensorboard`). Signals:
:mod:`opsrl.agents.interrupt`.

Layout (``opsrl train --out DIR``)::

    status.json              marker {"schema": "opsrl-run/1", "status": ..., "num_timesteps": ...}
    config.yaml              the resolved TrainConfig (a new --timesteps of a resume is recorded)
    checkpoint.safetensors   policy and optimizer tensors; the counters opsrl needs to resume
                             (JSON) sit in the same file's header, so one atomic rename saves both
    metrics.csv              one row per PPO iteration (stable-baselines3's CSV logger)
    tb/                      TensorBoard event files (both trainers; jax: per member)
    seed_<s>/, member_<k>/   members of a multi-seed / grid run, each a run directory of its own
    results.json             summary of the last training session: opsrl-results/2
                             (results.schema.json), one entry per member (seed, settings,
                             final training reward, failure rate, policy path)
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
import itertools
import json
import math
import os
import shutil
import signal
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from opsrl.tasks.base import ConfigError

if TYPE_CHECKING:
    import torch

    from opsrl.config import TrainConfig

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
    import torch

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


# --- resume checks (both trainers) ----------------------------------------------------------

RESUMABLE_CHANGES = frozenset({"timesteps", "checkpoint_every", "torch_threads"})
"""Config fields a resume may change; any other difference from the stored run is refused."""


def config_diff(cfg: TrainConfig, stored: dict[str, Any], what: str) -> list[str]:
    """``field=now (what: stored)`` for each field beyond :data:`RESUMABLE_CHANGES` that differs.

    What a resume refuses, for every trainer.
    """
    now = cfg.to_dict()
    return [
        f"{k}={now.get(k)!r} ({what}: {v!r})"
        for k, v in stored.items()
        if k not in RESUMABLE_CHANGES and now.get(k) != v
    ]


def check_config(cfg: TrainConfig, stored: dict[str, Any], what: str, where: str) -> None:
    """Refuse to resume with a config that differs from the stored one ``what`` (at ``where``).

    Raises a ConfigError naming the fields (beyond :data:`RESUMABLE_CHANGES`) that differ.
    """
    diff = config_diff(cfg, stored, what)
    if diff:
        raise ConfigError(
            "config",
            where,
            f"differs from the configuration of the {what}: {', '.join(diff)}; restore it, or "
            "start a new run",
        )


def read_config(run_dir: Path) -> TrainConfig:
    """The resolved ``config.yaml`` of a run (or member) directory (ConfigError if none)."""
    from opsrl.config import from_dict, load_yaml

    path = Path(run_dir) / CONFIG
    if not path.exists():
        raise ConfigError("run", str(run_dir), f"not a run directory (no {CONFIG})")
    return from_dict(load_yaml(path), source=str(path))


# --- members: seeds x grid settings -----------------------------------------------------------


def expand_members(
    cfg: TrainConfig,
    seeds: Sequence[int] | None,
    grid: Mapping[str, Sequence[float]] | None,
    fields: Sequence[str],
    shape_fields: Sequence[str] = (),
    **fixed: Any,
) -> list[TrainConfig]:
    """The members of ``cfg`` x ``grid`` x ``seeds``: settings outer, seeds inner.

    Settings are the cartesian product of the grid's values, in order. ``grid`` maps names in
    ``fields`` to values (ConfigError naming a field that is not one; ``shape_fields`` are
    named as changing array shapes). ``fixed`` is applied to every member.
    """
    seeds = list(seeds) if seeds else [cfg.seed]
    if len(set(seeds)) != len(seeds) or any(
        isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds
    ):
        raise ConfigError("seeds", seeds, "must be distinct non-negative integers")
    grid = dict(grid or {})
    for name, values in grid.items():
        if name not in fields:
            why = "changes array shapes" if name in shape_fields else "is not a hyperparameter"
            raise ConfigError(
                "grid",
                name,
                f"{why}: only {', '.join(fields)} can vary inside one program "
                "(train other settings as separate programs)",
            )
        if isinstance(values, str) or not isinstance(values, Sequence) or not values:
            raise ConfigError(f"grid.{name}", values, "must be a non-empty list of numbers")
    settings = [dict(zip(grid, combo, strict=True)) for combo in itertools.product(*grid.values())]
    return [cfg.replace(**st, seed=s, **fixed) for st in settings for s in seeds]


def member_dirs(configs: Sequence[TrainConfig], fields: Sequence[str]) -> list[str]:
    """Each member's directory inside the run directory (relative; ``""``: the run itself).

    One member: the run directory; several members with one setting of ``fields``:
    ``seed_<s>``; a grid: ``member_<k>`` in the order given.
    """
    if len(configs) == 1:
        return [""]
    if len({tuple(getattr(c, f) for f in fields) for c in configs}) == 1:
        return [f"seed_{c.seed}" for c in configs]
    return [f"member_{k}" for k in range(len(configs))]


def varying(configs: Sequence[TrainConfig], fields: Sequence[str]) -> list[str]:
    """The ``fields`` whose value differs between members (a grid's settings)."""
    return [f for f in fields if len({getattr(c, f) for c in configs}) > 1]


def member_of(path: Path) -> tuple[Path, str] | None:
    """``(run directory, member dir name)`` when ``path`` is a member of a multi-member run."""
    path = Path(path)
    name = path.name
    member = (name.startswith("seed_") and name[5:].isdigit()) or (
        name.startswith("member_") and name[7:].isdigit()
    )
    if member and is_run_dir(path.parent) and not is_run_dir(path):
        return path.parent, name
    return None


# --- results.json: one layout for every trainer (a JSON Schema) ----------------------------

RESULTS_SCHEMA = "opsrl-results/2"
RESULTS_SCHEMA_FILE = Path(__file__).with_name("results.schema.json")


def results_schema() -> dict[str, Any]:
    """The JSON Schema of ``results.json`` (``src/opsrl/agents/results.schema.json``)."""
    return dict(json.loads(RESULTS_SCHEMA_FILE.read_text()))


def member_result(
    seed: int,
    policy: str,
    *,
    settings: Mapping[str, Any] | None = None,
    final_train_reward: float | None,
    failure_rate: float | None,
    episodes: int | None,
    dir: str = "",
) -> dict[str, Any]:
    """One member's entry of ``results.json`` (NaN statistics are stored as null)."""

    def num(x: float | None) -> float | None:
        return None if x is None or not math.isfinite(float(x)) else float(x)

    return {
        "seed": int(seed),
        "dir": dir,
        "settings": dict(settings or {}),
        "final_train_reward": num(final_train_reward),
        "failure_rate": num(failure_rate),
        "episodes": None if episodes is None else int(episodes),
        "policy": policy,
    }


def results_document(
    trainer: str,
    status: str,
    members: Sequence[dict[str, Any]],
    *,
    num_timesteps: int,
    trained_timesteps: int,
    wall_s: float,
    env_steps_per_s: float | None,
    reward_statistic: str,
    **extra: Any,
) -> dict[str, Any]:
    """The ``results.json`` document (:data:`RESULTS_SCHEMA`; validated by :func:`write_results`).

    ``reward_statistic`` says what each member's ``final_train_reward`` averages (each trainer
    keeps its own statistic). ``extra``: ``grid``, ``subspace`` and the trainer's ``timing``.
    """
    rate = env_steps_per_s
    return {
        "schema": RESULTS_SCHEMA,
        "trainer": trainer,
        "status": status,
        "num_timesteps": int(num_timesteps),
        "trained_timesteps": int(trained_timesteps),
        "wall_s": float(wall_s),
        "env_steps_per_s": None if rate is None or not math.isfinite(rate) else float(rate),
        "reward_statistic": reward_statistic,
        "members": [dict(m) for m in members],
        **extra,
    }


def validate_results(doc: Any, where: str) -> dict[str, Any]:
    """``doc`` if it is a ``results.json`` of :data:`RESULTS_SCHEMA`; else one ConfigError."""
    import jsonschema

    try:
        jsonschema.validate(doc, results_schema())
    except jsonschema.ValidationError as e:
        at = "/".join(str(p) for p in e.absolute_path) or "(top)"
        raise ConfigError("results", where, f"not a valid {RESULTS_SCHEMA} document at {at}: "
                          f"{e.message}") from None  # fmt: skip
    return dict(doc)


def write_results(run_dir: Path, doc: dict[str, Any]) -> None:
    """Validate ``doc`` against the schema and write it as ``results.json`` (atomically)."""
    path = Path(run_dir) / RESULTS
    validate_results(doc, str(path))
    atomic_write(path, json.dumps(doc, indent=2))


def _from_v1_sb3(old: dict[str, Any], run_dir: Path) -> dict[str, Any]:
    """A stable-baselines3 ``results.json`` written before opsrl-results/2 (no schema key)."""
    cfg = read_config(run_dir)
    member = member_result(
        cfg.seed, CHECKPOINT, final_train_reward=old["recent_mean_reward"],
        failure_rate=old.get("recent_failure_rate"), episodes=old.get("recent_episodes"),
    )  # fmt: skip
    return results_document(
        "sb3", old["status"], [member], num_timesteps=old["num_timesteps"],
        trained_timesteps=old.get("trained_timesteps", old["num_timesteps"]),
        wall_s=old.get("wall_s", 0.0), env_steps_per_s=old.get("env_steps_per_s"),
        reward_statistic=SB3_REWARD_STATISTIC,
    )  # fmt: skip


def _from_v1_jax(old: dict[str, Any], run_dir: Path) -> dict[str, Any]:
    """A jax ``results.json`` written before opsrl-results/2 (``per_seed`` entries)."""
    members = []
    for m in old["per_seed"]:
        rel = m.get("dir") or ("" if len(old["per_seed"]) == 1 else f"seed_{m['seed']}")
        members.append(member_result(
            m["seed"], f"{rel}/policy.safetensors" if rel else "policy.safetensors",
            settings=m.get("settings"), final_train_reward=m.get("train_ep_return_last10"),
            failure_rate=None, episodes=None, dir=rel,
        ))  # fmt: skip
    extra = {k: old[k] for k in ("grid", "subspace") if k in old}
    if old.get("status") == "running":  # never written by a finished session
        raise ValueError("status 'running'")
    return results_document(
        "jax", old["status"], members, num_timesteps=old["num_timesteps"],
        trained_timesteps=old.get("trained_timesteps", old["num_timesteps"]),
        wall_s=old.get("wall_s", 0.0), env_steps_per_s=old.get("env_steps_per_s"),
        reward_statistic=JAX_REWARD_STATISTIC, **extra,
    )  # fmt: skip


SB3_REWARD_STATISTIC = "mean reward of the last 100 training episodes (stochastic policy)"
JAX_REWARD_STATISTIC = "mean of the last 10 updates' mean training episode return"


def read_results(run_dir: Path) -> dict[str, Any] | None:
    """The ``results.json`` of a run in the current layout (None if the run has none yet).

    A versioned reader: a document of :data:`RESULTS_SCHEMA` is validated; the two layouts
    written before it (stable-baselines3's ``recent_mean_reward``, the jax trainer's
    ``per_seed``) are converted. Anything else is one ConfigError naming the file.
    """
    path = Path(run_dir) / RESULTS
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ConfigError("results", str(path), f"not readable JSON: {e}") from e
    if isinstance(doc, dict) and doc.get("schema") == RESULTS_SCHEMA:
        return validate_results(doc, str(path))
    try:
        if isinstance(doc, dict) and "per_seed" in doc:
            return validate_results(_from_v1_jax(doc, Path(run_dir)), str(path))
        if isinstance(doc, dict) and "train_ep_return_last10" in doc:  # a jax member's own
            return validate_results(_from_v1_jax({**doc, "per_seed": [{**doc, "dir": ""}]},
                                                 Path(run_dir)), str(path))  # fmt: skip
        if isinstance(doc, dict) and "recent_mean_reward" in doc:
            return validate_results(_from_v1_sb3(doc, Path(run_dir)), str(path))
    except (KeyError, TypeError, ValueError) as e:
        raise ConfigError("results", str(path), f"an old results layout opsrl cannot read ({e})"
                          "; retrain the run with --force") from e  # fmt: skip
    raise ConfigError(
        "results", str(path), f"not a results document opsrl wrote (schema {RESULTS_SCHEMA!r} "
        "or an older run's layout); retrain the run with --force",
    )  # fmt: skip


# --- TensorBoard events without torch ----------------------------------------------------


def write_tensorboard(
    tb_dir: Path, metrics: Mapping[str, Sequence[float]], steps_per_row: int
) -> None:
    """(Re)write ``tb_dir`` as one TensorBoard event file of ``metrics`` (one scalar per row).

    Row i of every metric is logged at step ``(i + 1) * steps_per_row`` (the timesteps of
    ``metrics.csv``'s row i), under ``train/<name>``; NaN rows (no episode finished) are left
    out. Written with the ``tensorboard`` package's event writer (no torch), into a temporary
    directory renamed over ``tb_dir``, so a reader sees the old or the new file, never half.
    """
    from tensorboard.compat.proto import event_pb2, summary_pb2
    from tensorboard.summary.writer.event_file_writer import EventFileWriter

    tb_dir = Path(tb_dir)
    tmp = tb_dir.with_name(f".{tb_dir.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    writer = EventFileWriter(str(tmp))
    n = max((len(v) for v in metrics.values()), default=0)
    for i in range(n):
        values = []
        for name, col in metrics.items():
            x = float(col[i])
            if math.isfinite(x):
                values.append(summary_pb2.Summary.Value(tag=f"train/{name}", simple_value=x))
        step = (i + 1) * steps_per_row
        event = event_pb2.Event(
            step=step, wall_time=time.time(), summary=summary_pb2.Summary(value=values)
        )
        writer.add_event(event)
    writer.close()
    shutil.rmtree(tb_dir, ignore_errors=True)
    tmp.replace(tb_dir)


# --- a training session: signals, lock, and what a Ctrl-C leaves behind ----------------------


class Session:
    """One training session of run directory ``out``, for every trainer.

    A context manager: SIGINT / SIGTERM raise :class:`~opsrl.agents.interrupt.Interrupted`
    (:class:`~opsrl.agents.interrupt.Signals`, :attr:`signals`; hold them back with
    ``session.signals.deferred()`` while writing). :meth:`claim` creates (or, with ``force``,
    empties) the directory and :meth:`reopen` reopens it for a resume, each holding its lock
    until the session ends. An interruption leaving the block is an ``Interrupted`` naming the
    run directory (once claimed) and the checkpoint on disk (from the marker, unless the
    trainer set it), and a marker still saying ``running`` is set to ``interrupted``.
    """

    def __init__(
        self, out: Path, trainer: str | None = None, note: Callable[[str], None] | None = None
    ) -> None:
        from opsrl.agents.interrupt import Signals

        self.out = Path(out)
        self.trainer = trainer
        self.signals = Signals(note=note)
        self.lock: RunLock | None = None
        self.claimed = False

    def claim(self, force: bool) -> None:
        """:func:`claim` ``out``: marker written, lock held, opsrl's old entries deleted."""
        self.lock = claim(self.out, force=force)
        self.claimed = True

    def reopen(self) -> None:
        """:func:`open_for_resume`: the lock of an existing run directory."""
        self.lock = open_for_resume(self.out)
        self.claimed = True

    def status(self, status: str, num_timesteps: int, **extra: Any) -> None:
        """:func:`write_status`, naming the session's trainer."""
        if self.trainer is not None:
            extra = {"trainer": self.trainer, **extra}
        write_status(self.out, status, num_timesteps, **extra)

    def __enter__(self) -> Session:
        self.signals.__enter__()
        return self

    def __exit__(self, typ: Any, e: BaseException | None, tb: Any) -> None:
        from opsrl.agents.interrupt import Interrupted

        try:
            if isinstance(e, KeyboardInterrupt):
                stop = e if isinstance(e, Interrupted) else Interrupted(
                    getattr(e, "signum", signal.SIGINT))  # fmt: skip
                stop.run_dir = self.out if self.claimed else None
                if self.claimed and stop.checkpoint_timesteps is None:  # before any checkpoint
                    st = read_status(self.out) or {}
                    ckpt, steps = bool(st.get("checkpoint")), int(st.get("num_timesteps", 0))
                    stop.checkpoint_timesteps = steps if ckpt else None
                    if st.get("status") == "running":
                        self.status("interrupted", steps, checkpoint=ckpt)
                if stop is not e:
                    raise stop from None
        finally:
            if self.lock is not None:
                self.lock.release()
            self.signals.__exit__()


def only_member(run_dir: Path, policy_file: str) -> Path:
    """The directory holding a run's one policy; ConfigError when the run has several members.

    ``run_dir`` itself when it holds ``policy_file``, else its single ``seed_*`` /
    ``member_*`` directory holding one.
    """
    run_dir = Path(run_dir)
    if (run_dir / policy_file).exists():
        return run_dir
    found = sorted(p.parent for p in run_dir.glob(f"seed_*/{policy_file}"))
    found += sorted(p.parent for p in run_dir.glob(f"member_*/{policy_file}"))
    if len(found) == 1:
        return found[0]
    if not found:
        raise ConfigError("run", str(run_dir), f"holds no {policy_file}")
    sub = "member_<k>" if (run_dir / "member_0").is_dir() else "seed_<s>"
    raise ConfigError(
        "run", str(run_dir), f"holds {len(found)} policies (one per seed or grid member); pass "
        f"--run {run_dir}/{sub}",
    )  # fmt: skip

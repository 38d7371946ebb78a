"""The whole training state of a jax run as plain arrays: ``checkpoint.safetensors``.

A jax run (:mod:`.jax_ppo`) resumes bit for bit from this file. It holds every leaf of the
stacked :class:`~opsrl.agents.jax_ppo.Runner` pytree (parameters, Adam moments and count, the
environment carry, the PRNG keys, traced hyperparameters), named by leaf index
(``runner/<i>``), and the per-member metrics so far (``metrics/<name>``, members x updates).
The header's JSON (safetensors metadata, so one atomic rename saves both) describes the
layout (each leaf's path, shape, dtype, and the PRNG implementation of key leaves, stored as
their ``jax.random.key_data`` uint32 words), the counters (updates and timesteps done) and a
SHA-256 of the arrays. Nothing is pickled, and nothing depends on the Runner's Python class:
loading flattens a freshly traced initial Runner (``jax.eval_shape`` of the program's own
``init``) and fills its leaves, after checking each one's shape and dtype, so a new Runner
field works as long as the checkpoint was written by the same program; any mismatch is a
:class:`ConfigError` naming the file.

``members.json`` (next to it) lists the members' configs, written when the run starts, so a
resume (``opsrl train --resume DIR``) rebuilds the member list of ``--seeds`` / ``--grid``.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from opsrl.agents import rundir
from opsrl.agents.jax_policy import _jax
from opsrl.config import TrainConfig, from_dict
from opsrl.tasks.base import ConfigError

SCHEMA = "opsrl-jax-checkpoint/1"
MEMBERS = "members.json"
MEMBERS_SCHEMA = "opsrl-jax-members/1"


def _is_key(leaf: Any) -> bool:
    jax, _ = _jax()
    return bool(jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key))


def _weak(a: NDArray[Any]) -> Any:
    """``a`` as a weakly typed jax array, as a Python number traced into the Runner would be.

    A weak leaf loaded as a strong one would change the dtypes the program promotes to (a
    float64 scalar times float32 arrays), so it is restored weak (jax has no public call).
    """
    _, jnp = _jax()
    from jax._src.lax import lax as jax_lax

    return jax_lax._convert_element_type(jnp.asarray(a), np.dtype(a.dtype), weak_type=True)


def _digest(arrays: Mapping[str, NDArray[Any]]) -> str:
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _bad(path: Path, why: str) -> ConfigError:
    return ConfigError(
        "checkpoint",
        str(path),
        f"{why}; the run cannot be resumed (restore the file, or retrain with --force)",
    )


def save(
    path: Path, runner: Any, metrics: Mapping[str, NDArray[Any]], state: Mapping[str, Any]
) -> None:
    """Write ``runner`` (any pytree of arrays), ``metrics`` and JSON ``state`` atomically."""
    jax, _ = _jax()
    from safetensors.numpy import save as st_save

    leaves = jax.tree_util.tree_flatten_with_path(runner)[0]
    arrays: dict[str, NDArray[Any]] = {}
    layout = []
    for i, (p, leaf) in enumerate(leaves):
        entry: dict[str, Any] = {"path": jax.tree_util.keystr(p)}
        if _is_key(leaf):
            entry.update(key=str(leaf.dtype), key_impl=str(jax.random.key_impl(leaf)))
            leaf = jax.random.key_data(leaf)
        a = np.asarray(leaf)
        entry.update(shape=list(a.shape), dtype=a.dtype.str)
        arrays[f"runner/{i}"] = a
        layout.append(entry)
    for name, m in metrics.items():
        arrays[f"metrics/{name}"] = np.asarray(m)
    meta = {
        "schema": SCHEMA,
        "layout": json.dumps(layout),
        "state": json.dumps(dict(state)),
        "sha256": _digest(arrays),
    }
    rundir.atomic_write(Path(path), st_save(arrays, metadata=meta))


def read_state(path: Path) -> dict[str, Any] | None:
    """The JSON state in the header of checkpoint ``path``; None if there is no such file."""
    if not Path(path).exists():
        return None
    return _read(Path(path))[1]


def _read(path: Path) -> tuple[dict[str, NDArray[Any]], dict[str, Any], list[dict[str, Any]]]:
    from safetensors import safe_open

    try:
        with safe_open(str(path), framework="numpy") as f:
            meta = f.metadata() or {}
            arrays = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as e:  # safetensors raises its own error types for every malformation
        raise _bad(path, f"not a readable safetensors file ({e})") from e
    if meta.get("schema") != SCHEMA:
        raise _bad(path, f"schema is {meta.get('schema')!r}, expected {SCHEMA!r}")
    if meta.get("sha256") != _digest(arrays):
        raise _bad(path, "array data does not match its SHA-256 (corrupted)")
    try:
        state, layout = json.loads(meta["state"]), json.loads(meta["layout"])
    except (KeyError, ValueError) as e:
        raise _bad(path, "header state or layout is missing or not JSON") from e
    if not isinstance(state, dict) or not isinstance(state.get("n_updates"), int):
        raise _bad(path, "header state lacks n_updates")
    return arrays, state, layout


def load(path: Path, template: Any) -> tuple[Any, dict[str, NDArray[Any]], dict[str, Any]]:
    """(runner, metrics, state) of checkpoint ``path``; the runner shaped like ``template``.

    ``template``: the Runner pytree the program starts from (arrays or ``jax.eval_shape``
    structs). ConfigError naming ``path`` if the file is unreadable, altered, or holds other
    leaves than ``template`` (count, path, shape, dtype, key implementation).
    """
    jax, jnp = _jax()
    path = Path(path)
    arrays, state, layout = _read(path)
    want, treedef = jax.tree_util.tree_flatten_with_path(template)
    n_stored = sum(k.startswith("runner/") for k in arrays)
    if len(layout) != len(want) or n_stored != len(want):
        raise _bad(path, f"holds {n_stored} state arrays, this program has {len(want)}")
    leaves = []
    for i, ((p, t), entry) in enumerate(zip(want, layout, strict=True)):
        name = jax.tree_util.keystr(p)
        a = arrays[f"runner/{i}"]
        if _is_key(t):  # stored as its uint32 words
            exp = jax.eval_shape(jax.random.key_data, t)
            ok = entry.get("key") == str(t.dtype) and (a.shape, a.dtype) == (exp.shape, exp.dtype)
            leaf = jax.random.wrap_key_data(jnp.asarray(a), impl=entry["key_impl"]) if ok else None
            have, need = entry.get("key", a.dtype), t.dtype
        else:
            exp = t
            ok = a.shape == tuple(t.shape) and a.dtype == np.dtype(t.dtype)
            leaf = (_weak(a) if getattr(t, "weak_type", False) else jnp.asarray(a)) if ok else None
            have, need = a.dtype, np.dtype(t.dtype)
        if not ok or entry.get("path") != name:
            raise _bad(
                path,
                f"state array {i} is {entry.get('path')} {have}{list(a.shape)}, this program "
                f"needs {name} {need}{list(exp.shape)}",
            )
        leaves.append(leaf)
    metrics = {k.removeprefix("metrics/"): v for k, v in arrays.items() if k.startswith("metrics/")}
    n = state["n_updates"]
    bad = [k for k, v in metrics.items() if v.ndim != 2 or v.shape[1] != n]
    if bad:
        raise _bad(path, f"metrics {', '.join(bad)} do not hold {n} updates")
    return jax.tree_util.tree_unflatten(treedef, leaves), metrics, state


def save_members(
    run_dir: Path,
    configs: Sequence[TrainConfig],
    dirs: Sequence[str],
    extra: dict[str, Any] | None = None,
) -> None:
    """``members.json``: each member's config and directory, in program order.

    ``extra``: the program's keywords beside the configs (``subspace_dim``, ``projection``).
    """
    data: dict[str, Any] = {
        "schema": MEMBERS_SCHEMA,
        "members": [{"dir": d, "config": c.to_dict()} for c, d in zip(configs, dirs, strict=True)],
    }
    if extra:
        data["program"] = dict(extra)
    rundir.atomic_write(Path(run_dir) / MEMBERS, json.dumps(data, indent=2))


def load_members(run_dir: Path) -> list[TrainConfig]:
    """The member configs of ``members.json`` (ConfigError naming the file if unusable)."""
    path = Path(run_dir) / MEMBERS
    if not path.exists():
        raise ConfigError(
            "resume",
            str(run_dir),
            f"holds no {MEMBERS} (a jax run of an older opsrl, without checkpoints): it "
            "cannot be resumed; retrain it with --force",
        )
    try:
        data = json.loads(path.read_text())
        if data.get("schema") != MEMBERS_SCHEMA:
            raise ValueError(f"schema {data.get('schema')!r}, expected {MEMBERS_SCHEMA!r}")
        return [from_dict(m["config"], source=str(path)) for m in data["members"]]
    except ConfigError:
        raise
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise ConfigError("members", str(path), f"not a members file opsrl wrote: {e}") from e


PROGRAM_KEYS = ("subspace_dim", "projection")
"""The keywords of :func:`~.jax_ppo.train_members` that ``members.json`` may record."""


def load_extra(run_dir: Path) -> dict[str, Any]:
    """The program keywords ``members.json`` recorded (``{}``: none; ConfigError if bad)."""
    path = Path(run_dir) / MEMBERS
    load_members(run_dir)  # the file exists and is one opsrl wrote
    extra = json.loads(path.read_text()).get("program", {})
    if not isinstance(extra, dict) or set(extra) - set(PROGRAM_KEYS):
        raise ConfigError("members", str(path), f"its 'program' entry {extra!r} is not opsrl's")
    return extra

"""``opsrl shield synth`` and ``opsrl shield verify``: shield tables as files, checked by Storm.

Usage::

    opsrl shield synth --task leo --lambda 1.0 --out shield.json [--prism game.prism]
    opsrl shield synth --task stationkeep --kind game --out sk.json
    opsrl shield synth --task leo --estimate --episodes 256 --steps 200 --seed 0 --out est.json
    opsrl shield synth --from-prism model.prism --out mine.json
    opsrl shield verify shield.json [--prism-mdp game.mdp.prism]

``synth`` builds the task's safety game (``--kind mdp``: the expert safety MDP, uniform over
the declared successors or, with ``--estimate``, frequencies from simulated transitions of the
task's default batched backend; ``--kind game``: the environment picks successors
adversarially) or imports a user's one-module PRISM ``mdp`` (``--from-prism``; its
``label "fail"`` marks failure, several commands with the same action in a state are the
environment's choices), solves ``--spec`` (default ``G !fail``; conjunctions of ``G lit``
invariants and ``G (lit -> X lit)`` obligations over the state labels, e.g.
``G !fail & G !wheel_alert`` or ``G !fail & G (charge_low -> X !wheel_alert)``) and writes the
lambda-shield. A spec with obligations is solved on the product of the game with its monitor:
the file then holds the product game and a ``projection`` that picks, for each state, the
product state the run is in after reading it; those rows are the memoryless runtime table
(:func:`opsrl.shields.synthesis.synthesize_spec` explains why that is exact), and ``verify``
checks the product. ``--prism BASE`` also writes ``BASE.smg.prism`` (the game, players
``controller`` and ``environment``, for PRISM-games) and ``BASE.mdp.prism`` (the
shield-restricted MDP with ``label "fail"``, ``init true endinit`` so that every state is
initial); a trailing ``.prism`` of BASE is dropped (``game.prism`` -> ``game.smg.prism``,
``game.mdp.prism``). Nothing is overwritten without ``--force``; all outputs are computed
first and then moved into place atomically (temporary file + ``os.replace``).

``verify`` rebuilds the shield-restricted MDP from the file's game rows, has Storm compute
``Pmax [F "fail"]`` in every state (the worst an agent choosing only allowed actions, and the
environment, can do) and compares it with ours, ``1 -`` the worst-case safety value from
:func:`opsrl.shields.game.solve_safety` (``controller="min"``) on the same restricted game:
agreement to 1e-9 and exactly on qualitative (0 / 1) states. It also re-solves the game and
checks the stored values and table. With ``--prism-mdp`` Storm reads that file itself (written
by ``synth --prism``), after checking that it is the same restricted MDP. Exit 1 on any
disagreement.

Bad input raises :class:`opsrl.tasks.base.ConfigError` (exit code 2 from the CLI); malformed
JSON or PRISM files name the file and line.

JSON schema ``opsrl-shield/1`` (one object)::

    schema          "opsrl-shield/1"
    lambda          number in [0, 1]: allow a iff q(s, a) >= lambda * max_b q(s, b)
    spec            the safety spec solved, e.g. "G !fail"
    source          {"task": str | null, "kind": "mdp" | "game" | null,
                     "from_prism": str | null,
                     "estimate": null | {"episodes": int, "steps": int, "seed": int,
                                         "unexpected": [[state, mode, next, count], ...]}}
    modes           [str]: controller actions (flight modes), = game.actions
    variables       null (imported PRISM model) or the abstraction, one object per variable:
                    {"name", "key" (summary key), "thresholds": [num], "labels": [str],
                     "failure": [str]}; its state names must equal game.states
    states          one object per game state, in game order:
                    {"name": str, "value": number (max-min probability of G !fail),
                     "allowed": [mode names], "strategy": mode name | null,
                     "q_value": [number | null per mode] (null: mode unavailable)}
    projection      only for a spec with G (p -> X q): {state name: game state index}, the
                    product state (s, monitor after s) per state; game/states are then the
                    monitor product ("fail" = its violation sink) and the runtime table is
                    the projected rows
    nominal_states  [state names] where the greedy-safe heuristic picks reward_mode
    reward_mode     mode name | null
    game            {"states": [str], "actions": [str],
                     "labels": {label: [state index]} ("fail" = the spec's violations),
                     "rows": [[src, act, choice, dst, prob], ...]}: at state src after
                    action act, environment choice choice moves to dst with probability
                    prob (per (src, act, choice) the probabilities sum to 1; an MDP has
                    choice 0 only); floats are written exactly (shortest repr round trip)

:func:`load_shield` reads and validates such a file and returns the runtime
:class:`~opsrl.shields.synthesis.Shield` (``abstraction`` is None for an imported PRISM model:
index ``allowed`` by state) and the :class:`~opsrl.shields.game.SafetyGame`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import json.decoder
import json.scanner
import math
import os
import re
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from numpy.typing import NDArray

from opsrl.shields.abstraction import FAIL, Abstraction, Variable
from opsrl.shields.game import PROB_TOL, SafetyGame, SafetySpec, parse_safety_spec, solve_safety
from opsrl.shields.prism import PrismParseError, read_prism_mdp, to_prism_mdp, to_prism_smg
from opsrl.shields.synthesis import Shield
from opsrl.tasks.base import ConfigError

__all__ = [
    "SCHEMA",
    "SynthResult",
    "add_parser",
    "load_shield",
    "main",
    "prism_paths",
    "synthesize_file",
    "verify_file",
]

SCHEMA = "opsrl-shield/1"
TASKS = ("stationkeep", "leo")
VERIFY_TOL = 1e-9


# ---------------------------------------------------------------------- JSON with positions
class _Obj(dict[str, Any]):
    """A JSON object remembering its character span in the source text."""

    start = 0
    end = 0


class _Arr(list[Any]):
    """A JSON array remembering its character span in the source text."""

    start = 0
    end = 0


def _loads_with_positions(text: str) -> Any:
    """``json.loads`` whose objects and arrays carry ``start``/``end`` offsets."""
    dec = json.JSONDecoder()
    json_object = getattr(json.decoder, "JSONObject")  # noqa: B009 (private helpers)
    json_array = getattr(json.decoder, "JSONArray")  # noqa: B009

    def parse_object(s_and_end: tuple[str, int], *args: Any, **kw: Any) -> tuple[Any, int]:
        args = (*args[:3], lambda pairs: _Obj(pairs), *args[4:])  # object_pairs_hook
        value, end = json_object(s_and_end, *args, **kw)
        value.start, value.end = s_and_end[1] - 1, end
        return value, end

    def parse_array(s_and_end: tuple[str, int], *args: Any, **kw: Any) -> tuple[Any, int]:
        value, end = json_array(s_and_end, *args, **kw)
        out = _Arr(value)
        out.start, out.end = s_and_end[1] - 1, end
        return out, end

    setattr(dec, "parse_object", parse_object)  # noqa: B010 (the pure-Python scanner reads them)
    setattr(dec, "parse_array", parse_array)  # noqa: B010
    make_scanner = getattr(json.scanner, "py_make_scanner")  # noqa: B009
    setattr(dec, "scan_once", make_scanner(dec))  # noqa: B010
    return dec.decode(text)


class _Doc:
    """A loaded shield file: the text, for line numbers in error messages."""

    def __init__(self, path: Path, text: str) -> None:
        self.path, self.text = path, text

    def line_of(self, container: Any, key: str | int | None = None) -> int:
        """1-based line of ``container[key]`` (best effort: the key, else the container)."""
        pos = getattr(container, "start", 0)
        if isinstance(container, _Obj) and isinstance(key, str):
            child = container.get(key)
            if isinstance(child, _Obj | _Arr):
                pos = child.start
            else:  # the key itself, outside nested containers of this object
                masked = list(self.text[container.start : container.end])
                for v in container.values():
                    if isinstance(v, _Obj | _Arr):
                        for i in range(v.start - container.start, v.end - container.start):
                            masked[i] = " "
                m = re.search(re.escape(json.dumps(key)) + r"\s*:", "".join(masked))
                if m:
                    pos = container.start + m.start()
        elif isinstance(container, _Arr) and isinstance(key, int) and 0 <= key < len(container):
            child = container[key]
            if isinstance(child, _Obj | _Arr):
                pos = child.start
        return self.text.count("\n", 0, pos) + 1

    def error(
        self, where: str, why: str, container: Any, key: str | int | None = None, value: Any = None
    ) -> NoReturn:
        """Raise a :class:`ConfigError` for field ``where`` with ``file:line:`` in the message."""
        shown = _short(_get(container, key) if value is None else value)
        raise ConfigError(where, shown, f"{self.path}:{self.line_of(container, key)}: {why}")


def _get(container: Any, key: str | int | None) -> Any:
    if key is None:
        return container
    try:
        return container[key]
    except (KeyError, IndexError, TypeError):
        return None


def _short(value: Any) -> Any:
    text = repr(value)
    return value if len(text) <= 60 else text[:57] + "..."


# ---------------------------------------------------------------------- building
@dataclass(frozen=True)
class SynthResult:
    """Everything ``synth`` writes, computed before anything is written."""

    document: dict[str, Any]
    game: SafetyGame
    allowed: NDArray[np.bool_]
    smg_text: str
    mdp_text: str


def prism_paths(base: str | os.PathLike[str]) -> tuple[Path, Path]:
    """``(BASE.smg.prism, BASE.mdp.prism)``; a trailing ``.prism`` of BASE is dropped."""
    base = Path(base)
    stem = base.name[: -len(".prism")] if base.name.endswith(".prism") else base.name
    if not stem:
        raise ConfigError("prism", str(base), "needs a file name")
    return base.with_name(stem + ".smg.prism"), base.with_name(stem + ".mdp.prism")


def _spec(text: str) -> SafetySpec:
    try:
        spec = parse_safety_spec(text)
    except ValueError as e:
        raise ConfigError("spec", text, str(e)) from e
    if not spec.invariants and not spec.implications:
        raise ConfigError("spec", text, "is empty")
    return spec


def _with_labels(game: SafetyGame, extra: dict[str, list[int]]) -> SafetyGame:
    """The game with ``extra`` labels added to its states."""
    labels = [set(ls) for ls in game.labels]
    for lab, members in extra.items():
        for s in members:
            labels[s].add(lab)
    return SafetyGame(
        game.state_names, game.action_names, tuple(frozenset(x) for x in labels),
        game.src, game.act, game.choice, game.dst, game.prob,
    )  # fmt: skip


def _check_labels(game: SafetyGame, spec: SafetySpec) -> None:
    known = set().union(*game.labels) | {FAIL}
    used = [lab for lab, _ in spec.invariants]
    for p, q in spec.implications:
        used += [p[0], q[0]]
    for lab in used:
        if lab not in known:
            raise ConfigError("spec", lab, f"unknown label; the game has {sorted(known)}")


def _product(game: SafetyGame, spec: SafetySpec) -> tuple[SafetyGame, dict[str, int]]:
    """The game's product with the spec's monitor (``fail`` = its violation sink) and the
    projection {game state name: product state index of (s, monitor after reading s)}.

    For conjunctions of ``G lit`` and ``G (p -> X q)`` the monitor state after any
    non-violating prefix ending in s is ``delta[0, s]`` (the obligations s creates), so the
    product's rows at the projected states are a memoryless shield over the game's states
    (:func:`opsrl.shields.synthesis.synthesize_spec`).
    """
    from opsrl.shields.game import solve_spec

    _check_labels(game, spec)
    sol = solve_spec(game, spec)
    n_m = sol.n_monitor
    proj = {name: int(s * n_m + sol.initial_monitor[s]) for s, name in enumerate(game.state_names)}
    return sol.product, proj


def _relabel(game: SafetyGame, extra: dict[str, list[int]], spec: SafetySpec) -> SafetyGame:
    """The game with ``extra`` labels added and ``fail`` = the states violating ``spec``."""
    labels = [set(ls) for ls in game.labels]
    for lab, members in extra.items():
        for s in members:
            labels[s].add(lab)
    known = set().union(*labels)
    bad = np.zeros(game.n_states, dtype=bool)
    for lab, positive in spec.invariants:
        if lab not in known and lab != FAIL:
            raise ConfigError("spec", lab, f"unknown label; the game has {sorted(known)}")
        has = np.array([lab in ls for ls in labels])
        bad |= has != positive
    new = tuple(
        frozenset((ls - {FAIL}) | ({FAIL} if b else set()))
        for ls, b in zip(labels, bad, strict=True)
    )
    return SafetyGame(
        game.state_names, game.action_names, new,
        game.src, game.act, game.choice, game.dst, game.prob,
    )  # fmt: skip


def _num(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


def _document(
    game: SafetyGame,
    lam: float,
    spec: str,
    source: dict[str, Any],
    abstraction: Abstraction | None,
    nominal: Sequence[int] = (),
    reward_mode: int | None = None,
) -> tuple[dict[str, Any], NDArray[np.bool_]]:
    sol = solve_safety(game, FAIL)
    allowed = sol.shield_table(lam)
    modes = list(game.action_names)
    states = [
        {
            "name": game.state_names[s],
            "value": float(sol.value[s]),
            "allowed": [m for m, ok in zip(modes, allowed[s], strict=True) if ok],
            "strategy": modes[sol.strategy[s]] if sol.strategy[s] >= 0 else None,
            "q_value": [_num(x) for x in sol.q_value[s]],
        }
        for s in range(game.n_states)
    ]
    variables = None
    if abstraction is not None:
        variables = [
            {
                "name": v.name,
                "key": v.key,
                "thresholds": list(v.thresholds),
                "labels": list(v.labels),
                "failure": sorted(v.failure),
            }
            for v in abstraction.variables
        ]
    labels: dict[str, list[int]] = {}
    for s, ls in enumerate(game.labels):
        for lab in ls:
            labels.setdefault(lab, []).append(s)
    rows = [
        [int(a), int(b), int(c), int(d), float(p)]
        for a, b, c, d, p in zip(game.src, game.act, game.choice, game.dst, game.prob, strict=True)
    ]
    doc = {
        "schema": SCHEMA,
        "lambda": float(lam),
        "spec": spec,
        "source": source,
        "modes": modes,
        "variables": variables,
        "states": states,
        "nominal_states": sorted(game.state_names[s] for s in nominal),
        "reward_mode": modes[reward_mode] if reward_mode is not None else None,
        "game": {
            "states": list(game.state_names),
            "actions": modes,
            "labels": {k: labels[k] for k in sorted(labels)},
            "rows": rows,
        },
    }
    return doc, allowed


def synthesize_file(
    *,
    task: str | None = None,
    from_prism: str | os.PathLike[str] | None = None,
    lam: float = 1.0,
    kind: str | None = None,
    spec: str = "G !fail",
    estimate: bool = False,
    episodes: int = 256,
    steps: int = 200,
    seed: int = 0,
) -> SynthResult:
    """Compute the shield document and both PRISM texts (writes nothing)."""
    if not (isinstance(lam, int | float) and 0.0 <= lam <= 1.0):
        raise ConfigError("lambda", lam, "must lie in [0, 1]")
    parsed = _spec(spec)
    if (task is None) == (from_prism is None):
        raise ConfigError("task", task, "give exactly one of --task or --from-prism")
    if from_prism is not None:
        if kind is not None:
            raise ConfigError(
                "kind",
                kind,
                "does not apply to --from-prism (the file's commands decide: "
                "several with the same action in a state are environment choices)",
            )
        if estimate:
            raise ConfigError("estimate", True, "needs --task (simulated transitions)")
        path = Path(from_prism)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as e:
            raise ConfigError("from_prism", str(path), f"cannot read: {e.strerror}") from e
        try:
            game = read_prism_mdp(path)
        except PrismParseError as e:
            raise ConfigError("from_prism", str(path), str(e)) from e
        used = [lab for lab, _ in parsed.invariants]
        used += [x[0] for pq in parsed.implications for x in pq]
        for lab in used:
            if not re.search(r'label\s+"' + re.escape(lab) + '"', text):
                raise ConfigError(
                    "from_prism",
                    str(path),
                    f'declares no label "{lab}" (the spec {spec!r} needs it)',
                )
        source: dict[str, Any] = {
            "task": None, "kind": None, "from_prism": str(path), "estimate": None,
        }  # fmt: skip
        if parsed.implications:
            base = game
            game, proj = _product(base, parsed)
            doc, allowed = _document(game, lam, spec, source, None)
            doc["projection"] = proj
        else:
            game = _relabel(game, {}, parsed)
            doc, allowed = _document(game, lam, spec, source, None)
    else:
        if task not in TASKS:
            raise ConfigError("task", task, f"choose one of {list(TASKS)}")
        kind = kind or "mdp"
        if kind not in ("mdp", "game"):
            raise ConfigError("kind", kind, "must be 'mdp' or 'game'")
        for name, val in (("episodes", episodes), ("steps", steps)):
            if not isinstance(val, int) or val < 1:
                raise ConfigError(name, val, "must be a positive integer")
        from opsrl.shields.runtime import safety_model
        from opsrl.shields.synthesis import build_game, estimate_counts

        model = safety_model(task)
        counts = None
        est: dict[str, Any] | None = None
        if estimate:
            counts = estimate_counts(task, model, n_envs=episodes, n_steps=steps, seed=seed)
        build = build_game(model, kind, counts)  # type: ignore[arg-type]
        if estimate:
            est = {"episodes": episodes, "steps": steps, "seed": seed,
                   "unexpected": [list(u) for u in build.unexpected]}  # fmt: skip
        ab = model.abstraction
        source = {
            "task": task, "kind": kind, "from_prism": None, "estimate": est,
        }  # fmt: skip
        if parsed.implications:
            game, proj = _product(_with_labels(build.game, ab.labels()), parsed)
            doc, allowed = _document(game, lam, spec, source, ab, (), model.reward_mode)
            doc["projection"] = proj
            doc["nominal_states"] = sorted(ab.state_names[s] for s in model.nominal_states)
        else:
            game = _relabel(build.game, ab.labels(), parsed)
            doc, allowed = _document(
                game, lam, spec, source, ab, sorted(model.nominal_states), model.reward_mode
            )
    try:
        smg = to_prism_smg(game)
        mdp = to_prism_mdp(game, allowed, all_initial=True)
    except ValueError as e:
        raise ConfigError("prism", None, f"cannot write the game as PRISM: {e}") from e
    return SynthResult(doc, game, allowed, smg, mdp)


def _write_all(outputs: dict[Path, str], force: bool) -> None:
    """Write every file or none: check, stage temporaries, then ``os.replace`` each."""
    for path in outputs:
        if path.exists() and not force:
            raise ConfigError("out", str(path), "exists; pass --force to replace it")
        if not path.parent.is_dir():
            raise ConfigError("out", str(path), f"directory {path.parent} does not exist")
    staged: list[tuple[str, Path]] = []
    try:
        for path, text in outputs.items():
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
            staged.append((tmp, path))
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
        for tmp, path in staged:
            os.replace(tmp, path)
    finally:
        for tmp, _ in staged:
            Path(tmp).unlink(missing_ok=True)


def _dump(doc: dict[str, Any]) -> str:
    """JSON with one game row and one state per line (readable, line numbers useful)."""
    rows = doc["game"]["rows"]
    body = {**doc, "game": {**doc["game"], "rows": "@ROWS@"}, "states": "@STATES@"}
    text = json.dumps(body, indent=2, allow_nan=False)
    row_text = "[\n" + ",\n".join("      " + json.dumps(r) for r in rows) + "\n    ]"
    st_text = "[\n" + ",\n".join("    " + json.dumps(s, allow_nan=False) for s in doc["states"])
    st_text += "\n  ]"
    return text.replace('"@ROWS@"', row_text).replace('"@STATES@"', st_text) + "\n"


# ---------------------------------------------------------------------- loading
def load_shield(path: str | os.PathLike[str]) -> tuple[Shield, SafetyGame]:
    """Read and validate a shield file (schema in the module docstring).

    Returns the runtime :class:`Shield` (its ``abstraction`` is None for an imported PRISM
    model), one row per discrete state (for a spec with ``G (p -> X q)``: the rows of the
    ``projection``), and the safety game it was solved on (then the monitor product). Raises
    :class:`ConfigError` naming the file, the line and the offending field.
    """
    full, game, projection = _load_full(path)
    if projection is None:
        return full, game
    idx = np.array(list(projection.values()), dtype=np.int64)
    projected = dataclasses.replace(
        full,
        allowed=full.allowed[idx],
        strategy=full.strategy[idx],
        value=full.value[idx],
        q_value=full.q_value[idx],
    )
    return projected, game


def _load_full(
    path: str | os.PathLike[str],
) -> tuple[Shield, SafetyGame, dict[str, int] | None]:
    """load_shield before the projection: (shield with a row per game state, game, projection
    or None). ``nominal_states`` index the projection's states when there is one."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError("shield", str(path), f"cannot read: {e.strerror}") from e
    except UnicodeDecodeError as e:
        raise ConfigError("shield", str(path), f"not UTF-8 text: {e}") from e
    try:
        root = _loads_with_positions(text)
    except json.JSONDecodeError as e:
        raise ConfigError(
            "shield", str(path), f"{path}:{e.lineno}:{e.colno}: invalid JSON: {e.msg}"
        ) from e
    doc = _Doc(path, text)
    if not isinstance(root, _Obj):
        doc.error("shield", "must be a JSON object", root)
    if root.get("schema") != SCHEMA:
        doc.error("schema", f"must be {SCHEMA!r}", root, "schema")
    for key in ("lambda", "spec", "modes", "states", "game"):
        if key not in root:
            doc.error(key, "missing", root)
    lam = root["lambda"]
    if isinstance(lam, bool) or not isinstance(lam, int | float) or not 0 <= lam <= 1:
        doc.error("lambda", "must be a number in [0, 1]", root, "lambda")
    g = root["game"]
    if not isinstance(g, _Obj):
        doc.error("game", "must be an object", root, "game")
    for key in ("states", "actions", "labels", "rows"):
        if key not in g:
            doc.error(f"game.{key}", "missing", g)
    names, actions, labels, rows = g["states"], g["actions"], g["labels"], g["rows"]
    for key, val in (("states", names), ("actions", actions)):
        if not isinstance(val, list) or not val or not all(isinstance(x, str) for x in val):
            doc.error(f"game.{key}", "must be a non-empty list of strings", g, key)
        if len(set(val)) != len(val):
            doc.error(f"game.{key}", "has duplicate names", g, key)
    n_s, n_a = len(names), len(actions)
    if not isinstance(labels, dict):
        doc.error("game.labels", "must be an object {label: [state index]}", g, "labels")
    for lab, members in labels.items():
        if not isinstance(members, list) or not all(
            isinstance(x, int) and not isinstance(x, bool) and 0 <= x < n_s for x in members
        ):
            doc.error(f"game.labels.{lab}", f"must list state indices in [0, {n_s})", labels, lab)
    if not isinstance(rows, list):
        doc.error("game.rows", "must be a list of [src, act, choice, dst, prob]", g, "rows")
    arr = np.zeros((len(rows), 5))
    limits = (n_s, n_a, None, n_s)
    for i, row in enumerate(rows):
        where = f"game.rows[{i}]"
        if not isinstance(row, list) or len(row) != 5:
            doc.error(where, "must be [src, act, choice, dst, prob]", rows, i)
        for j, (x, hi) in enumerate(zip(row[:4], limits, strict=True)):
            if isinstance(x, bool) or not isinstance(x, int) or x < 0 or (hi and x >= hi):
                rng = f"[0, {hi})" if hi else ">= 0"
                field = ("src", "act", "choice", "dst")[j]
                doc.error(where, f"{field} must be an integer in {rng}, got {x!r}", rows, i)
        p = row[4]
        if isinstance(p, bool) or not isinstance(p, int | float) or not 0 < p <= 1 + PROB_TOL:
            doc.error(where, f"prob must be a number in (0, 1], got {p!r}", rows, i)
        arr[i] = row
    if len(rows):
        key = arr[:, 0] * (n_a + 1) * (arr[:, 2].max() + 1) + arr[:, 1] * (arr[:, 2].max() + 1)
        key += arr[:, 2]
        uniq, first, inv = np.unique(key, return_index=True, return_inverse=True)
        sums = np.bincount(inv, weights=arr[:, 4])
        bad = np.flatnonzero(np.abs(sums - 1.0) > PROB_TOL)
        if len(bad):
            i = int(first[bad[0]])
            doc.error(
                f"game.rows[{i}]",
                f"probabilities of (src, act, choice) = {tuple(rows[i][:3])} sum to "
                f"{sums[bad[0]]!r}, not 1",
                rows,
                i,
            )
    try:
        game = SafetyGame(
            tuple(names), tuple(actions),
            tuple(frozenset(lab for lab, m in labels.items() if s in m) for s in range(n_s)),
            arr[:, 0].astype(np.int64), arr[:, 1].astype(np.int64), arr[:, 2].astype(np.int64),
            arr[:, 3].astype(np.int64), arr[:, 4],
        )  # fmt: skip
    except ValueError as e:
        doc.error("game", str(e), root, "game")
    modes = root["modes"]
    if modes != actions:
        doc.error("modes", f"must equal game.actions {actions}", root, "modes")
    states = root["states"]
    if not isinstance(states, list) or len(states) != n_s:
        doc.error("states", f"must list {n_s} states (one per game state)", root, "states")
    allowed = np.zeros((n_s, n_a), dtype=bool)
    strategy = np.full(n_s, -1, dtype=np.int64)
    value = np.zeros(n_s)
    q_value = np.full((n_s, n_a), np.nan)
    for s, st in enumerate(states):
        where = f"states[{s}]"
        if not isinstance(st, dict):
            doc.error(where, "must be an object", states, s)
        for key in ("name", "value", "allowed", "strategy", "q_value"):
            if key not in st:
                doc.error(f"{where}.{key}", "missing", states, s)
        if st["name"] != names[s]:
            doc.error(
                f"{where}.name", f"must be {names[s]!r} (game.states[{s}])", states, s, st["name"]
            )
        v = st["value"]
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0 <= v <= 1:
            doc.error(f"{where}.value", "must be a number in [0, 1]", states, s, v)
        value[s] = v
        al = st["allowed"]
        if not isinstance(al, list) or not all(a in actions for a in al):
            doc.error(f"{where}.allowed", f"must list modes of {actions}", states, s, al)
        for a in al:
            if not game.available[s, actions.index(a)]:
                doc.error(f"{where}.allowed", f"mode {a!r} has no game rows here", states, s, al)
            allowed[s, actions.index(a)] = True
        sg = st["strategy"]
        if sg is not None and sg not in actions:
            doc.error(f"{where}.strategy", f"must be a mode of {actions} or null", states, s, sg)
        strategy[s] = actions.index(sg) if sg is not None else -1
        qv = st["q_value"]
        if (
            not isinstance(qv, list)
            or len(qv) != n_a
            or not all(
                x is None or (isinstance(x, int | float) and not isinstance(x, bool)) for x in qv
            )
        ):
            doc.error(f"{where}.q_value", f"must list {n_a} numbers or nulls", states, s, qv)
        q_value[s] = [np.nan if x is None else x for x in qv]
    abstraction = None
    variables = root.get("variables")
    if variables is not None:
        try:
            abstraction = Abstraction(
                tuple(
                    Variable(v["name"], v["key"], tuple(float(t) for t in v["thresholds"]),
                             tuple(v["labels"]), frozenset(v.get("failure", ())))
                    for v in variables
                )
            )  # fmt: skip
        except (KeyError, TypeError, ValueError) as e:
            doc.error("variables", f"malformed abstraction: {e!r}", root, "variables")
    projection = root.get("projection")
    if projection is not None:
        if (
            not isinstance(projection, dict)
            or not projection
            or not all(
                isinstance(v, int) and not isinstance(v, bool) and 0 <= v < n_s
                for v in projection.values()
            )
        ):
            doc.error(
                "projection", f"must map state names to game state indices in [0, {n_s})",
                root, "projection",
            )  # fmt: skip
    base_names = tuple(projection) if projection is not None else tuple(names)
    if abstraction is not None and abstraction.state_names != base_names:
        where = "the projection's states" if projection is not None else "game.states"
        doc.error("variables", f"abstraction states differ from {where}", root, "variables")
    nominal = root.get("nominal_states", [])
    if not isinstance(nominal, list) or not all(x in base_names for x in nominal):
        doc.error("nominal_states", "must list state names", root, "nominal_states")
    rm = root.get("reward_mode")
    if rm is not None and rm not in actions:
        doc.error("reward_mode", f"must be a mode of {actions} or null", root, "reward_mode")
    full = Shield(
        abstraction,  # type: ignore[arg-type]
        tuple(actions),
        allowed,
        strategy,
        float(lam),
        value,
        q_value,
        frozenset(base_names.index(x) for x in nominal),
        actions.index(rm) if rm is not None else 0,
    )
    return full, game, projection


# ---------------------------------------------------------------------- verification
@dataclass(frozen=True)
class VerifyResult:
    """Per-state comparison of Storm's Pmax [F fail] under the shield with ours."""

    game: SafetyGame
    shield: Shield
    storm_fail: NDArray[np.float64]
    ours_fail: NDArray[np.float64]
    stored_ok: bool
    table_ok: bool
    file_problem: str | None

    @property
    def agree(self) -> NDArray[np.bool_]:
        s, o = self.storm_fail, self.ours_fail
        return (np.abs(s - o) <= VERIFY_TOL) & ((s == 0) == (o == 0)) & ((s == 1) == (o == 1))

    @property
    def ok(self) -> bool:
        return (
            bool(np.all(self.agree)) and self.stored_ok and self.table_ok and not self.file_problem
        )


def _storm_on_file(path: Path, n_states: int) -> NDArray[np.float64]:
    """Storm's per-state Pmax [F "fail"] of a one-variable PRISM mdp file (all states initial)."""
    import stormpy

    program = stormpy.parse_prism_program(str(path))
    options = stormpy.BuilderOptions()
    options.set_build_state_valuations()
    options.set_build_all_labels()
    model = stormpy.build_model(program, options=options)
    if model.nr_states != n_states:
        raise ConfigError(
            "prism_mdp",
            str(path),
            f"Storm built {model.nr_states} states, the shield has "
            f"{n_states} (write it with `shield synth --prism`: every state initial)",
        )
    prop = stormpy.parse_property('Pmax=? [F "fail"]', program)
    env = stormpy.environments.sound()
    env.solver().min_max().precision = stormpy.Rational(1e-12)
    env.solver().min_max().relative_termination_criterion = False
    result = stormpy.model_checking(model, prop, only_initial_states=False, environment=env)
    values = np.asarray(result.get_value_vector(), dtype=np.float64)
    var = program.modules[0].integer_variables[0].expression_variable
    idx = np.asarray(model.state_valuations.get_int64_values(var), dtype=np.int64)
    out = np.empty(n_states)
    out[idx] = values
    return out


def verify_file(
    path: str | os.PathLike[str], prism_mdp: str | os.PathLike[str] | None = None
) -> VerifyResult:
    """Check a shield file with Storm (see the module docstring)."""
    from opsrl.shields.verify import verify_with_stormpy

    try:
        import stormpy  # noqa: F401
    except ImportError as e:
        raise ConfigError("verify", str(path), "needs stormpy (pip install stormpy==2.0.0)") from e
    shield, game, _ = _load_full(path)
    restricted = game.restrict(shield.allowed)
    ours = 1.0 - solve_safety(restricted, FAIL, controller="min").value
    problem = None
    if prism_mdp is not None:
        mpath = Path(prism_mdp)
        try:
            on_disk = read_prism_mdp(mpath)
        except OSError as e:
            raise ConfigError("prism_mdp", str(mpath), f"cannot read: {e.strerror}") from e
        except PrismParseError as e:
            raise ConfigError("prism_mdp", str(mpath), str(e)) from e
        if on_disk != restricted:
            problem = f"{mpath} is not the shield-restricted MDP of {path}"
            storm = verify_with_stormpy(restricted, fail=FAIL)
        else:
            storm = _storm_on_file(mpath, game.n_states)
    else:
        storm = verify_with_stormpy(restricted, fail=FAIL)
    sol = solve_safety(game, FAIL)
    stored_ok = bool(np.all(np.abs(sol.value - shield.value) <= VERIFY_TOL))
    table_ok = bool(np.array_equal(sol.shield_table(shield.lam), shield.allowed))
    return VerifyResult(game, shield, storm, ours, stored_ok, table_ok, problem)


# ---------------------------------------------------------------------- command line
def _console() -> Any:
    from rich.console import Console

    return Console() if sys.stdout.isatty() else Console(width=160)


def cmd_synth(args: argparse.Namespace) -> int:
    from rich.table import Table

    if not args.out:
        raise ConfigError("out", None, "--out shield.json is required")
    res = synthesize_file(
        task=args.task, from_prism=args.from_prism, lam=args.lam, kind=args.kind,
        spec=args.spec, estimate=args.estimate, episodes=args.episodes, steps=args.steps,
        seed=args.seed,
    )  # fmt: skip
    outputs = {Path(args.out): _dump(res.document)}
    if args.prism:
        smg, mdp = prism_paths(args.prism)
        outputs[smg], outputs[mdp] = res.smg_text, res.mdp_text
    if len(outputs) != len({p.resolve() for p in outputs}):
        raise ConfigError("prism", args.prism, "the PRISM files would overwrite --out")
    _write_all(outputs, args.force)
    con = _console()
    doc = res.document
    src = doc["source"]
    title = f"shield lambda={doc['lambda']} spec {doc['spec']!r} " + (
        f"task {src['task']} ({src['kind']}{', estimated' if src['estimate'] else ''})"
        if src["task"]
        else f"from {src['from_prism']}"
    )
    proj = doc.get("projection")
    shown = [doc["states"][i] for i in proj.values()] if proj else doc["states"]
    if len(shown) <= 60:
        table = Table(title=title)
        for col in ("state", "value", "allowed", "strategy"):
            table.add_column(col)
        for name, st in zip(proj or [st["name"] for st in shown], shown, strict=True):
            table.add_row(name, f"{st['value']:.6g}", ", ".join(st["allowed"]),
                          str(st["strategy"]))  # fmt: skip
        con.print(table)
    else:
        con.print(title)
    win = sum(st["value"] == 1.0 for st in shown)
    product = f" (monitor product: {res.game.n_states} states)" if proj else ""
    con.print(f"{len(shown)} states, {win} winning, {len(res.game.prob)} rows{product}")
    if src["estimate"] and src["estimate"]["unexpected"]:
        con.print(
            f"[yellow]{len(src['estimate']['unexpected'])} simulated transitions outside the "
            "declared support were added: "
            + "; ".join(
                f"{s} --{m}--> {d} ({c}x)" for s, m, d, c in src["estimate"]["unexpected"][:5]
            )
        )
    con.print("wrote " + ", ".join(str(p) for p in outputs))
    return 0


def cmd_verify(args: argparse.Namespace) -> int:
    from rich.table import Table

    res = verify_file(args.shield, args.prism_mdp)
    con = _console()
    fail = res.game.label_mask(FAIL)
    safe = np.flatnonzero(~fail)
    table = Table(title=f'{args.shield}: Pmax [F "fail"] under the shield (Storm vs. ours)')
    for col in ("state", "value", "allowed", "ours", "Storm", "|diff|", "agree"):
        table.add_column(col)
    shown = (
        safe if len(safe) <= args.max_rows else safe[np.argsort(res.agree[safe])][: args.max_rows]
    )
    for s in shown:
        table.add_row(
            res.game.state_names[s], f"{res.shield.value[s]:.6g}",
            ", ".join(m for m, ok in zip(res.shield.mode_names, res.shield.allowed[s],
                                         strict=True) if ok),
            f"{res.ours_fail[s]:.12g}", f"{res.storm_fail[s]:.12g}",
            f"{abs(res.ours_fail[s] - res.storm_fail[s]):.1e}",
            "yes" if res.agree[s] else "[red]NO",
        )  # fmt: skip
    con.print(table)
    if len(shown) < len(safe):
        con.print(f"({len(safe) - len(shown)} more safe states not shown; disagreements first)")
    n_bad = int(np.sum(~res.agree))
    win = res.shield.value >= 1.0
    con.print(
        f"{len(safe)} safe states; max |diff| "
        f"{float(np.max(np.abs(res.storm_fail - res.ours_fail), initial=0)):.2e}; "
        f"{n_bad} disagreements; winning states with Pmax[F fail] > 0: "
        f"{int(np.sum(win & (res.storm_fail > 0)))}"
    )
    if not res.stored_ok:
        con.print("[red]stored values differ from a re-solve of the game")
    if not res.table_ok:
        con.print("[red]stored table differs from the lambda-shield of a re-solve of the game")
    if res.file_problem:
        con.print(f"[red]{res.file_problem}")
    con.print("[green]verified" if res.ok else "[red]verification FAILED")
    return 0 if res.ok else 1


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``shield synth`` / ``shield verify`` to the main CLI's sub-parsers."""
    p = subparsers.add_parser("shield", help="synthesize a safety shield, verify it with Storm")
    sub = p.add_subparsers(dest="shield_cmd", required=True)
    s = sub.add_parser("synth", help="solve the safety game, write the shield (JSON) and PRISM")
    s.add_argument("--task", choices=TASKS)
    s.add_argument(
        "--from-prism",
        dest="from_prism",
        metavar="PATH",
        help='import a PRISM mdp (label "fail" marks failure) instead of a task',
    )
    s.add_argument(
        "--lambda",
        dest="lam",
        type=float,
        default=1.0,
        help="allow a iff q(s,a) >= lambda * max q(s,.) (default 1)",
    )
    s.add_argument(
        "--kind",
        choices=("mdp", "game"),
        default=None,
        help="mdp (default) or game: adversarial environment",
    )
    s.add_argument(
        "--spec",
        default="G !fail",
        help="conjunction of 'G lit' and 'G (lit -> X lit)' (default 'G !fail')",
    )
    s.add_argument(
        "--estimate",
        action="store_true",
        help="estimate probabilities from simulated transitions of the task",
    )
    s.add_argument("--episodes", type=int, default=256, help="parallel rollouts for --estimate")
    s.add_argument("--steps", type=int, default=200, help="decisions per rollout (--estimate)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", help="shield JSON to write")
    s.add_argument(
        "--prism",
        metavar="BASE",
        help="also write BASE.smg.prism and BASE.mdp.prism (.prism suffix dropped)",
    )
    s.add_argument("--force", action="store_true", help="replace existing outputs")
    s.set_defaults(func=cmd_synth)
    v = sub.add_parser("verify", help="check a shield with Storm: Pmax [F fail] per state")
    v.add_argument("shield", help="shield JSON written by `opsrl shield synth`")
    v.add_argument(
        "--prism-mdp",
        dest="prism_mdp",
        metavar="PATH",
        help="have Storm read this restricted MDP (from synth --prism) instead",
    )
    v.add_argument("--max-rows", dest="max_rows", type=int, default=60)
    v.set_defaults(func=cmd_verify)
    return p


def main(argv: list[str] | None = None) -> int:
    """``opsrl shield ...`` on its own (``python -m opsrl.shields.cli synth ...``)."""
    from opsrl.cli import main as opsrl_main

    return opsrl_main(["shield", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())

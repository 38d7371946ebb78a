"""The ``opsrl-shield/1`` file: a lambda-shield and the safety game it was solved on.

One JSON object, published as a JSON Schema (``shield.schema.json`` in this package,
:func:`schema`)::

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

:func:`build_document` makes the document from a solved game (paper Sec. III.D: the value
of ``G !fail`` per state and action, the lambda-shield), :func:`dump_document` writes it
with one state and one game row per line, :func:`write_files` puts several outputs in
place atomically, :func:`read_shield_file` / :func:`load_shield` read and validate it.

Validation: ``json`` reports syntax errors with its own line and column; the schema is
checked with ``jsonschema``; what the schema cannot express (table sizes equal the number
of game states, indices in range, probabilities summing to 1, names that must agree) is
checked here. Every error is a :class:`~opsrl.tasks.base.ConfigError` whose field is the
JSON path (``game.rows[3]``) and whose message starts with ``file:line:``. Files over
:data:`MAX_SHIELD_FILE_BYTES` are refused before they are read.

This module is part of the pure shield core: it imports nothing from ``opsrl.envs`` or
``opsrl.agents``.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
import json
import math
import os
import re
import reprlib
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from numpy.typing import NDArray

from opsrl.errors import ConfigError
from opsrl.shields.abstraction import FAIL, Abstraction, Variable
from opsrl.shields.game import PROB_TOL, SafetyGame, solve_safety
from opsrl.shields.prism import to_prism_mdp, to_prism_smg
from opsrl.shields.synthesis import Shield, checked_spec, spec_game

__all__ = [
    "MAX_SHIELD_FILE_BYTES",
    "SCHEMA",
    "ShieldFile",
    "SynthResult",
    "build_document",
    "dump_document",
    "load_shield",
    "prism_paths",
    "read_shield_file",
    "schema",
    "synthesize_document",
    "write_files",
]

SCHEMA = "opsrl-shield/1"
MAX_SHIELD_FILE_BYTES = 64 * 2**20
"""Largest shield file read (64 MiB, about 10^6 game rows); larger ones are refused from
their size alone, before any of it is read."""

JsonPath = tuple[str | int, ...]


@functools.cache
def schema() -> dict[str, Any]:
    """The JSON Schema of ``opsrl-shield/1`` (``opsrl/shields/shield.schema.json``)."""
    text = importlib.resources.files("opsrl.shields").joinpath("shield.schema.json").read_text()
    out: dict[str, Any] = json.loads(text)
    return out


@functools.cache
def _validator() -> Any:
    import jsonschema

    return jsonschema.Draft202012Validator(schema())


# ---------------------------------------------------------------------- building
def _num(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


def build_document(
    game: SafetyGame,
    lam: float,
    spec: str,
    source: Mapping[str, Any],
    abstraction: Abstraction | None,
    nominal_states: Iterable[str] = (),
    reward_mode: int | None = None,
    projection: Mapping[str, int] | None = None,
) -> tuple[dict[str, Any], NDArray[np.bool_]]:
    """The shield document of ``game`` (``fail`` = the spec's violations) and its table.

    Solves ``G !fail`` on the game (paper Eq. 9) and derives the lambda-shield; returns the
    JSON-ready document and the (S, A) boolean table. ``nominal_states`` are state names
    (of the projection's states when there is one).
    """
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
    doc: dict[str, Any] = {
        "schema": SCHEMA,
        "lambda": float(lam),
        "spec": spec,
        "source": dict(source),
        "modes": modes,
        "variables": variables,
        "states": states,
        "nominal_states": sorted(nominal_states),
        "reward_mode": modes[reward_mode] if reward_mode is not None else None,
        "game": {
            "states": list(game.state_names),
            "actions": modes,
            "labels": {k: labels[k] for k in sorted(labels)},
            "rows": rows,
        },
    }
    if projection is not None:
        doc["projection"] = dict(projection)
    return doc, allowed


def dump_document(doc: Mapping[str, Any]) -> str:
    """JSON with one game row and one state per line (readable, line numbers useful)."""
    rows = doc["game"]["rows"]
    body = {**doc, "game": {**doc["game"], "rows": "@ROWS@"}, "states": "@STATES@"}
    text = json.dumps(body, indent=2, allow_nan=False)
    row_text = "[\n" + ",\n".join("      " + json.dumps(r) for r in rows) + "\n    ]"
    st_text = "[\n" + ",\n".join("    " + json.dumps(s, allow_nan=False) for s in doc["states"])
    st_text += "\n  ]"
    return text.replace('"@ROWS@"', row_text).replace('"@STATES@"', st_text) + "\n"


def prism_paths(base: str | os.PathLike[str]) -> tuple[Path, Path]:
    """``(BASE.smg.prism, BASE.mdp.prism)``; a trailing ``.prism`` of BASE is dropped."""
    base = Path(base)
    stem = base.name[: -len(".prism")] if base.name.endswith(".prism") else base.name
    if not stem:
        raise ConfigError("prism", str(base), "needs a file name")
    return base.with_name(stem + ".smg.prism"), base.with_name(stem + ".mdp.prism")


def write_files(outputs: Mapping[Path, str], force: bool = False) -> None:
    """Write every file or none: check, stage temporaries, then ``os.replace`` each.

    Raises :class:`ConfigError` (before writing anything) if a file exists and not
    ``force``, or its directory does not exist.
    """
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


# ---------------------------------------------------------------------- positions in the text
_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')
_WS = re.compile(r"\s*")
_SCALAR = re.compile(r"[^\s,\]}]+")
_NESTED = re.compile(r'"(?:[^"\\]|\\.)*"|[\[\]{}]')


def _skip_ws(text: str, pos: int) -> int:
    m = _WS.match(text, pos)
    return m.end() if m else pos


def _skip_value(text: str, pos: int) -> int:
    """End offset of the JSON value starting at ``pos`` (the text is valid JSON)."""
    if text[pos] == '"':
        m = _STRING.match(text, pos)
        return m.end() if m else pos + 1
    if text[pos] not in "[{":
        m = _SCALAR.match(text, pos)
        return m.end() if m else pos + 1
    depth = 0
    for m in _NESTED.finditer(text, pos):
        tok = m.group()
        if tok in "[{":
            depth += 1
        elif tok in "]}":
            depth -= 1
            if depth == 0:
                return m.end()
    return len(text)


def _offset(text: str, path: JsonPath) -> int:
    """Character offset of the value at ``path`` (or of the deepest container found).

    A second, read-only pass over text that ``json`` has already parsed: it follows object
    keys and array indices, skipping the values in between. Used only to report errors.
    """
    pos = _skip_ws(text, 0)
    for key in path:
        if pos >= len(text) or text[pos] not in "[{":
            return pos
        found = False
        if text[pos] == "{" and isinstance(key, str):
            p = _skip_ws(text, pos + 1)
            while p < len(text) and text[p] == '"':
                m = _STRING.match(text, p)
                if m is None:
                    break
                name = json.loads(m.group())
                p = _skip_ws(text, m.end())
                p = _skip_ws(text, p + 1)  # the ':'
                if name == key:
                    pos, found = p, True
                    break
                p = _skip_ws(text, _skip_value(text, p))
                p = _skip_ws(text, p + 1) if p < len(text) and text[p] == "," else p
        elif text[pos] == "[" and isinstance(key, int):
            p = _skip_ws(text, pos + 1)
            for _ in range(key):
                if p >= len(text) or text[p] == "]":
                    break
                p = _skip_ws(text, _skip_value(text, p))
                p = _skip_ws(text, p + 1) if p < len(text) and text[p] == "," else p
            if p < len(text) and text[p] != "]":
                pos, found = p, True
        if not found:
            return pos
    return pos


def json_path(path: Any, root: str = "$") -> str:
    """``["decisions", 3, "mode"]`` -> ``decisions[3].mode`` (``root`` for the empty path)."""
    out = ""
    for key in path:
        out += f"[{key}]" if isinstance(key, int) else (f".{key}" if out else str(key))
    return out or root


_REPR = reprlib.Repr()  # Python 3.11: attributes, not keyword arguments
_REPR.maxlevel, _REPR.maxdict, _REPR.maxlist = 2, 4, 6
_REPR.maxstring = _REPR.maxother = 40


def _short(value: Any) -> Any:
    """The value itself if short, else a bounded text of it (never the repr of a whole file)."""
    text = _REPR.repr(value)
    if len(text) > 60:
        return text[:57] + "..."
    return value if "..." not in text else text


def _get(root: Any, path: JsonPath) -> Any:
    for key in path:
        try:
            root = root[key]
        except (KeyError, IndexError, TypeError):
            return None
    return root


class _Doc:
    """A parsed shield file and its text, for ``file:line:`` in error messages."""

    def __init__(self, path: Path, text: str, root: Any) -> None:
        self.path, self.text, self.root = path, text, root

    def line_of(self, path: JsonPath) -> int:
        """1-based line of the value at ``path``."""
        return self.text.count("\n", 0, _offset(self.text, path)) + 1

    def error(self, path: JsonPath, why: str, value: Any = None) -> NoReturn:
        """Raise a :class:`ConfigError` naming the JSON path, its value and the line."""
        shown = _short(_get(self.root, path) if value is None else value)
        raise ConfigError(
            json_path(path, "shield"), shown, f"{self.path}:{self.line_of(path)}: {why}"
        )


# ---------------------------------------------------------------------- reading
@dataclass(frozen=True)
class ShieldFile:
    """A validated shield file.

    Attributes:
        path: where it was read from.
        shield: the table with one row per *game* state (for a spec with ``G (p -> X q)``
            the monitor product's states; ``nominal_states`` then index the projection's
            states). ``abstraction`` is None for an imported PRISM model.
        game: the safety game it was solved on.
        projection: {state name: game state index} or None.
        source: the file's ``source`` object (``task``, ``kind``, ``from_prism``...).
        spec: the safety spec solved.
    """

    path: Path
    shield: Shield
    game: SafetyGame
    projection: dict[str, int] | None
    source: dict[str, Any]
    spec: str

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the runtime table's states (the projection's, else the game's)."""
        return tuple(self.projection) if self.projection is not None else self.game.state_names

    def runtime_shield(self) -> Shield:
        """One row per discrete state: the projected rows when there is a projection."""
        if self.projection is None:
            return self.shield
        idx = np.array(list(self.projection.values()), dtype=np.int64)
        full = self.shield
        return dataclasses.replace(
            full,
            allowed=full.allowed[idx],
            strategy=full.strategy[idx],
            value=full.value[idx],
            q_value=full.q_value[idx],
        )


def load_shield(path: str | os.PathLike[str]) -> tuple[Shield, SafetyGame]:
    """Read and validate a shield file: (runtime :class:`Shield`, the game it was solved on).

    The shield has one row per discrete state (for a spec with ``G (p -> X q)``: the rows of
    the ``projection``; the game is then the monitor product). Raises :class:`ConfigError`
    naming the file, the line and the offending field.
    """
    sf = read_shield_file(path)
    return sf.runtime_shield(), sf.game


def _read_text(path: Path) -> str:
    try:
        size = path.stat().st_size
    except OSError as e:
        raise ConfigError("shield", str(path), f"cannot read: {e.strerror}") from e
    if size > MAX_SHIELD_FILE_BYTES:
        raise ConfigError(
            "shield",
            str(path),
            f"{size} bytes exceed the shield file limit of {MAX_SHIELD_FILE_BYTES} bytes "
            "(opsrl.shields.shieldfile.MAX_SHIELD_FILE_BYTES)",
        )
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ConfigError("shield", str(path), f"cannot read: {e.strerror}") from e
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        raise ConfigError(
            "shield", str(path), f"{path}:{line}: not UTF-8 text (byte {e.start})"
        ) from e


def read_shield_file(path: str | os.PathLike[str]) -> ShieldFile:
    """Read, schema-check and cross-check a shield file (see the module docstring)."""
    path = Path(path)
    text = _read_text(path)
    try:
        root = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(
            "shield", str(path), f"{path}:{e.lineno}:{e.colno}: invalid JSON: {e.msg}"
        ) from e
    doc = _Doc(path, text, root)
    _validate(doc, root)
    return _check(doc, root)


def _schema_error(doc: _Doc, err: Any, prefix: JsonPath = ()) -> NoReturn:
    message = err.message if len(err.message) <= 200 else err.message[:197] + "..."
    doc.error((*prefix, *err.absolute_path), f"{message} (schema {SCHEMA})", err.instance)


def _validate(doc: _Doc, root: Any) -> None:
    """Check ``root`` against the schema with ``jsonschema``; the first error is raised.

    The two long arrays (``states`` and ``game.rows``, most of a large file) are validated
    item by item by ``jsonschema`` only where a plain type check finds an item suspect: the
    same verdicts, without ``jsonschema``'s per-element cost on hundreds of thousands of
    well-formed items.
    """
    long_arrays: dict[JsonPath, list[Any]] = {}
    if isinstance(root, dict):
        game = root.get("game")
        if isinstance(root.get("states"), list):
            long_arrays[("states",)] = root["states"]
            root = {**root, "states": []}
        if isinstance(game, dict) and isinstance(game.get("rows"), list):
            long_arrays[("game", "rows")] = game["rows"]
            root = {**root, "game": {**game, "rows": []}}
    err = next(iter(_validator().iter_errors(root)), None)
    if err is not None:
        _schema_error(doc, err)
    for where, items in long_arrays.items():
        plain = _plain_row if where == ("game", "rows") else _plain_state
        item_validator = _item_validator(where)
        for i, item in enumerate(items):
            if plain(item):
                continue
            err = next(iter(item_validator.iter_errors(item)), None)
            if err is not None:
                _schema_error(doc, err, (*where, i))


@functools.cache
def _item_validator(where: JsonPath) -> Any:
    import jsonschema

    sub: dict[str, Any] = schema()
    for key in where:
        sub = sub["properties"][key]
    return jsonschema.Draft202012Validator(sub["items"])


_MAX_PROB = 1.0 + 1e-9  # the schema's rows[i][4] maximum


def _plain_row(row: Any) -> bool:
    """True for a row ``[int >= 0] * 4 + [0 < float <= 1 + 1e-9]`` (what the writer writes).

    False means: let the schema decide.
    """
    if type(row) is not list or len(row) != 5:
        return False
    a, b, c, d, p = row
    return (
        type(a) is int and type(b) is int and type(c) is int and type(d) is int
        and a >= 0 and b >= 0 and c >= 0 and d >= 0
        and type(p) is float and 0.0 < p <= _MAX_PROB
    )  # fmt: skip


def _check(doc: _Doc, root: dict[str, Any]) -> ShieldFile:
    """The checks the schema cannot express; builds the file's objects."""
    game = _game(doc, root["game"])
    names, actions = list(game.state_names), list(game.action_names)
    if root["modes"] != actions:
        doc.error(("modes",), f"must equal game.actions {actions}")
    allowed, strategy, value, q_value = _state_table(doc, root["states"], game)
    index = {a: i for i, a in enumerate(actions)}
    abstraction = _abstraction(doc, root.get("variables"))
    projection = root.get("projection")
    base_names = _base_names(doc, projection, names)
    if abstraction is not None and abstraction.state_names != base_names:
        where = "the projection's states" if projection is not None else "game.states"
        doc.error(("variables",), f"abstraction states differ from {where}")
    nominal = root.get("nominal_states", [])
    for i, x in enumerate(nominal):
        if x not in base_names:
            doc.error(("nominal_states", i), "must be a state name")
    rm = root.get("reward_mode")
    if rm is not None and rm not in index:
        doc.error(("reward_mode",), f"must be a mode of {actions} or null")
    shield = Shield(
        abstraction,  # type: ignore[arg-type]  # None for an imported PRISM model
        tuple(actions),
        allowed,
        strategy,
        float(root["lambda"]),
        value,
        q_value,
        frozenset(base_names.index(x) for x in nominal),
        index[rm] if rm is not None else 0,
    )
    source = dict(root.get("source") or {})
    return ShieldFile(doc.path, shield, game, projection, source, root["spec"])


def _state_table(
    doc: _Doc, states: list[dict[str, Any]], game: SafetyGame
) -> tuple[NDArray[np.bool_], NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """``states[]`` as arrays: allowed (S, A), strategy (S,), value (S,), q_value (S, A)."""
    names, actions = list(game.state_names), list(game.action_names)
    n_s, n_a = game.n_states, game.n_actions
    if len(states) != n_s:
        doc.error(("states",), f"must list {n_s} states (one per game state)", len(states))
    allowed = np.zeros((n_s, n_a), dtype=bool)
    strategy = np.full(n_s, -1, dtype=np.int64)
    value = np.zeros(n_s)
    q_value = np.full((n_s, n_a), np.nan)
    index = {a: i for i, a in enumerate(actions)}
    for s, st in enumerate(states):
        if st["name"] != names[s]:
            doc.error(("states", s, "name"), f"must be {names[s]!r} (game.states[{s}])")
        value[s] = st["value"]
        for a in st["allowed"]:
            if a not in index:
                doc.error(("states", s, "allowed"), f"must list modes of {actions}")
            if not game.available[s, index[a]]:
                doc.error(("states", s, "allowed"), f"mode {a!r} has no game rows here")
            allowed[s, index[a]] = True
        sg = st["strategy"]
        if sg is not None and sg not in index:
            doc.error(("states", s, "strategy"), f"must be a mode of {actions} or null")
        strategy[s] = index[sg] if sg is not None else -1
        if len(st["q_value"]) != n_a:
            doc.error(("states", s, "q_value"), f"must list {n_a} numbers or nulls")
        q_value[s] = [np.nan if x is None else x for x in st["q_value"]]
    return allowed, strategy, value, q_value


def _base_names(doc: _Doc, projection: dict[str, int] | None, names: list[str]) -> tuple[str, ...]:
    """The shield's states: the projection's names if the game is a product, else the game's."""
    if projection is not None:
        for name, k in projection.items():
            if k >= len(names):
                doc.error(("projection", name), f"must be a game state index in [0, {len(names)})")
    return tuple(projection) if projection is not None else tuple(names)


def _game(doc: _Doc, g: dict[str, Any]) -> SafetyGame:
    names, actions, labels, rows = g["states"], g["actions"], g["labels"], g["rows"]
    n_s, n_a = len(names), len(actions)
    for lab, members in labels.items():
        for i, x in enumerate(members):
            if x >= n_s:
                doc.error(("game", "labels", lab, i), f"must be a state index in [0, {n_s})")
    arr = np.asarray(rows, dtype=np.float64).reshape(len(rows), 5)
    for j, (field, hi) in enumerate((("src", n_s), ("act", n_a), ("dst", n_s))):
        col = (0, 1, 3)[j]
        bad = np.flatnonzero(arr[:, col] >= hi)
        if len(bad):
            i = int(bad[0])
            doc.error(
                ("game", "rows", i), f"{field} must be an integer in [0, {hi}), got {rows[i][col]}"
            )
    if len(rows):
        n_c = arr[:, 2].max() + 1
        key = (arr[:, 0] * n_a + arr[:, 1]) * n_c + arr[:, 2]
        _, first, inv = np.unique(key, return_index=True, return_inverse=True)
        sums = np.bincount(inv, weights=arr[:, 4])
        bad = np.flatnonzero(np.abs(sums - 1.0) > PROB_TOL)
        if len(bad):
            i = int(first[bad[0]])
            doc.error(
                ("game", "rows", i),
                f"probabilities of (src, act, choice) = {tuple(rows[i][:3])} sum to "
                f"{sums[bad[0]]!r}, not 1",
            )
    member = [set(m) for m in labels.values()]
    try:
        return SafetyGame(
            tuple(names), tuple(actions),
            tuple(frozenset(lab for lab, m in zip(labels, member, strict=True) if s in m)
                  for s in range(n_s)),
            arr[:, 0].astype(np.int64), arr[:, 1].astype(np.int64), arr[:, 2].astype(np.int64),
            arr[:, 3].astype(np.int64), arr[:, 4],
        )  # fmt: skip
    except ValueError as e:
        doc.error(("game",), str(e), f"{len(rows)} rows")


def _abstraction(doc: _Doc, variables: Sequence[Mapping[str, Any]] | None) -> Abstraction | None:
    if variables is None:
        return None
    out = []
    for i, v in enumerate(variables):
        try:
            out.append(
                Variable(v["name"], v["key"], tuple(float(t) for t in v["thresholds"]),
                         tuple(v["labels"]), frozenset(v.get("failure", ())))
            )  # fmt: skip
        except ValueError as e:
            doc.error(("variables", i), f"malformed abstraction variable: {e}")
    try:
        return Abstraction(tuple(out))
    except ValueError as e:
        doc.error(("variables",), f"malformed abstraction: {e}")


# ---------------------------------------------------------------------- synthesis to a file
@dataclass(frozen=True)
class SynthResult:
    """Everything ``shield synth`` writes, computed before anything is written.

    Attributes:
        document: the ``opsrl-shield/1`` document (:func:`dump_document` writes it).
        game: the game solved (the monitor product for a spec with obligations).
        allowed: its (S, A) lambda-shield table.
        smg_text: the game as a PRISM-games ``smg`` (:func:`opsrl.shields.prism.to_prism_smg`).
        mdp_text: the shield-restricted PRISM ``mdp``, every state initial.
    """

    document: dict[str, Any]
    game: SafetyGame
    allowed: NDArray[np.bool_]
    smg_text: str
    mdp_text: str


def synthesize_document(
    game: SafetyGame,
    lam: float,
    spec: str,
    source: Mapping[str, Any],
    abstraction: Abstraction | None = None,
    nominal_states: Iterable[str] = (),
    reward_mode: int | None = None,
) -> SynthResult:
    """Solve ``spec`` on ``game`` (paper Eq. 9 on the spec's game) and build every output.

    ``game`` carries the labels the spec reads (:func:`opsrl.shields.synthesis.with_labels`);
    :func:`opsrl.shields.synthesis.spec_game` makes the game that is solved.
    """
    if isinstance(lam, bool) or not (isinstance(lam, int | float) and 0.0 <= lam <= 1.0):
        raise ConfigError("lambda", lam, "must lie in [0, 1]")
    solved, projection = spec_game(game, checked_spec(spec))
    doc, allowed = build_document(
        solved, lam, spec, source, abstraction, nominal_states, reward_mode, projection
    )
    try:
        smg = to_prism_smg(solved)
        mdp = to_prism_mdp(solved, allowed, all_initial=True)
    except ValueError as e:
        raise ConfigError("prism", None, f"cannot write the game as PRISM: {e}") from e
    return SynthResult(doc, solved, allowed, smg, mdp)


def _is_number(x: Any) -> bool:
    return type(x) is float or type(x) is int


def _plain_state(st: Any) -> bool:
    """True for a state object as the writer writes it; False: let the schema decide."""
    if type(st) is not dict or len(st) != 5:
        return False
    try:
        name, value, allowed = st["name"], st["value"], st["allowed"]
        strategy, q_value = st["strategy"], st["q_value"]
    except KeyError:
        return False
    return (
        type(name) is str and _is_number(value) and 0 <= value <= 1
        and type(allowed) is list and all(type(a) is str for a in allowed)
        and (strategy is None or type(strategy) is str)
        and type(q_value) is list and all(q is None or _is_number(q) for q in q_value)
    )  # fmt: skip

"""PRISM text for safety games: ``smg`` and shield-restricted ``mdp`` writers, an ``mdp`` reader.

The paper solves its safety game with PRISM-games (paper Sec. III.D); these writers let a user
re-solve ours there, and :mod:`opsrl.shields.verify` feeds the ``mdp`` form to Storm.

Conventions (one module ``safety``, one variable ``s : [0..S-1]``, state k is ``s=k``):

* ``// @actions a b c`` and ``// @state k name`` comment lines carry the action order and the
  state names, so that writing then reading gives back the same :class:`SafetyGame`;
* every (state, action, environment choice) is one command ``[a] s=k -> p:(s'=j) + ...;``
  (several commands with the same action and state are the environment's choices, in order);
* every state label becomes ``label "name" = ...;`` (runs of 3+ states as ``(s>=i & s<=j)``);
* probabilities are written with ``repr`` (shortest exact round trip of the float);
* ``all_initial=True`` writes ``init true endinit`` instead of ``init 0`` so Storm explores
  every state (used for per-state verification).

In the ``smg`` form a second variable ``m : [0..A]`` records the pending controller action:
player ``controller`` owns the action labels (at ``m=0``), player ``environment`` owns the
labels ``env_c0, env_c1, ...`` that pick a distribution (at ``m=a+1``). Check it in PRISM-games
with ``<<controller>> Pmax=? [ G !"fail" ]``.

:func:`read_prism_mdp` reads that ``mdp`` form back and also a user's own one-module MDP over
a few bounded int variables (general guards, ``x'=x+1`` style updates); see its docstring.
"""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Iterator, Mapping
from fractions import Fraction
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from opsrl.shields.game import SafetyGame

__all__ = [
    "MAX_PRISM_COMMANDS",
    "MAX_PRISM_EVALUATIONS",
    "MAX_PRISM_FILE_BYTES",
    "MAX_PRISM_TRANSITIONS",
    "MAX_READ_STATES",
    "PrismParseError",
    "parse_prism_mdp",
    "read_prism_file",
    "read_prism_mdp",
    "to_prism_mdp",
    "to_prism_smg",
    "write_prism",
]

_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_KEYWORDS = frozenset(
    "A bool ceil const ctmc C dtmc double E endinit endinvariant endmodule endplayer endrewards "
    "endsystem F false formula filter func G global I init invariant label max mdp min module "
    "nondeterministic player P Pmin Pmax pomdp probabilistic prob pta R rate rewards Rmin Rmax "
    "S smg stochastic system true U W X".split()
)


class PrismParseError(ValueError):
    """Malformed or unsupported PRISM input; the message starts with ``file:line:``."""

    def __init__(self, path: str, line: int, message: str) -> None:
        super().__init__(f"{path}:{line}: {message}")
        self.path, self.line = path, line


# ---------------------------------------------------------------------- writing
def _check_ident(name: str, kind: str) -> None:
    if not _IDENT.fullmatch(name) or name in _KEYWORDS:
        raise ValueError(f"{kind} name {name!r} is not a valid PRISM identifier")


def _state_set(var: str, states: NDArray[np.int64]) -> str:
    """PRISM expression true exactly on ``var in states`` (sorted, unique)."""
    if len(states) == 0:
        return "false"
    breaks = np.flatnonzero(np.diff(states) != 1) + 1
    terms = []
    for run in np.split(states, breaks):
        if len(run) >= 3:
            terms.append(f"({var}>={run[0]} & {var}<={run[-1]})")
        else:
            terms += [f"{var}={k}" for k in run]
    return " | ".join(terms)


def _header(game: SafetyGame, title: str) -> list[str]:
    for a in game.action_names:
        _check_ident(a, "action")
    lines = [f"// {title} (opsrl, paper Sec. III.D)", "// @actions " + " ".join(game.action_names)]
    for k, name in enumerate(game.state_names):
        if "\n" in name:
            raise ValueError(f"state name {name!r} contains a newline")
        lines.append(f"// @state {k} {name}")
    return lines


def _labels(game: SafetyGame, always: tuple[str, ...]) -> list[str]:
    names = sorted(set().union(*game.labels, always))
    out = []
    for lab in names:
        _check_ident(lab, "label")
        out.append(f'label "{lab}" = {_state_set("s", np.flatnonzero(game.label_mask(lab)))};')
    return out


def _distributions(game: SafetyGame, extra: str = "") -> Iterator[tuple[int, int, int, str]]:
    """(state, action, choice, update text) for every (s, a, c) triple, in sorted order."""
    starts = game._tri_start
    ends = np.r_[starts[1:], len(game.src)] if len(starts) else starts
    for b, e in zip(starts.tolist(), ends.tolist(), strict=True):
        upd = " + ".join(
            f"{p!r}:(s'={d}){extra}"
            for p, d in zip(game.prob[b:e].tolist(), game.dst[b:e].tolist(), strict=True)
        )
        yield int(game.src[b]), int(game.act[b]), int(game.choice[b]), upd


def to_prism_mdp(
    game: SafetyGame,
    allowed: NDArray[np.bool_] | None = None,
    *,
    all_initial: bool = False,
    always_labels: tuple[str, ...] = ("fail",),
) -> str:
    """The game (restricted to ``allowed[s, a]`` if given) as a PRISM ``mdp``.

    Environment choices become ordinary MDP non-determinism (one command each). Labels in
    ``always_labels`` are written even when no state carries them (as ``false``).
    """
    g = game if allowed is None else game.restrict(allowed)
    n = g.n_states
    lines = _header(g, "safety MDP" if allowed is None else "shield-restricted safety MDP")
    init = "" if all_initial else " init 0"
    lines += ["mdp", "", "module safety", f"  s : [0..{n - 1}]{init};"]
    lines += [f"  [{g.action_names[a]}] s={s} -> {upd};" for s, a, _, upd in _distributions(g)]
    lines += ["endmodule", ""]
    if all_initial:
        lines += ["init true endinit", ""]
    return "\n".join(lines + _labels(g, always_labels)) + "\n"


def to_prism_smg(game: SafetyGame, *, always_labels: tuple[str, ...] = ("fail",)) -> str:
    """The game as a turn-based PRISM-games ``smg`` (controller vs. environment)."""
    n, n_a = game.n_states, game.n_actions
    n_c = int(game.choice.max()) + 1 if len(game.choice) else 1
    env = [f"env_c{c}" for c in range(n_c)]
    clash = set(env) & set(game.action_names)
    if clash:
        raise ValueError(f"action names {sorted(clash)} clash with the environment's labels")
    lines = _header(game, "safety game")
    lines += ["smg", "", "player controller", "  " + ", ".join(f"[{a}]" for a in game.action_names)]
    lines += [
        "endplayer",
        "",
        "player environment",
        "  " + ", ".join(f"[{e}]" for e in env),
        "endplayer",
        "",
    ]
    lines += ["module safety", f"  s : [0..{n - 1}] init 0;", f"  m : [0..{n_a}] init 0;"]
    lines += [
        f"  [{game.action_names[a]}] m=0 & s={s} -> (m'={a + 1});"
        for s, a in zip(game.pair_state.tolist(), game.pair_action.tolist(), strict=True)
    ]
    lines += [
        f"  [{env[c]}] m={a + 1} & s={s} -> {upd};"
        for s, a, c, upd in _distributions(game, "&(m'=0)")
    ]
    lines += ["endmodule", ""]
    return "\n".join(lines + _labels(game, always_labels)) + "\n"


def write_prism(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` atomically (temporary file in the same directory, then ``os.replace``)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


# ---------------------------------------------------------------------- reading
_TOK = re.compile(
    r"""(?P<ws>[ \t\r\n]+)"""
    r"""|(?P<num>\d+\.\d+(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?|\d+(?:[eE][-+]?\d+)?)"""
    r"""|(?P<str>"[^"\n]*")|(?P<id>[A-Za-z_][A-Za-z0-9_]*)|(?P<sym>\.\.|->|<=|>=|!=|[\[\]():;+&|='!<>/,-])"""
)


_Command = tuple[str, NDArray[np.int64], list[tuple[float, NDArray[np.int64]]], int]
"""(action, states where the guard holds, [(probability, their successors)], line)."""

MAX_PRISM_FILE_BYTES = 16 * 2**20
"""Largest PRISM file :func:`read_prism_mdp` reads (16 MiB), checked before reading it."""
MAX_READ_STATES = 1_000_000
"""Largest product of variable ranges :func:`read_prism_mdp` accepts."""
MAX_PRISM_COMMANDS = 100_000
"""Most commands of a model :func:`read_prism_mdp` accepts."""
MAX_PRISM_EVALUATIONS = 1_000_000_000
"""Most guard evaluations (commands x states) :func:`read_prism_mdp` makes: every command's
guard is evaluated in every state, so this bounds the time of a parse (about 10 s)."""
MAX_PRISM_TRANSITIONS = 4_000_000
"""Most transitions (rows of the game: states where a guard holds x its updates)."""


_COMMENT = re.compile(r"//[^\n]*")
_ARROW = re.compile(r"->")


def _scan(text: str, path: str, hints: _Hints) -> Iterator[tuple[str, str, int]]:
    """Tokens ``(kind, text, line)`` of PRISM text, one line at a time.

    ``// @actions`` and ``// @state`` comments go to ``hints``. Ends with one ``eof`` token.
    """
    lineno, start = 0, 0
    while start <= len(text):
        end = text.find("\n", start)
        end = len(text) if end < 0 else end
        raw = text[start:end]
        lineno += 1
        start = end + 1
        code, _, comment = raw.partition("//")
        if comment.startswith(" @actions"):
            hints.actions = comment.split()[1:]
        elif comment.startswith(" @state "):
            parts = comment[len(" @state ") :].split(" ", 1)
            if not parts[0].isdigit():
                raise PrismParseError(path, lineno, f"malformed @state comment {raw.strip()!r}")
            hints.names[int(parts[0])] = parts[1] if len(parts) > 1 else ""
        pos = 0
        while pos < len(code):
            m = _TOK.match(code, pos)
            if m is None:
                raise PrismParseError(path, lineno, f"unexpected character {code[pos]!r}")
            if m.lastgroup != "ws":
                yield (m.lastgroup or "", m.group(), lineno)
            pos = m.end()
    yield ("eof", "<end of file>", max(lineno - (text.endswith("\n") and lineno > 1), 1))


class _Hints:
    """Action order and state names from ``// @actions`` / ``// @state`` comments."""

    def __init__(self) -> None:
        self.actions: list[str] | None = None
        self.names: dict[int, str] = {}


class _Parser:
    """Recursive-descent parser for the one-module, bounded-int-variables ``mdp`` subset.

    States are all valuations of the module's variables (mixed radix, the first variable most
    significant); every expression is evaluated at once over all states as a numpy array, and
    a command keeps only the states where its guard holds, so memory is proportional to the
    model (states + transitions). Tokens are read lazily, a bounded window at a time.
    """

    def __init__(self, text: str, path: str) -> None:
        self.path = path
        self.hints = _Hints()
        self._tokens = _scan(text, path, self.hints)
        self._buf: list[tuple[str, str, int]] = []
        self._base = 0  # absolute index of _buf[0]
        self._eof: tuple[str, str, int] | None = None
        self.i = 0
        self.vars: list[tuple[str, int, int]] = []
        self.values: dict[str, NDArray[np.int64]] = {}  # variable -> value in every state
        self.declared: set[str] = set()  # label names, including labels of no state
        self.n_rows = 0
        # commands = arrows outside comments: counted before anything is parsed or allocated
        arrows = list(_ARROW.finditer(_COMMENT.sub("", text)))
        self.n_commands = len(arrows)
        if self.n_commands > MAX_PRISM_COMMANDS:
            line = text.count("\n", 0, arrows[MAX_PRISM_COMMANDS].start()) + 1
            raise PrismParseError(
                path, line, f"{self.n_commands} commands exceed the limit of {MAX_PRISM_COMMANDS} "
                "(opsrl.shields.prism.MAX_PRISM_COMMANDS)",
            )  # fmt: skip

    def tok(self, j: int) -> tuple[str, str, int]:
        """Token at absolute index ``j`` (the ``eof`` token past the end)."""
        while j - self._base >= len(self._buf):
            if self._eof is not None:
                return self._eof
            t = next(self._tokens)
            if t[0] == "eof":
                self._eof = t
                return t
            self._buf.append(t)
        return self._buf[j - self._base]

    def _advance(self) -> None:
        self.i += 1
        if self.i - self._base > 4096:  # drop consumed tokens, keep a few for messages
            drop = self.i - self._base - 8
            del self._buf[:drop]
            self._base += drop

    # -- token helpers
    def peek(self, ahead: int = 0) -> str:
        return self.tok(self.i + ahead)[1]

    def line(self) -> int:
        return self.tok(self.i)[2]

    def error(self, message: str, line: int | None = None) -> PrismParseError:
        return PrismParseError(self.path, self.line() if line is None else line, message)

    def take(self, expected: str | None = None, kind: str | None = None) -> str:
        k, t, _ = self.tok(self.i)
        if (expected is not None and t != expected) or (kind is not None and k != kind):
            want = repr(expected) if expected is not None else f"a {kind}"
            raise self.error(f"expected {want}, found {t!r}")
        self._advance()
        return t

    def integer(self) -> int:
        neg = self.peek() == "-"
        if neg:
            self.take("-")
        t = self.take(kind="num")
        if not t.isdigit():
            raise self.error(f"expected an integer, found {t!r}", self.tok(self.i - 1)[2])
        return -int(t) if neg else int(t)

    # -- grammar
    def parse(self) -> SafetyGame:
        """The whole file: ``mdp``, one module, labels; ``init``/``rewards`` blocks skipped."""
        model = self.take(kind="id")
        if model != "mdp":
            raise self.error(f"model type {model!r} not supported (only 'mdp')", 1)
        commands: list[_Command] = []
        labels: dict[str, NDArray[np.int64]] = {}
        seen_module = False
        while self.peek() != "<end of file>":
            kw = self.peek()
            if kw == "module":
                if seen_module:
                    raise self.error("only one module is supported")
                seen_module = True
                self.module(commands)
            elif kw == "label":
                if not seen_module:
                    raise self.error("label before the module")
                self.label(labels)
            elif kw in ("init", "rewards"):
                end = "end" + kw
                while self.peek() not in (end, "<end of file>"):
                    self._advance()
                self.take(end)
            else:
                raise self.error(
                    f"unsupported or unexpected {kw!r} (expected module, label, init or rewards)"
                )
        if not seen_module:
            raise self.error("no module found")
        return self.build(commands, labels)

    def module(self, commands: list[_Command]) -> None:
        """``module name`` variables commands ``endmodule``, appending to ``commands``."""
        self.take("module")
        self.take(kind="id")
        self.variables()
        while self.peek() != "endmodule":
            if self.peek() != "[":
                raise self.error(f"expected a command or 'endmodule', found {self.peek()!r}")
            if len(commands) >= MAX_PRISM_COMMANDS:
                raise self.error(
                    f"more than {MAX_PRISM_COMMANDS} commands (the limit, "
                    "opsrl.shields.prism.MAX_PRISM_COMMANDS)"
                )
            if (len(commands) + 1) * self.n_states > MAX_PRISM_EVALUATIONS:
                raise self.error(
                    f"{len(commands) + 1} commands x {self.n_states} states exceed "
                    f"{MAX_PRISM_EVALUATIONS} guard evaluations (the limit, "
                    "opsrl.shields.prism.MAX_PRISM_EVALUATIONS)"
                )
            commands.append(self.command())
        self.take("endmodule")

    def label(self, labels: dict[str, NDArray[np.int64]]) -> None:
        """``label "name" = guard ;``: the states satisfying the guard, into ``labels``."""
        line = self.line()
        self.take("label")
        name = self.take(kind="str").strip('"')
        if name in ("init", "deadlock"):
            raise self.error(f"label name {name!r} is reserved", line)
        self.take("=")
        labels[name] = np.flatnonzero(self.guard())
        self.declared.add(name)
        self.take(";")

    def variables(self) -> None:
        """``name : [lo..hi] (init k)? ;`` declarations; then every state's valuation."""
        last = self.line()
        while self.peek(1) == ":":
            line = self.line()
            name = self.take(kind="id")
            self.take(":")
            if self.peek() != "[":
                raise self.error(f"variable {name!r}: only bounded int variables are supported")
            self.take("[")
            lo = self.integer()
            self.take("..")
            hi = self.integer()
            self.take("]")
            if hi < lo:
                raise self.error(f"empty range [{lo}..{hi}] of {name!r}", line)
            if any(v[0] == name for v in self.vars):
                raise self.error(f"variable {name!r} declared twice", line)
            if self.peek() == "init":
                self.take("init")
                self.integer()
            self.take(";")
            self.vars.append((name, lo, hi))
            last = line
        if not self.vars:
            raise self.error("the module declares no variable")
        sizes = [hi - lo + 1 for _, lo, hi in self.vars]
        n = int(np.prod(sizes, dtype=np.float64))
        if n > MAX_READ_STATES:
            raise self.error(
                f"{n} states exceed the limit of {MAX_READ_STATES} "
                "(opsrl.shields.prism.MAX_READ_STATES)",
                last,
            )
        if n * self.n_commands > MAX_PRISM_EVALUATIONS:
            raise self.error(
                f"{self.n_commands} commands x {n} states exceed {MAX_PRISM_EVALUATIONS} guard "
                "evaluations (the limit, opsrl.shields.prism.MAX_PRISM_EVALUATIONS)",
                last,
            )
        grids = np.indices(sizes).reshape(len(sizes), -1)
        self.values = {name: grids[k] + lo for k, (name, lo, _) in enumerate(self.vars)}

    @property
    def n_states(self) -> int:
        return len(next(iter(self.values.values())))

    def state_index(self, values: Mapping[str, NDArray[np.int64]]) -> NDArray[np.int64]:
        index = np.zeros(self.n_states, dtype=np.int64)
        for name, lo, hi in self.vars:
            index = index * (hi - lo + 1) + (values[name] - lo)
        return index

    def command(self) -> _Command:
        line = self.line()
        self.take("[")
        action = "tau" if self.peek() == "]" else self.take(kind="id")
        self.take("]")
        guard = self.guard()
        self.take("->")
        updates = [self.update(guard)]
        while self.peek() == "+":
            self.take("+")
            updates.append(self.update(guard))
        self.take(";")
        probs = [p for p, _ in updates]
        if any(p < 0 for p in probs) or abs(sum(probs) - 1.0) > 1e-9:
            raise self.error(f"probabilities {probs} do not sum to 1", line)
        states = np.flatnonzero(guard)
        self.n_rows += len(states) * len(updates)
        if self.n_rows > MAX_PRISM_TRANSITIONS:
            raise self.error(
                f"more than {MAX_PRISM_TRANSITIONS} transitions (the limit, "
                "opsrl.shields.prism.MAX_PRISM_TRANSITIONS)",
                line,
            )
        return action, states, [(p, succ[states]) for p, succ in updates], line

    def update(self, guard: NDArray[np.bool_]) -> tuple[float, NDArray[np.int64]]:
        """``p:(x'=e)&(y'=e)`` or ``p:true``; returns p and the successor of every state."""
        prob = 1.0
        if self.peek() not in ("(", "true"):
            num = Fraction(self.take(kind="num"))
            if self.peek() == "/":
                self.take("/")
                num /= Fraction(self.take(kind="num"))
            prob = float(num)
            self.take(":")
        new = dict(self.values)
        if self.peek() == "true":
            self.take("true")
        else:
            while True:
                self.take("(")
                line = self.line()
                name = self.take(kind="id")
                if name not in self.values:
                    raise self.error(f"update of unknown variable {name!r}", line)
                self.take("'")
                self.take("=")
                value = self.expr()
                self.take(")")
                lo, hi = next((lo, hi) for n, lo, hi in self.vars if n == name)
                bad = guard & ((value < lo) | (value > hi))
                if np.any(bad):
                    k = int(np.flatnonzero(bad)[0])
                    raise self.error(
                        f"value {int(value[k])} outside [{lo}..{hi}] of {name!r}", line
                    )
                new[name] = value
                if self.peek() != "&":
                    break
                self.take("&")
        return prob, self.state_index(new)

    def expr(self) -> NDArray[np.int64]:
        """Integer expression ``term (('+' | '-') term)*``, term = variable or integer."""
        out = self.term()
        while self.peek() in ("+", "-") and self.peek(1) != ":":
            op = self.take()
            out = out + self.term() if op == "+" else out - self.term()
        return out

    def term(self) -> NDArray[np.int64]:
        if self.peek() == "(":
            self.take("(")
            out = self.expr()
            self.take(")")
            return out
        if self.peek() in self.values:
            return self.values[self.take()]
        if self.tok(self.i)[0] == "id":
            raise self.error(f"unknown variable {self.peek()!r}")
        return np.full(self.n_states, self.integer(), dtype=np.int64)

    def guard(self) -> NDArray[np.bool_]:
        """Boolean mask over all states; ``| & ! ( ) = != < <= > >= true false``."""
        out = self.conj()
        while self.peek() == "|":
            self.take("|")
            out = out | self.conj()
        return out

    def conj(self) -> NDArray[np.bool_]:
        out = self.atom()
        while self.peek() == "&":
            self.take("&")
            out = out & self.atom()
        return out

    def atom(self) -> NDArray[np.bool_]:
        t = self.peek()
        if t == "!":
            self.take("!")
            return ~self.atom()
        if t in ("true", "false"):
            self.take()
            return np.full(self.n_states, t == "true")
        if t == "(" and not self.is_comparison_ahead():
            self.take("(")
            out = self.guard()
            self.take(")")
            return out
        if self.tok(self.i)[0] == "id" and t not in self.values:
            raise self.error(f"expected a condition on {[v[0] for v in self.vars]}, found {t!r}")
        left = self.expr()
        op = self.take()
        if op not in _COMPARE:
            raise self.error(f"unsupported operator {op!r}", self.tok(self.i - 1)[2])
        return np.asarray(_COMPARE[op](left, self.expr()), dtype=bool)

    def is_comparison_ahead(self) -> bool:
        """Whether the '(' at the cursor opens an arithmetic term, e.g. ``(x+1)=y``."""
        depth, j = 0, self.i
        while self.tok(j)[0] != "eof":
            tok = self.tok(j)[1]
            depth += (tok == "(") - (tok == ")")
            if depth == 0:
                return self.tok(j + 1)[1] in _COMPARE
            if tok in ("&", "|", "!", "true", "false") or tok in _COMPARE:
                return False
            j += 1
        return False

    def build(self, commands: list[_Command], labels: dict[str, NDArray[np.int64]]) -> SafetyGame:
        n = self.n_states
        actions = list(self.hints.actions or [])
        actions += [a for a in dict.fromkeys(c[0] for c in commands) if a not in actions]
        actions = actions or ["tau"]
        a_idx = {a: i for i, a in enumerate(actions)}
        n_choice = np.zeros((n, len(actions)), dtype=np.int64)
        cols: list[list[NDArray[np.generic]]] = [[], [], [], [], []]
        for action, states, updates, _ in commands:
            a = a_idx[action]
            for p, succ in updates:
                new = (states, np.full(len(states), a), n_choice[states, a], succ)
                for col, arr in zip(cols, (*new, np.full(len(states), p)), strict=True):
                    col.append(arr)
            n_choice[states, a] += 1
        src, act, choice, dst = (
            np.concatenate(c).astype(np.int64) if c else np.zeros(0, np.int64) for c in cols[:4]
        )
        prob = np.concatenate(cols[4]).astype(np.float64) if cols[4] else np.zeros(0)
        if len(self.vars) == 1:
            name, lo, _ = self.vars[0]
            default = [f"{name}={k + lo}" for k in range(n)]
        else:
            default = [
                ",".join(f"{v}={self.values[v][k]}" for v, _, _ in self.vars) for k in range(n)
            ]
        names = tuple(self.hints.names.get(k, default[k]) for k in range(n))
        members: list[set[str]] = [set() for _ in range(n)]
        for lab, states in labels.items():
            for k in states.tolist():
                members[k].add(lab)
        per_state = tuple(frozenset(m) for m in members)
        try:
            return SafetyGame(names, tuple(actions), per_state, src, act, choice, dst, prob)
        except ValueError as e:
            raise self.error(str(e), commands[0][3] if commands else 1) from e


_COMPARE = {
    "=": np.equal,
    "!=": np.not_equal,
    "<": np.less,
    "<=": np.less_equal,
    ">": np.greater,
    ">=": np.greater_equal,
}


def parse_prism_mdp(text: str, path: str = "<string>") -> SafetyGame:
    """Parse PRISM ``mdp`` text of the subset :func:`to_prism_mdp` writes (plus general guards)."""
    return _Parser(text, path).parse()


def read_prism_file(path: str | os.PathLike[str]) -> tuple[SafetyGame, frozenset[str]]:
    """:func:`read_prism_mdp` and the names of every declared label (also those of no state).

    Refused with one :class:`PrismParseError` before anything is parsed: a file over
    :data:`MAX_PRISM_FILE_BYTES`, a binary file (a NUL byte) and text that is not UTF-8. While
    parsing, models over :data:`MAX_READ_STATES` states, :data:`MAX_PRISM_COMMANDS` commands,
    :data:`MAX_PRISM_EVALUATIONS` guard evaluations or :data:`MAX_PRISM_TRANSITIONS`
    transitions are refused before their arrays are allocated. ``OSError`` propagates.
    """
    name = str(path)
    size = Path(path).stat().st_size
    if size > MAX_PRISM_FILE_BYTES:
        raise PrismParseError(
            name, 1, f"{size} bytes exceed the PRISM file limit of {MAX_PRISM_FILE_BYTES} bytes "
            "(opsrl.shields.prism.MAX_PRISM_FILE_BYTES)",
        )  # fmt: skip
    data = Path(path).read_bytes()
    nul = data.find(b"\x00")
    if nul >= 0:
        raise PrismParseError(
            name, data.count(b"\n", 0, nul) + 1,
            f"binary file (NUL byte at offset {nul}), not a PRISM text model",
        )  # fmt: skip
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise PrismParseError(
            name, data.count(b"\n", 0, e.start) + 1,
            f"not UTF-8 text (byte {e.start}), not a PRISM text model",
        ) from e  # fmt: skip
    parser = _Parser(text, name)
    game = parser.parse()
    return game, frozenset(parser.declared)


def read_prism_mdp(path: str | os.PathLike[str]) -> SafetyGame:
    """Read a one-module PRISM ``mdp`` file with bounded int variables as a :class:`SafetyGame`.

    States are all valuations of the variables (first variable most significant; names
    ``x=1,y=0``, or ``s=3`` with one variable, unless ``// @state`` comments name them).
    Guards combine comparisons of integer expressions (variables, integers, ``+``, ``-``) with
    ``& | !``, parentheses, ``true``/``false``; updates are ``p:(x'=e)&(y'=e)`` (``p`` a
    decimal or ``a/b``) or ``p:true``. Commands with the same action on the same state are
    environment choices, in file order. ``init``/``rewards`` blocks are skipped; ``const``,
    ``formula``, ``global`` and bool variables are not supported. Raises
    :class:`PrismParseError` naming the file and line; size limits and binary files as in
    :func:`read_prism_file`.
    """
    return read_prism_file(path)[0]

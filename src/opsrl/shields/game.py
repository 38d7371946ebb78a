"""Finite safety games, their solution and lambda-shields (paper Sec. II.B, III.C-D).

A :class:`SafetyGame` is a turn-based stochastic game over states ``0..S-1``: the controller
(the shield, choosing a flight mode) picks an action, then the environment picks one of the
distributions listed for that (state, action) -- adversarially -- and the successor is drawn
from it. A plain MDP (the safety MDP of paper Eq. 8) is the special case of one distribution
per (state, action). Transitions are stored as flat numpy rows ``(src, act, choice, dst, prob)``
sorted lexicographically; a Bellman backup is one sparse matrix product on a dense
(choice, action, state) grid followed by a min over choices and a max over actions.

:func:`solve_safety` computes, for the objective ``G !fail`` (paper Eq. 9),

* the qualitative regions exactly, by graph fixed points: the *winning region* (value 1, the
  largest set of non-fail states in which the controller can stay surely) and the losing
  region (value 0);
* the value of every other state by *interval iteration*: a lower and an upper bound that
  are both sound at every step, iterated until they are ``eps`` apart. End components in
  which the environment could otherwise stall the lower bound are deflated to their best
  exit (Eisentraut et al., "Value iteration for simple stochastic games", 2019). Stopping
  when successive iterates differ by less than ``eps`` is *not* sound (see the tests).

:func:`solve_spec` handles conjunctions of ``G lit`` and ``G (lit -> X lit)`` over state labels
through a product with a small deterministic monitor. The lambda-shield of paper Sec. III.D
is :meth:`SafetySolution.shield_table`.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

__all__ = [
    "SafetyGame",
    "SafetySolution",
    "SafetySpec",
    "SpecSolution",
    "bellman",
    "parse_safety_spec",
    "random_safety_game",
    "solve_safety",
    "solve_spec",
]

PROB_TOL = 1e-9
"""Tolerance on the sum of a distribution's probabilities."""
SHIELD_TOL = 1e-12
"""Tolerance of the lambda-shield comparison ``q >= lam * max q``."""
OPT_TOL = 1e-14
"""Tolerance (round-off only) for "this action is optimal for the upper bound"."""

Controller = Literal["max", "min"]
IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
StateRef = int | str
Distribution = Mapping[StateRef, float]


@dataclass(frozen=True, eq=False)
class SafetyGame:
    """Turn-based stochastic safety game (an MDP when every (s, a) has one distribution).

    Rows ``(src[i], act[i], choice[i], dst[i], prob[i])``: at state ``src`` after controller
    action ``act``, environment choice ``choice`` moves to ``dst`` with probability ``prob``.
    An (s, a) without rows is unavailable. A state without any available action is absorbing
    (as PRISM and Storm treat deadlocks). On construction rows are validated, sorted, zero
    probabilities dropped, duplicate successors merged and choices renumbered ``0..k-1``;
    the arrays are then read-only. Equality is exact equality of this canonical form.
    """

    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    labels: tuple[frozenset[str], ...]
    src: IntArray
    act: IntArray
    choice: IntArray
    dst: IntArray
    prob: FloatArray

    def __post_init__(self) -> None:
        n_s, n_a = len(self.state_names), len(self.action_names)
        if n_s == 0 or n_a == 0:
            raise ValueError(f"a game needs at least one state and one action, got {n_s} and {n_a}")
        if len(self.labels) != n_s:
            raise ValueError(f"labels has {len(self.labels)} entries for {n_s} states")
        for kind, names in (("state", self.state_names), ("action", self.action_names)):
            if len(set(names)) != len(names):
                raise ValueError(f"duplicate {kind} names in {names!r}")
        cols = [np.asarray(c) for c in (self.src, self.act, self.choice, self.dst)]
        prob = np.asarray(self.prob, dtype=np.float64)
        if any(c.ndim != 1 or len(c) != len(prob) for c in cols) or prob.ndim != 1:
            raise ValueError("src, act, choice, dst and prob must be 1-d arrays of equal length")
        self._check_indices(cols, n_s, n_a)
        src, act, choice, dst = (c.astype(np.int64) for c in cols)
        bad = np.flatnonzero(~np.isfinite(prob) | (prob < 0))
        if len(bad):
            i = bad[0]
            raise ValueError(
                f"probability {float(prob[i])!r} to state {dst[i]} is negative or not finite "
                f"{self._where(cols, i)}"
            )
        order = np.lexsort((dst, choice, act, src))
        src, act, choice, dst, prob = src[order], act[order], choice[order], dst[order], prob[order]
        keep = prob > 0
        tri_key = np.stack([src, act, choice])
        new_tri = (
            np.r_[True, np.any(tri_key[:, 1:] != tri_key[:, :-1], axis=0)] if len(src) else keep
        )
        tri_sum = np.add.reduceat(prob, np.flatnonzero(new_tri)) if len(src) else prob
        bad = np.flatnonzero(np.abs(tri_sum - 1.0) > PROB_TOL)
        if len(bad):
            i = np.flatnonzero(new_tri)[bad[0]]
            raise ValueError(
                f"probabilities sum to {float(tri_sum[bad[0]])!r}, not 1 (tolerance {PROB_TOL}), "
                f"{self._where((src, act, choice), i)}"
            )
        src, act, choice, dst, prob = src[keep], act[keep], choice[keep], dst[keep], prob[keep]
        # merge duplicate successors, then renumber choices densely within each (s, a)
        row_key = np.stack([src, act, choice, dst])
        new_row = (
            np.r_[True, np.any(row_key[:, 1:] != row_key[:, :-1], axis=0)] if len(src) else keep[:0]
        )
        starts = np.flatnonzero(new_row)
        prob = np.add.reduceat(prob, starts) if len(src) else prob
        src, act, choice, dst = src[starts], act[starts], choice[starts], dst[starts]
        if len(src):
            new_tri = np.r_[
                True, (src[1:] != src[:-1]) | (act[1:] != act[:-1]) | (choice[1:] != choice[:-1])
            ]
            new_pair = np.r_[True, (src[1:] != src[:-1]) | (act[1:] != act[:-1])]
            tri_id = np.cumsum(new_tri) - 1
            pair_first_tri = tri_id[np.flatnonzero(new_pair)]
            choice = tri_id - np.repeat(
                pair_first_tri, np.diff(np.r_[np.flatnonzero(new_pair), len(src)])
            )
        for name, arr in zip(
            ("src", "act", "choice", "dst", "prob"), (src, act, choice, dst, prob), strict=True
        ):
            arr = np.ascontiguousarray(arr)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "state_names", tuple(self.state_names))
        object.__setattr__(self, "action_names", tuple(self.action_names))
        object.__setattr__(self, "labels", tuple(frozenset(x) for x in self.labels))

    def _check_indices(self, cols: Sequence[np.ndarray], n_s: int, n_a: int) -> None:
        """ValueError unless src, act, choice, dst are integer indices within range."""
        for c, name, hi in zip(
            cols, ("src", "act", "choice", "dst"), (n_s, n_a, None, n_s), strict=True
        ):
            if len(c) and not np.issubdtype(c.dtype, np.integer):
                raise ValueError(f"{name} must hold integers, got dtype {c.dtype}")
            bad = np.flatnonzero((c < 0) | (c >= hi)) if hi is not None else np.flatnonzero(c < 0)
            if len(bad):
                i = bad[0]
                raise ValueError(
                    f"{name} index {c[i]} out of range in row {i} {self._where(cols, i)}"
                )

    def _where(self, cols: Sequence[np.ndarray], i: int) -> str:
        s, a = int(cols[0][i]), int(cols[1][i])
        sn = self.state_names[s] if 0 <= s < len(self.state_names) else "?"
        an = self.action_names[a] if 0 <= a < len(self.action_names) else "?"
        return f"at state {sn!r} (index {s}), action {an!r} (index {a}), choice {int(cols[2][i])}"

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_transitions(
        cls,
        state_names: Sequence[str],
        action_names: Sequence[str],
        transitions: Mapping[tuple[StateRef, StateRef], Distribution | Sequence[Distribution]],
        labels: Mapping[str, Iterable[StateRef]] | None = None,
    ) -> SafetyGame:
        """Build a game from ``{(s, a): dist}`` (an MDP) or ``{(s, a): [dist, ...]}`` (a game).

        States and actions may be given by name or index; a distribution is ``{dst: prob}``;
        ``labels`` maps a label (e.g. ``"fail"``) to the states carrying it.
        """
        s_idx = {n: i for i, n in enumerate(state_names)}
        a_idx = {n: i for i, n in enumerate(action_names)}

        def ref(x: StateRef, table: Mapping[str, int], kind: str) -> int:
            if isinstance(x, str):
                if x not in table:
                    raise ValueError(f"unknown {kind} name {x!r}")
                return table[x]
            return int(x)

        rows: list[tuple[int, int, int, int, float]] = []
        for (s, a), dists in transitions.items():
            si, ai = ref(s, s_idx, "state"), ref(a, a_idx, "action")
            choices = [dists] if isinstance(dists, Mapping) else list(dists)
            if not choices:
                raise ValueError(f"state {s!r}, action {a!r}: empty list of distributions")
            for c, dist in enumerate(choices):
                if not dist:
                    raise ValueError(f"state {s!r}, action {a!r}, choice {c}: empty distribution")
                rows += [(si, ai, c, ref(d, s_idx, "state"), float(p)) for d, p in dist.items()]
        per_state: list[set[str]] = [set() for _ in state_names]
        for lab, members in (labels or {}).items():
            for x in members:
                si = ref(x, s_idx, "state")
                if not 0 <= si < len(state_names):
                    raise ValueError(f"label {lab!r}: state index {si} out of range")
                per_state[si].add(lab)
        arr = np.array(rows, dtype=np.float64).reshape(-1, 5)
        return cls(
            tuple(state_names),
            tuple(action_names),
            tuple(frozenset(x) for x in per_state),
            arr[:, 0].astype(np.int64),
            arr[:, 1].astype(np.int64),
            arr[:, 2].astype(np.int64),
            arr[:, 3].astype(np.int64),
            arr[:, 4],
        )

    # ------------------------------------------------------------------ structure
    @property
    def n_states(self) -> int:
        """Number of states S."""
        return len(self.state_names)

    @property
    def n_actions(self) -> int:
        """Number of controller actions A."""
        return len(self.action_names)

    @cached_property
    def _tri_start(self) -> IntArray:
        """Start row of each (s, a, c) triple."""
        s, a, c = self.src, self.act, self.choice
        if not len(s):
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(
            np.r_[True, (s[1:] != s[:-1]) | (a[1:] != a[:-1]) | (c[1:] != c[:-1])]
        )

    @cached_property
    def _pair_start(self) -> IntArray:
        """Start triple of each available (s, a) pair."""
        return np.flatnonzero(self.choice[self._tri_start] == 0)

    @cached_property
    def pair_state(self) -> IntArray:
        """State of each available (s, a) pair, pairs in sorted order."""
        return self.src[self._tri_start[self._pair_start]]

    @cached_property
    def pair_action(self) -> IntArray:
        """Action of each available (s, a) pair."""
        return self.act[self._tri_start[self._pair_start]]

    @cached_property
    def _state_start(self) -> IntArray:
        """Start pair of each state that has actions (see :attr:`has_actions`)."""
        ps = self.pair_state
        return np.flatnonzero(np.r_[True, ps[1:] != ps[:-1]]) if len(ps) else ps

    @cached_property
    def has_actions(self) -> BoolArray:
        """States with at least one available action."""
        out = np.zeros(self.n_states, dtype=bool)
        out[self.pair_state] = True
        out.flags.writeable = False
        return out

    @cached_property
    def available(self) -> BoolArray:
        """Boolean (S, A): action a is defined at state s."""
        out = np.zeros((self.n_states, self.n_actions), dtype=bool)
        out[self.pair_state, self.pair_action] = True
        out.flags.writeable = False
        return out

    @property
    def is_mdp(self) -> bool:
        """True when the environment never has more than one distribution to choose from."""
        return not np.any(self.choice > 0)

    def label_mask(self, label: str) -> BoolArray:
        """Boolean (S,): states carrying ``label``."""
        return np.array([label in ls for ls in self.labels], dtype=bool)

    def restrict(self, allowed: BoolArray) -> SafetyGame:
        """The game with only ``allowed[s, a]`` actions left (others become unavailable)."""
        allowed = np.asarray(allowed, dtype=bool)
        if allowed.shape != (self.n_states, self.n_actions):
            raise ValueError(
                f"allowed has shape {allowed.shape}, expected {(self.n_states, self.n_actions)}"
            )
        keep = allowed[self.src, self.act]
        return SafetyGame(
            self.state_names, self.action_names, self.labels,
            self.src[keep], self.act[keep], self.choice[keep], self.dst[keep], self.prob[keep],
        )  # fmt: skip

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SafetyGame):
            return NotImplemented
        return (
            self.state_names == other.state_names
            and self.action_names == other.action_names
            and self.labels == other.labels
            and all(
                np.array_equal(getattr(self, k), getattr(other, k))
                for k in ("src", "act", "choice", "dst", "prob")
            )
        )

    __hash__ = None  # type: ignore[assignment]


# ---------------------------------------------------------------------- solving
def _reduce_states(
    pair_val: np.ndarray, game: SafetyGame, op: np.ufunc, default: np.ndarray
) -> np.ndarray:
    """Aggregate per-pair boolean flags to states with ``op`` (``default`` without actions)."""
    out = default.copy()
    if len(pair_val):
        out[game.has_actions] = op.reduceat(pair_val, game._state_start)
    return out


@dataclass(frozen=True, eq=False)
class _Grid:
    """The Bellman backup on a dense (choice, action, state) grid: one sparse matvec + 2 reductions.

    Slot ``(c * A + a) * S + s`` holds ``sum_d p(d | s, a, c) v[d]``. Missing choices are padded
    with +inf (ignored by the environment's min); an unavailable action's slot ``c = 0`` with
    -inf for a maximising controller (+inf for a minimising one). Memory: ``C * A * S`` slots.
    """

    shape: tuple[int, int, int]
    matrix: csr_matrix
    pad: FloatArray
    available: BoolArray  # (A, S)

    @classmethod
    def build(
        cls, game: SafetyGame, controller: Controller, rows: BoolArray | None = None
    ) -> _Grid:
        """Grid of ``game``, using only the rows flagged in ``rows`` (all by default)."""
        n_s, n_a = game.n_states, game.n_actions
        n_c = int(game.choice.max()) + 1 if len(game.choice) else 1
        slot = (game.choice * n_a + game.act) * n_s + game.src
        keep = np.ones(len(slot), dtype=bool) if rows is None else rows
        matrix = csr_matrix(
            (game.prob[keep], (slot[keep], game.dst[keep])), shape=(n_c * n_a * n_s, n_s)
        )
        pad = np.full(n_c * n_a * n_s, np.inf)
        pad[: n_a * n_s] = -np.inf if controller == "max" else np.inf
        pad[slot] = 0.0
        return cls((n_c, n_a, n_s), matrix, pad, np.ascontiguousarray(game.available.T))

    def backup(self, v: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Slot values (C*A*S[, k]) and action values (A, S[, k]) of value vector(s) ``v``."""
        tri = self.matrix @ v
        tri += self.pad if tri.ndim == 1 else self.pad[:, None]
        return tri, tri.reshape(self.shape + v.shape[1:]).min(axis=0)


def bellman(game: SafetyGame, v: FloatArray, *, controller: Controller = "max") -> FloatArray:
    """One Bellman backup ``max_a min_c sum_d p(d|s,a,c) v[d]`` (``min_a`` when controller="min").

    States without actions keep their value (absorbing). Fail states are *not* reset here.
    """
    v = np.asarray(v, dtype=np.float64)
    _, pair = _Grid.build(game, controller).backup(v)
    best = pair.max(axis=0) if controller == "max" else pair.min(axis=0)
    return np.where(game.has_actions, best, v)


def _qualitative(
    game: SafetyGame, fail: BoolArray, controller: Controller
) -> tuple[BoolArray, BoolArray]:
    """Winning region (value 1) and losing region (value 0) by graph fixed points.

    Winning: the greatest X among the non-fail states such that some available action (every
    action, for controller="min") keeps the successors of *every* environment choice in X.
    Losing: the states from which the environment (with the controller, for "min") reaches
    fail almost surely, ``nu Y. mu X. fail | {s : for all (some) a, exists c with
    supp(s, a, c) in Y and meeting X}`` (the classic almost-sure reachability fixed point).
    States without actions are absorbing: winning unless labelled fail.
    """
    ctl_any = controller == "max"
    ones = np.ones(game.n_states, dtype=bool)
    if not len(game.src):
        return ~fail, fail.copy()
    tri_start, pair_start = game._tri_start, game._pair_start

    def over_actions(pair: BoolArray, exists: bool) -> BoolArray:
        return _reduce_states(pair, game, np.logical_or if exists else np.logical_and, ones)

    win = ~fail
    while True:
        keeps = np.logical_and.reduceat(
            np.logical_and.reduceat(win[game.dst], tri_start), pair_start
        )
        new = win & over_actions(keeps, ctl_any)
        if np.array_equal(new, win):
            break
        win = new
    y = ones.copy()
    while True:
        inside = np.logical_and.reduceat(y[game.dst], tri_start)
        x = fail.copy()
        while True:
            tri = inside & np.logical_or.reduceat(x[game.dst], tri_start)
            forced = over_actions(np.logical_or.reduceat(tri, pair_start), not ctl_any)
            new = x | (forced & game.has_actions)
            if np.array_equal(new, x):
                break
            x = new
        if np.array_equal(x, y):
            break
        y = x
    return win, y


def _end_components(
    n_nodes: int, owner: IntArray, row_choice: IntArray, row_dst: IntArray, alive_node: BoolArray
) -> IntArray:
    """Maximal end components of an MDP-like graph; returns a component id per node (-1: none).

    ``owner[k]`` is the node of choice k; rows ``(row_choice, row_dst)``, sorted by choice
    and covering every choice, list each choice's successors. Classic refinement: SCCs, drop
    choices leaving their SCC, repeat.
    """
    starts = np.flatnonzero(np.r_[True, row_choice[1:] != row_choice[:-1]])  # rows sorted by choice

    def all_rows(flags: BoolArray) -> BoolArray:
        return np.logical_and.reduceat(flags, starts)

    alive_choice = alive_node[owner] & all_rows(alive_node[row_dst])
    while True:
        live_rows = alive_choice[row_choice]
        graph = csr_matrix(
            (np.ones(int(live_rows.sum())), (owner[row_choice[live_rows]], row_dst[live_rows])),
            shape=(n_nodes, n_nodes),
        )
        _, comp = connected_components(graph, directed=True, connection="strong")
        stay = alive_choice & all_rows(comp[owner[row_choice]] == comp[row_dst])
        node_ok = np.zeros(n_nodes, dtype=bool)
        node_ok[owner[stay]] = True
        node_ok &= alive_node
        stay &= node_ok[owner]
        if np.array_equal(stay, alive_choice):
            break
        alive_choice = stay
    node_ok = np.zeros(n_nodes, dtype=bool)
    node_ok[owner[alive_choice]] = True
    return np.where(node_ok, comp, -1)


@dataclass(frozen=True, eq=False)
class _Exits:
    """Exits of the end components found by :class:`_Deflator`, as grid slots per component."""

    state_comp: IntArray  # (S,) component of each controller state, -1 if none
    n_comp: int
    env: tuple[IntArray, IntArray, IntArray]  # slots (C*A*S grid), group starts, component
    ctl: tuple[IntArray, IntArray, IntArray]  # slots (A*S grid), group starts, component

    def bound(self, tri_lo: FloatArray, pair_lo: FloatArray) -> FloatArray:
        """Per state: the least exit value of its component (1 if none, nan if no component)."""
        best = np.ones(self.n_comp)
        for (slots, starts, comp), vals in ((self.env, tri_lo), (self.ctl, pair_lo.ravel())):
            if len(slots):
                best[comp] = np.minimum(best[comp], np.minimum.reduceat(vals[slots], starts))
        return np.where(self.state_comp >= 0, best[self.state_comp], np.nan)


def _grouped(slots: IntArray, comp: IntArray) -> tuple[IntArray, IntArray, IntArray]:
    order = np.argsort(comp, kind="stable")
    slots, comp = slots[order], comp[order]
    starts = np.flatnonzero(np.r_[True, comp[1:] != comp[:-1]]) if len(comp) else comp
    return slots, starts, comp[starts]


@dataclass(frozen=True)
class _Deflator:
    """End components of the maybe-states, over controller nodes 0..S-1 and env nodes S+pair.

    Inside an end component the controller can keep the play until the environment (or, for
    controller="min", the controller itself) exits, and staying forever is safe, so every
    state of it is worth at least its least exit: a sound lower bound for *any* component.
    Components over the controller's currently optimal actions make the bound tight.
    """

    game: SafetyGame
    maybe: BoolArray
    controller: Controller

    def exits(self, ctl_ok: BoolArray) -> _Exits:
        """End components using only the controller's pairs flagged in ``ctl_ok``, and exits."""
        g, n_s = self.game, self.game.n_states
        n_p, n_t = len(g.pair_state), len(g._tri_start)
        tri_pair = np.repeat(np.arange(n_p), np.diff(np.r_[g._pair_start, n_t]))
        row_tri = np.repeat(np.arange(n_t), np.diff(np.r_[g._tri_start, len(g.src)]))
        owner = np.r_[g.pair_state, n_s + tri_pair]
        row_choice = np.r_[np.arange(n_p), n_p + row_tri]
        row_dst = np.r_[n_s + np.arange(n_p), g.dst]
        alive = np.r_[self.maybe, self.maybe[g.pair_state] & ctl_ok]
        comp = _end_components(n_s + n_p, owner, row_choice, row_dst, alive)
        pair_comp, state_comp = comp[n_s:], comp[:n_s]
        leaves = np.logical_or.reduceat(comp[g.dst] != pair_comp[tri_pair[row_tri]], g._tri_start)
        exit_tri = leaves & (pair_comp[tri_pair] >= 0)
        n_a = g.n_actions
        ts = g._tri_start[exit_tri]
        env_slot = (g.choice[ts] * n_a + g.act[ts]) * n_s + g.src[ts]
        env = _grouped(env_slot, pair_comp[tri_pair[exit_tri]])
        ctl_slot = np.zeros(0, dtype=np.int64)
        ctl_comp = np.zeros(0, dtype=np.int64)
        if self.controller == "min":  # the controller's own exits count as well
            exit_pair = (pair_comp != state_comp[g.pair_state]) & (state_comp[g.pair_state] >= 0)
            ctl_slot = g.pair_action[exit_pair] * n_s + g.pair_state[exit_pair]
            ctl_comp = state_comp[g.pair_state[exit_pair]]
        return _Exits(state_comp, int(comp.max()) + 1, env, _grouped(ctl_slot, ctl_comp))


@dataclass(frozen=True, eq=False)
class SafetySolution:
    """Solution of ``G !fail`` on a :class:`SafetyGame` (paper Eq. 9, Sec. III.D).

    Attributes: ``value[s]`` (max-min probability of never reaching fail), ``q_value[s, a]``
    (value of taking a first, nan if unavailable), ``winning`` (value exactly 1, computed
    qualitatively), ``losing`` (value exactly 0), ``strategy[s]`` (an optimal memoryless
    action, -1 for states without actions; in the winning region one that stays in it),
    ``lower``/``upper`` (the final sound bounds) and ``iterations``.
    """

    game: SafetyGame
    fail: BoolArray
    value: FloatArray
    q_value: FloatArray
    winning: BoolArray
    losing: BoolArray
    strategy: IntArray
    lower: FloatArray
    upper: FloatArray
    iterations: int
    controller: Controller = "max"
    _stays_winning: BoolArray = field(repr=False, default_factory=lambda: np.zeros((0, 0), bool))

    def shield_table(self, lam: float) -> BoolArray:
        """Lambda-shield: ``allowed[s, a] = q(s, a) >= lam * max_b q(s, b)`` (paper Sec. III.D).

        Comparison uses a tolerance of ``SHIELD_TOL`` (1e-12) in favour of the action. With
        ``lam == 1`` in the winning region only actions that provably stay in it are allowed
        (the qualitative answer, no tolerance). Where ``max_b q(s, b) == 0`` (lost states,
        including fail states) every available action is allowed: none is safer than another.
        States without actions have an all-False row.
        """
        if not 0.0 <= lam <= 1.0:
            raise ValueError(f"lambda must lie in [0, 1], got {lam!r}")
        q = np.where(self.game.available, self.q_value, -np.inf)
        best = q.max(axis=1, keepdims=True)
        allowed = self.game.available & (q >= lam * best - SHIELD_TOL)
        if lam == 1.0:
            allowed[self.winning] = self._stays_winning[self.winning]
        return allowed


def solve_safety(
    game: SafetyGame,
    fail: str | BoolArray = "fail",
    *,
    controller: Controller = "max",
    eps: float = 1e-12,
    max_iter: int = 1_000_000,
) -> SafetySolution:
    """Solve ``G !fail`` by graph fixed points plus interval iteration (paper Eq. 9, Sec. III.D).

    ``fail`` is a label name or a boolean mask over states. With ``controller="max"`` the
    controller maximises and the environment minimises the probability of staying safe; with
    ``controller="min"`` both minimise (the worst case over every allowed action, which is what
    :mod:`opsrl.shields.verify` checks against Storm's ``Pmax [F "fail"]``). Iterates until the
    upper and lower bounds are less than ``eps`` apart; raises ``RuntimeError`` after
    ``max_iter`` iterations.
    """
    if controller not in ("max", "min"):
        raise ValueError(f"controller must be 'max' or 'min', got {controller!r}")
    if not eps > 0:
        raise ValueError(f"eps must be positive, got {eps!r}")
    fail_mask = game.label_mask(fail) if isinstance(fail, str) else np.asarray(fail, dtype=bool)
    if fail_mask.shape != (game.n_states,):
        raise ValueError(f"fail mask has shape {fail_mask.shape}, expected ({game.n_states},)")
    win, lose = _qualitative(game, fail_mask, controller)
    pos = ~lose
    maybe = pos & ~win
    reduce_a = np.max if controller == "max" else np.min
    lo, hi = win.astype(np.float64), pos.astype(np.float64)
    grid = _Grid.build(game, controller, rows=maybe[game.src])
    deflator = _Deflator(game, maybe, controller)
    ctl_ok: BoolArray | None = None
    exits: _Exits | None = None
    it = last_split = 0
    while np.any(maybe) and np.max(hi[maybe] - lo[maybe]) >= eps:
        if it >= max_iter:
            gap = float(np.max(hi[maybe] - lo[maybe]))
            raise RuntimeError(
                f"interval iteration did not converge in {max_iter} iterations (gap {gap:.3g})"
            )
        it += 1
        tri, pair = grid.backup(np.stack([hi, lo], axis=1))
        best = reduce_a(pair, axis=0)
        hi = np.where(maybe, best[:, 0], hi)
        lo = np.where(maybe, best[:, 1], lo)
        # controller actions optimal for the upper bound span the end components to deflate;
        # any end component gives a sound bound, so recomputing them now and then suffices
        new_ok = pair[:, :, 0] >= best[None, :, 0] - OPT_TOL
        if ctl_ok is None or (it - last_split >= 16 and not np.array_equal(new_ok, ctl_ok)):
            ok_pairs = new_ok[game.pair_action, game.pair_state] | (controller == "min")
            ctl_ok, exits, last_split = new_ok, deflator.exits(ok_pairs), it
        if exits is not None and exits.n_comp > 0:
            bound = exits.bound(
                np.ascontiguousarray(tri[:, 1]), np.ascontiguousarray(pair[:, :, 1])
            )
            lo = np.where(maybe & ~np.isnan(bound), np.fmax(lo, bound), lo)
        lo = np.minimum(lo, hi)
    value = np.where(maybe, 0.5 * (lo + hi), win.astype(np.float64))
    _, pair_v = _Grid.build(game, controller).backup(value)
    q = np.where(game.available, pair_v.T, np.nan)
    q[fail_mask] = np.where(game.available[fail_mask], 0.0, np.nan)
    stays = np.zeros_like(q, dtype=bool)
    if len(game.src):
        tri_in = np.logical_and.reduceat(win[game.dst], game._tri_start)
        stays[game.pair_state, game.pair_action] = np.logical_and.reduceat(tri_in, game._pair_start)
    stays &= win[:, None]
    q[stays] = 1.0
    score = np.where(game.available, q if controller == "max" else -q, -np.inf)
    strategy = np.where(game.has_actions, np.argmax(score, axis=1), -1).astype(np.int64)
    strategy = np.where(win & game.has_actions, np.argmax(stays, axis=1), strategy)
    for arr in (value, q, stays, lo, hi, win, lose, strategy):
        arr.flags.writeable = False
    return SafetySolution(
        game, fail_mask, value, q, win, lose, strategy, lo, hi, it, controller, stays
    )  # fmt: skip


def random_safety_game(
    rng: np.random.Generator,
    n_states: int,
    *,
    n_actions: int = 3,
    n_choices: int = 2,
    n_successors: int = 4,
    fail_fraction: float = 0.1,
    p_fail_edge: float = 0.3,
) -> SafetyGame:
    """Random sparse safety game with non-trivial values (for tests and benchmarks).

    States are laid out on a line; successors are local and drift upwards (window
    ``[s - w, s + 2w]``, ``w = max(2, S // 20)``); the top tenth is a closed safe zone; fail
    states (``fail_fraction``) lie below it and ``p_fail_edge`` of the distributions lead to
    one. Each (s, a) has 1..``n_choices`` environment choices of ``n_successors`` successors.
    """
    n = n_states
    if n < 3 or n_successors < 1 or n_actions < 1 or n_choices < 1:
        raise ValueError(
            "need n_states >= 3 and positive counts, got "
            f"{n}, {n_actions}, {n_choices}, {n_successors}"
        )
    k = n_successors
    safe0 = n - max(1, n // 10)
    fail = np.zeros(n, dtype=bool)
    fail[rng.choice(safe0, max(1, int(n * fail_fraction)), replace=False)] = True
    bad = np.flatnonzero(fail)
    src = np.repeat(np.arange(n), n_actions * n_choices)
    act = np.tile(np.repeat(np.arange(n_actions), n_choices), n)
    ch = np.tile(np.arange(n_choices), n * n_actions)
    w = max(2, n // 20)
    dst = src[:, None] + rng.integers(-w, 2 * w + 1, size=(len(src), k))
    dst = np.clip(dst, np.where(src >= safe0, safe0, 0)[:, None], n - 1)
    hit = (rng.random(len(src)) < p_fail_edge) & (src < safe0)
    dst[hit, 0] = bad[rng.integers(0, len(bad), size=int(hit.sum()))]
    prob = rng.dirichlet(np.ones(k), size=len(src))
    keep = (rng.random(len(src)) < 0.7) | (ch == 0)  # the environment often has fewer choices
    keep &= (rng.random(len(src)) < 0.95) | ((act == 0) & (ch == 0))  # some actions unavailable
    rows = np.repeat(keep, k)
    return SafetyGame(
        tuple(f"q{i}" for i in range(n)),
        tuple(f"a{i}" for i in range(n_actions)),
        tuple(frozenset({"fail"}) if f else frozenset() for f in fail),
        np.repeat(src, k)[rows], np.repeat(act, k)[rows], np.repeat(ch, k)[rows],
        dst.ravel()[rows], prob.ravel()[rows],
    )  # fmt: skip


# ---------------------------------------------------------------------- LTL safety specs
@dataclass(frozen=True)
class SafetySpec:
    """Conjunction of ``G lit`` invariants and ``G (lit -> X lit)`` implications over labels.

    A literal is ``(label, positive)``: it holds in a state iff ``(label in labels) == positive``.
    """

    invariants: tuple[tuple[str, bool], ...] = ()
    implications: tuple[tuple[tuple[str, bool], tuple[str, bool]], ...] = ()

    @property
    def n_monitor_states(self) -> int:
        """Monitor states: one per set of pending obligations, plus the violation sink (last)."""
        return 2 ** len(self.implications) + 1


_TOKEN = re.compile(r"\s*(->|[()!&]|[A-Za-z_][A-Za-z0-9_]*)")


def _spec_tokens(text: str) -> list[tuple[str, int]]:
    """``(token, character position)`` pairs of a spec, ending with ``("<end>", len(text))``."""
    toks: list[tuple[str, int]] = []
    pos = 0
    while pos < len(text):
        if text[pos:].strip() == "":
            break
        m = _TOKEN.match(text, pos)
        if m is None:
            bad = len(text) - len(text[pos:].lstrip())
            raise ValueError(
                f"unexpected character {text[bad]!r} at position {bad} in spec {text!r}"
            )
        toks.append((m.group(1), m.start(1)))
        pos = m.end()
    toks.append(("<end>", len(text)))
    return toks


def parse_safety_spec(text: str) -> SafetySpec:
    """Parse ``G !fail``, ``G (low -> X !science)`` and ``&``-conjunctions of such formulas.

    Grammar: ``spec := term ('&' term)*``; ``term := 'G' body | '(' spec ')'``;
    ``body := lit | '(' lit ['->' 'X' lit] ')'``; ``lit := '!'* label | '(' lit ')'``.
    Raises ``ValueError`` naming the offending token and its character position.
    """
    return _SpecParser(text).parse()


class _SpecParser:
    """Recursive-descent parser of :func:`parse_safety_spec`'s grammar over one spec text."""

    def __init__(self, text: str) -> None:
        self.text = text
        self.toks = _spec_tokens(text)
        self.i = 0
        self.invariants: list[tuple[str, bool]] = []
        self.implications: list[tuple[tuple[str, bool], tuple[str, bool]]] = []

    def parse(self) -> SafetySpec:
        self.spec()
        self.expect("end of spec or '&'", self.peek() == "<end>")
        return SafetySpec(tuple(self.invariants), tuple(self.implications))

    def peek(self) -> str:
        return self.toks[self.i][0]

    def expect(self, what: str, ok: bool) -> str:
        tok, at = self.toks[self.i]
        if not ok:
            raise ValueError(
                f"unexpected token {tok!r} at position {at} in spec {self.text!r}; expected {what}"
            )
        self.i += 1
        return tok

    def lit(self) -> tuple[str, bool]:
        positive = True
        while self.peek() == "!":
            self.expect("'!'", True)
            positive = not positive
        if self.peek() == "(":
            self.expect("'('", True)
            name, p = self.lit()
            self.expect("')'", self.peek() == ")")
            return name, p == positive
        tok = self.peek()
        self.expect(
            "a label", re.fullmatch(r"[A-Za-z_]\w*", tok) is not None and tok not in ("G", "X")
        )
        return tok, positive

    def term(self) -> None:
        if self.peek() == "(":
            self.expect("'('", True)
            self.spec()
            self.expect("')'", self.peek() == ")")
            return
        self.expect("'G'", self.peek() == "G")
        if self.peek() == "(":
            self.expect("'('", True)
            first = self.lit()
            if self.peek() == "->":
                self.expect("'->'", True)
                self.expect("'X'", self.peek() == "X")
                self.implications.append((first, self.lit()))
            else:
                self.invariants.append(first)
            self.expect("')' or '->'", self.peek() == ")")
        else:
            self.invariants.append(self.lit())

    def spec(self) -> None:
        self.term()
        while self.peek() == "&":
            self.expect("'&'", True)
            self.term()


def _holds(game: SafetyGame, lit: tuple[str, bool]) -> BoolArray:
    return game.label_mask(lit[0]) == lit[1]


@dataclass(frozen=True, eq=False)
class SpecSolution:
    """Solution of a :class:`SafetySpec` on a game through the monitor product.

    Product state of game state s and monitor state m is ``s * n_monitor + m`` (m is the
    monitor state *after* reading s's labels; the last monitor state is the violation sink).
    ``value[s]`` is the safety value of starting in s; ``strategy[s, m]`` and
    ``shield_table(lam)[s, m, a]`` are memoryful in the monitor state only. For a spec of
    invariants only, ``product_is_game``: the product is the game itself (fail relabelled)
    and the monitor state does not matter.
    """

    spec: SafetySpec
    product: SafetyGame
    solution: SafetySolution
    delta: IntArray
    product_is_game: bool = False

    @property
    def n_monitor(self) -> int:
        """Number of monitor states."""
        return int(self.delta.shape[0])

    @property
    def initial_monitor(self) -> IntArray:
        """Monitor state after reading each game state's labels from the start."""
        return self.delta[0]

    def _per_monitor(self, per_product: np.ndarray) -> np.ndarray:
        """Product-indexed (P, ...) array as (S, n_monitor, ...)."""
        if self.product_is_game:
            return np.repeat(per_product[:, None], self.n_monitor, axis=1)
        return per_product.reshape((-1, self.n_monitor, *per_product.shape[1:]))

    @property
    def value(self) -> FloatArray:
        """Safety value per game state, from the initial monitor state."""
        table = self._per_monitor(self.solution.value)
        return table[np.arange(table.shape[0]), self.initial_monitor]

    @property
    def strategy(self) -> IntArray:
        """Action per (game state, monitor state); -1 where none."""
        return self._per_monitor(self.solution.strategy)

    def next_monitor(self, m: int, s_next: int) -> int:
        """Monitor state after moving to game state ``s_next`` from monitor state ``m``."""
        return int(self.delta[m, s_next])

    def shield_table(self, lam: float) -> BoolArray:
        """Boolean (S, n_monitor, A) lambda-shield on the product."""
        return self._per_monitor(self.solution.shield_table(lam))


def solve_spec(
    game: SafetyGame,
    spec: SafetySpec | str,
    *,
    controller: Controller = "max",
    eps: float = 1e-12,
    max_iter: int = 1_000_000,
) -> SpecSolution:
    """Solve a safety spec by the product of the game with its deterministic monitor.

    The monitor tracks which ``G (p -> X q)`` obligations are pending; reading a state that
    breaks an invariant or a pending obligation leads to the sink, labelled ``fail`` in the
    product (the original ``fail`` label counts only through an explicit ``G !fail``). For a
    spec of invariants only (e.g. ``G !fail``) the product is the game itself. Keyword
    arguments go to :func:`solve_safety`.
    """
    spec = parse_safety_spec(spec) if isinstance(spec, str) else spec
    n_s, k = game.n_states, len(spec.implications)
    inv_bad = np.zeros(n_s, dtype=bool)
    for lit in spec.invariants:
        inv_bad |= ~_holds(game, lit)
    if k == 0:
        delta = np.ones((2, n_s), dtype=np.int64)
        delta[0] = inv_bad
        sol = solve_safety(game, inv_bad, controller=controller, eps=eps, max_iter=max_iter)
        return SpecSolution(spec, game, sol, delta, product_is_game=True)
    trig = np.stack([_holds(game, p) for p, _ in spec.implications], axis=1)  # (S, k)
    resp = np.stack([_holds(game, q) for _, q in spec.implications], axis=1)
    n_m = 2**k + 1
    pending = ((np.arange(2**k)[:, None] >> np.arange(k)[None, :]) & 1).astype(bool)
    violated = inv_bad[None, :] | np.any(pending[:, None, :] & ~resp[None, :, :], axis=2)
    new_m = (trig.astype(np.int64) << np.arange(k)).sum(axis=1)
    delta = np.full((n_m, n_s), n_m - 1, dtype=np.int64)
    delta[:-1] = np.where(violated, n_m - 1, new_m[None, :])
    # rows from every live monitor state; the sink has none (absorbing, and fail anyway)
    m_live = np.arange(n_m - 1)[:, None]
    src = (game.src[None, :] * n_m + m_live).ravel()
    dst = (game.dst[None, :] * n_m + delta[:-1][:, game.dst]).ravel()
    act, choice = np.tile(game.act, n_m - 1), np.tile(game.choice, n_m - 1)
    prob = np.tile(game.prob, n_m - 1)
    names = tuple(f"{name}|m{m}" for name in game.state_names for m in range(n_m))
    labels = tuple(
        ls | {"fail"} if m == n_m - 1 else ls - {"fail"} for ls in game.labels for m in range(n_m)
    )
    product = SafetyGame(names, game.action_names, labels, src, act, choice, dst, prob)
    sol = solve_safety(product, "fail", controller=controller, eps=eps, max_iter=max_iter)
    return SpecSolution(spec, product, sol, delta)

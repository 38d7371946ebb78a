"""From a task's safety declaration to a solved safety game and a shield table.

A task declares (in ``tasks/<task>/shield.py``) a :class:`SafetyModel`: its
:class:`~opsrl.shields.abstraction.Abstraction` and, per variable, the labels it may take
after one decision in each mode given the current labels (expert knowledge, paper Figs. 6-7).
The product of those per-variable sets is the *support* of each (state, mode). On it:

* ``kind="mdp"``: a safety MDP (Eq. 8). Probabilities are uniform over the support, or, given
  ``counts`` of simulated transitions of the task's batched backend (random modes from random
  ICs, :func:`opsrl.envs.shield_estimate.estimate_counts`): observed frequencies, plus a floor
  for declared-but-unseen successors so nothing the expert allows is ruled out. Observed
  transitions outside the support are added (and reported in ``SafetyGameBuild.unexpected``):
  the check of the expert model against the simulator.
* ``kind="game"``: a turn-based game in which the environment picks any supported successor
  adversarially (every successor is its own deterministic choice).

:func:`synthesize` solves ``G !fail`` (Eq. 9) and returns a :class:`Shield`;
:func:`synthesize_spec` solves a spec over the abstraction's labels. :func:`with_labels`,
:func:`check_spec_labels` and :func:`spec_game` are the one place where state labels are
added and a spec turns a game into the game that is solved (relabelled, or the monitor
product with its projection).

Part of the pure shield core: nothing here imports ``opsrl.envs`` or ``opsrl.agents``.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from opsrl.errors import ConfigError
from opsrl.shields.abstraction import FAIL, Abstraction
from opsrl.shields.game import (
    SafetyGame,
    SafetySolution,
    SafetySpec,
    SpecSolution,
    parse_safety_spec,
    solve_safety,
    solve_spec,
)

NextLabels = Callable[[str, Mapping[str, str], int], set[str]]
"""(variable name, current labels, mode) -> labels that variable may take next."""


@dataclass(frozen=True)
class SafetyModel:
    """A task's safety declaration: abstraction, modes, per-variable transition rules."""

    abstraction: Abstraction
    mode_names: tuple[str, ...]
    next_labels: NextLabels
    nominal_states: frozenset[int] = frozenset()
    """States in which the greedy-safe heuristic (Algorithm 2) picks the reward mode."""
    reward_mode: int = 0
    """The mode with the best one-step reward in nominal states (science)."""

    def support(self, state: int) -> dict[int, set[int]]:
        """Mode -> successor states of a non-fail state (product of per-variable labels)."""
        ab = self.abstraction
        cur = ab.levels_of(state)
        out: dict[int, set[int]] = {}
        for a in range(len(self.mode_names)):
            per_var = [sorted(self.next_labels(v.name, cur, a)) for v in ab.variables]
            for v, labs in zip(ab.variables, per_var, strict=True):
                bad = set(labs) - set(v.labels)
                if bad or not labs:
                    raise ValueError(f"next_labels({v.name!r}, {cur}, {a}) returned {labs}")
            out[a] = {
                ab.state_index(**dict(zip([v.name for v in ab.variables], combo, strict=True)))
                for combo in itertools.product(*per_var)
            }
        return out


@dataclass(frozen=True)
class SafetyGameBuild:
    """A built safety game and how it was obtained."""

    game: SafetyGame
    kind: str
    counts: dict[tuple[int, int, int], int] = field(default_factory=dict)
    unexpected: list[tuple[str, str, str, int]] = field(default_factory=list)


def build_game(
    model: SafetyModel,
    kind: Literal["mdp", "game"] = "mdp",
    counts: Mapping[tuple[int, int, int], int] | None = None,
    floor: float = 1e-3,
) -> SafetyGameBuild:
    """The safety game on the model's support (see the module docstring).

    Args:
        model: the task's declaration.
        kind: ``"mdp"`` (probabilistic) or ``"game"`` (adversarial environment).
        counts: observed (state, mode, next state) transition counts; None: uniform.
        floor: pseudo-count weight, relative to the (s, a) total, of declared-but-unseen
            successors.
    """
    ab = model.abstraction
    counts = dict(counts or {})
    transitions: dict[Any, Any] = {}
    unexpected: list[tuple[str, str, str, int]] = []
    for s in range(ab.n_states - 1):
        for a, succ in model.support(s).items():
            seen = {d: c for (s0, a0, d), c in counts.items() if s0 == s and a0 == a and c > 0}
            for d in sorted(set(seen) - succ):
                unexpected.append(
                    (ab.state_names[s], model.mode_names[a], ab.state_names[d], seen[d])
                )
            allowed = sorted(succ | set(seen))
            if kind == "game":
                transitions[(s, a)] = [{d: 1.0} for d in allowed]
                continue
            total = sum(seen.values())
            if total == 0:
                transitions[(s, a)] = {d: 1.0 / len(allowed) for d in allowed}
                continue
            w = {d: seen.get(d, 0) / total for d in allowed}
            w = {d: x if x > 0 else floor for d, x in w.items()}
            z = sum(w.values())
            transitions[(s, a)] = {d: x / z for d, x in w.items()}
    game = SafetyGame.from_transitions(
        ab.state_names, model.mode_names, transitions, labels={FAIL: [ab.fail_state]}
    )
    return SafetyGameBuild(game, kind, counts, unexpected)


@dataclass(frozen=True)
class Shield:
    """A memoryless lambda-shield: allowed[s, a] and a fallback strategy action per state."""

    abstraction: Abstraction
    mode_names: tuple[str, ...]
    allowed: NDArray[np.bool_]  # (S, A)
    strategy: NDArray[np.int64]  # (S,)
    lam: float
    value: NDArray[np.float64]  # (S,)
    q_value: NDArray[np.float64]  # (S, A)
    nominal_states: frozenset[int] = frozenset()
    reward_mode: int = 0

    def classify(self, summary: Mapping[str, Any]) -> NDArray[np.int64]:
        """Discrete state (N,) of a batch summary, through the shield's abstraction."""
        return self.abstraction.classify(summary)

    def filter(
        self, summary: Mapping[str, Any], actions: NDArray[np.int64]
    ) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """Post-posed shield (Fig. 2): keep allowed actions, replace others by the strategy's."""
        q = self.classify(summary)
        ok = self.allowed[q, actions]
        fallback = np.where(self.strategy[q] >= 0, self.strategy[q], actions)
        return np.where(ok, actions, fallback), ~ok

    def mask(self, summary: Mapping[str, Any]) -> NDArray[np.bool_]:
        """Allowed modes (N, A) for preemptive action masking."""
        return self.allowed[self.classify(summary)]


def shield_from_solution(model: SafetyModel, sol: SafetySolution, lam: float) -> Shield:
    """The lambda-shield of a solved safety game (paper Sec. III.D).

    Args:
        model: the safety model the game was built from (abstraction, modes, nominal states).
        sol: its ``G !fail`` solution.
        lam: the shield's lambda in [0, 1] (1: only actions as safe as the best).

    Returns:
        The shield with ``sol``'s strategy as the fallback action.
    """
    allowed = sol.shield_table(lam)
    return Shield(
        model.abstraction,
        model.mode_names,
        allowed,
        sol.strategy.astype(np.int64),
        lam,
        sol.value,
        sol.q_value,
        model.nominal_states,
        model.reward_mode,
    )


def synthesize(
    model: SafetyModel,
    lam: float = 1.0,
    kind: Literal["mdp", "game"] = "mdp",
    counts: Mapping[tuple[int, int, int], int] | None = None,
) -> tuple[Shield, SafetyGameBuild, SafetySolution]:
    """Build the safety game, solve ``G !fail`` and derive the lambda-shield."""
    build = build_game(model, kind, counts)
    sol = solve_safety(build.game, FAIL)
    return shield_from_solution(model, sol, lam), build, sol


def synthesize_spec(
    model: SafetyModel,
    spec: str,
    lam: float = 1.0,
    kind: Literal["mdp", "game"] = "mdp",
    counts: Mapping[tuple[int, int, int], int] | None = None,
) -> tuple[Shield, SpecSolution]:
    """A shield for a safety spec over the abstraction's labels.

    E.g. ``"G !fail & G (charge_low -> X !wheel_alert)"`` (labels ``<variable>_<label>`` and
    ``fail``), solved on the product with the spec's monitor (:func:`solve_spec`).

    The result is still a memoryless table over the discrete states: for conjunctions of
    ``G lit`` and ``G (p -> X q)`` the monitor state after reading a state s is either the
    violation sink or the set of obligations s itself creates, ``delta[0, s]``, so along any
    non-violating run it is a function of s alone, and the product's table at
    ``(s, delta[0, s])`` is the shield's row for s. ``value[s]`` is the product's value from s.
    """
    build = build_game(model, kind, counts)
    game = with_labels(build.game, model.abstraction.labels())
    sol = solve_spec(game, spec)
    rows = np.arange(game.n_states)
    m = sol.initial_monitor
    table = sol.shield_table(lam)[rows, m]
    strategy = sol.strategy[rows, m].astype(np.int64)
    q = sol.solution.q_value
    q_per = q if sol.product_is_game else q.reshape(game.n_states, sol.n_monitor, -1)[rows, m]
    shield = Shield(
        model.abstraction,
        model.mode_names,
        table,
        strategy,
        lam,
        sol.value,
        q_per,
        model.nominal_states,
        model.reward_mode,
    )
    return shield, sol


# ---------------------------------------------------------------------- specs on games
def with_labels(game: SafetyGame, extra: Mapping[str, Iterable[int]]) -> SafetyGame:
    """The game with the labels ``extra`` ({label: state indices}) added to its states."""
    labels = [set(ls) for ls in game.labels]
    for lab, members in extra.items():
        for s in members:
            labels[s].add(lab)
    return SafetyGame(
        game.state_names, game.action_names, tuple(frozenset(x) for x in labels),
        game.src, game.act, game.choice, game.dst, game.prob,
    )  # fmt: skip


def checked_spec(text: str) -> SafetySpec:
    """The parsed spec; :class:`ConfigError` (field ``spec``) if malformed or empty."""
    try:
        spec = parse_safety_spec(text)
    except ValueError as e:
        raise ConfigError("spec", text, str(e)) from e
    if not spec.invariants and not spec.implications:
        raise ConfigError("spec", text, "is empty")
    return spec


def spec_labels(spec: SafetySpec) -> list[str]:
    """The labels a spec reads, in order of appearance (with repeats)."""
    used = [lab for lab, _ in spec.invariants]
    for p, q in spec.implications:
        used += [p[0], q[0]]
    return used


def check_spec_labels(spec: SafetySpec, known: Iterable[str]) -> None:
    """:class:`ConfigError` naming the first label of ``spec`` not in ``known`` (or fail)."""
    names = set(known) | {FAIL}
    for lab in spec_labels(spec):
        if lab not in names:
            raise ConfigError("spec", lab, f"unknown label; the game has {sorted(names)}")


def spec_game(game: SafetyGame, spec: SafetySpec) -> tuple[SafetyGame, dict[str, int] | None]:
    """The game on which ``spec`` is solved as ``G !fail``, and the projection if any.

    Invariants only (``G lit``): the game itself with ``fail`` = the states violating one of
    them, projection None. With obligations ``G (p -> X q)``: the product with the spec's
    monitor (``fail`` = its violation sink) and the projection {game state name: product
    index of (s, monitor after reading s)}. For conjunctions of ``G lit`` and ``G (p -> X q)``
    the monitor state after any non-violating prefix ending in s is ``delta[0, s]`` (the
    obligations s creates), so the product's rows at the projected states are a memoryless
    shield over the game's states (:func:`synthesize_spec`).
    """
    check_spec_labels(spec, set().union(*game.labels))
    if spec.implications:
        sol = solve_spec(game, spec)
        n_m = sol.n_monitor
        proj = {
            name: int(s * n_m + sol.initial_monitor[s]) for s, name in enumerate(game.state_names)
        }
        return sol.product, proj
    bad = np.zeros(game.n_states, dtype=bool)
    for lab, positive in spec.invariants:
        bad |= game.label_mask(lab) != positive
    new = tuple(
        frozenset((ls - {FAIL}) | ({FAIL} if b else set()))
        for ls, b in zip(game.labels, bad, strict=True)
    )
    return SafetyGame(
        game.state_names, game.action_names, new,
        game.src, game.act, game.choice, game.dst, game.prob,
    ), None  # fmt: skip

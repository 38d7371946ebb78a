"""Independent check of a shield with Storm (stormpy 2.0): what can still reach "fail"?

The shield of paper Fig. 2 only lets allowed actions through. Under it, the worst an agent and
the environment can do together is ``Pmax [F "fail"]`` on the shield-restricted MDP (every
allowed action and every environment choice is MDP non-determinism). :func:`verify_with_stormpy`
asks Storm for that number per state, from the PRISM text of :mod:`opsrl.shields.prism` or,
for large games, from Storm's explicit DRN format (:func:`to_drn`); :func:`compare_with_stormpy`
checks it against our own solver run with ``controller="min"`` on the same restricted game;
:func:`verify_file` does all of that for a shield file. stormpy is imported lazily, where Storm
is called.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from opsrl.errors import ConfigError
from opsrl.shields.abstraction import FAIL
from opsrl.shields.game import SafetyGame, solve_safety
from opsrl.shields.prism import PrismParseError, read_prism_mdp, to_prism_mdp, write_prism
from opsrl.shields.shieldfile import read_shield_file
from opsrl.shields.synthesis import Shield

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = [
    "PRISM_MAX_STATES",
    "VERIFY_TOL",
    "VerificationReport",
    "VerifyResult",
    "compare_with_stormpy",
    "storm_prism_file",
    "to_drn",
    "verify_file",
    "verify_with_stormpy",
    "worst_case_fail",
]

VERIFY_TOL = 1e-9
"""Largest |Storm - ours| per state that :func:`verify_file` accepts."""


PRISM_MAX_STATES = 2_000
"""Above this size ``via="auto"`` hands Storm the explicit DRN format instead of PRISM text:
Storm's PRISM builder evaluates every command's guard in every state (one command per
(s, a, c) here), which is quadratic in the number of states."""


def to_drn(game: SafetyGame, fail: str = "fail") -> str:
    """The game as Storm's explicit DRN ``MDP``: every state initial, state k is Storm state k.

    Environment choices become MDP choices; a state without actions gets a self-loop (as
    Storm does for PRISM deadlocks).
    """
    fail_mask = game.label_mask(fail)
    starts = game._tri_start.tolist()
    ends = [*starts[1:], len(game.src)]
    tri_src = game.src[game._tri_start].tolist()
    n_choices = len(starts) + int(np.sum(~game.has_actions))
    lines = ["// opsrl shield-restricted safety MDP", "@type: MDP", "@parameters", "",
             "@reward_models", "", "@nr_states", str(game.n_states), "@nr_choices",
             str(n_choices), "@model"]  # fmt: skip
    dst, prob = game.dst.tolist(), game.prob.tolist()
    t = 0
    for s in range(game.n_states):
        lines.append(f"state {s} init fail" if fail_mask[s] else f"state {s} init")
        j = 0
        while t < len(starts) and tri_src[t] == s:
            lines.append(f"\taction {j}")
            lines += [f"\t\t{dst[i]} : {prob[i]!r}" for i in range(starts[t], ends[t])]
            t, j = t + 1, j + 1
        if j == 0:
            lines += ["\taction 0", f"\t\t{s} : 1"]
    return "\n".join(lines) + "\n"


def verify_with_stormpy(
    game: SafetyGame,
    allowed: NDArray[np.bool_] | None = None,
    *,
    fail: str = "fail",
    optimum: Literal["max", "min"] = "max",
    precision: float = 1e-12,
    via: Literal["auto", "prism", "drn"] = "auto",
) -> NDArray[np.float64]:
    """Per-state ``P{optimum}=? [F fail]`` of the (shield-restricted) game, computed by Storm.

    With ``via="prism"`` the restricted game is written by
    :func:`opsrl.shields.prism.to_prism_mdp` (``init true endinit`` so Storm explores every
    state), parsed with ``stormpy.parse_prism_program`` and built with state valuations that
    map Storm's states back to ``s``; ``via="drn"`` uses :func:`to_drn` and
    ``stormpy.build_model_from_drn``; ``"auto"`` picks PRISM up to ``PRISM_MAX_STATES``
    states. Storm's sound minmax solver runs at absolute ``precision``. Returns shape (S,).
    """
    import stormpy  # lazy: optional heavy dependency

    if optimum not in ("max", "min"):
        raise ValueError(f"optimum must be 'max' or 'min', got {optimum!r}")
    if via not in ("auto", "prism", "drn"):
        raise ValueError(f"via must be 'auto', 'prism' or 'drn', got {via!r}")
    if via == "auto":
        via = "prism" if game.n_states <= PRISM_MAX_STATES else "drn"
    restricted = game if allowed is None else game.restrict(allowed)
    with tempfile.TemporaryDirectory(prefix="opsrl-verify-") as tmp:
        if via == "drn":
            path = write_prism(Path(tmp) / "shielded.drn", to_drn(restricted, fail))
            model = stormpy.build_model_from_drn(str(path))
            prop = stormpy.parse_property(f'P{optimum}=? [F "{fail}"]')
        else:
            text = to_prism_mdp(restricted, all_initial=True, always_labels=(fail,))
            path = write_prism(Path(tmp) / "shielded.prism", text)
            out = storm_prism_file(path, game.n_states, fail=fail, optimum=optimum,
                                   precision=precision)  # fmt: skip
            if out is None:
                raise RuntimeError(f"Storm built another number of states for {game.n_states}")
            return out
    values = _check(stormpy, model, prop, optimum, precision)
    if model.nr_states != game.n_states:
        raise RuntimeError(f"Storm built {model.nr_states} states for a game of {game.n_states}")
    return values


def _check(stormpy: Any, model: Any, prop: Any, optimum: str, precision: float) -> FloatArray:
    """Storm's sound minmax solver at absolute ``precision``: the value in every state."""
    env = stormpy.environments.sound()
    minmax = env.solver().min_max()
    minmax.precision = stormpy.Rational(precision)
    minmax.relative_termination_criterion = False
    result = stormpy.model_checking(model, prop, only_initial_states=False, environment=env)
    return np.asarray(result.get_value_vector(), dtype=np.float64)


def storm_prism_file(
    path: str | os.PathLike[str],
    n_states: int,
    *,
    fail: str = "fail",
    optimum: Literal["max", "min"] = "max",
    precision: float = 1e-12,
) -> FloatArray | None:
    """Per-state ``P{optimum}=? [F fail]`` of a one-variable PRISM ``mdp`` file, by Storm.

    The file's states are all initial (:func:`opsrl.shields.prism.to_prism_mdp` with
    ``all_initial=True``); the result is indexed by the variable's value, None if Storm
    builds another number of states than ``n_states``.
    """
    import stormpy  # lazy: optional heavy dependency

    program = stormpy.parse_prism_program(str(path))
    options = stormpy.BuilderOptions()
    options.set_build_state_valuations()
    options.set_build_all_labels()
    model = stormpy.build_model(program, options=options)
    if model.nr_states != n_states:
        return None
    prop = stormpy.parse_property(f'P{optimum}=? [F "{fail}"]', program)
    values = _check(stormpy, model, prop, optimum, precision)
    var = program.modules[0].integer_variables[0].expression_variable
    s_of_state = np.asarray(model.state_valuations.get_int64_values(var), dtype=np.int64)
    out = np.empty(n_states)
    out[s_of_state] = values
    return out


@dataclass(frozen=True, eq=False)
class VerificationReport:
    """Storm's ``Pmax [F fail]`` under a shield against ours (1 - worst-case safety value)."""

    storm_fail: NDArray[np.float64]
    ours_fail: NDArray[np.float64]
    tol: float

    @property
    def agree(self) -> BoolArray:
        """Per state: within ``tol``, and exactly 0 (or 1) on both sides or on neither."""
        s, o = self.storm_fail, self.ours_fail
        return (np.abs(s - o) <= self.tol) & ((s == 0) == (o == 0)) & ((s == 1) == (o == 1))

    @property
    def max_abs_error(self) -> float:
        """Largest per-state disagreement."""
        return float(np.max(np.abs(self.storm_fail - self.ours_fail), initial=0.0))

    @property
    def qualitative_mismatch(self) -> NDArray[np.int64]:
        """States where one side says exactly 0 (or exactly 1) and the other does not."""
        bad = ((self.storm_fail == 0) != (self.ours_fail == 0)) | (
            (self.storm_fail == 1) != (self.ours_fail == 1)
        )
        return np.flatnonzero(bad)

    @property
    def ok(self) -> bool:
        """Agreement to ``tol`` everywhere and exactly on the qualitative states."""
        return bool(np.all(self.agree))


def compare_with_stormpy(
    game: SafetyGame,
    allowed: NDArray[np.bool_] | None = None,
    *,
    fail: str = "fail",
    tol: float = 1e-9,
    via: Literal["auto", "prism", "drn"] = "auto",
) -> VerificationReport:
    """Check Storm's ``Pmax [F fail]`` under ``allowed`` equals ``1 - `` our worst-case safety.

    Ours is :func:`opsrl.shields.game.solve_safety` with ``controller="min"`` on the restricted
    game (the agent may take any allowed action; the environment is adversarial), whose
    qualitative states are exact 0 / 1 from graph algorithms.
    """
    storm = verify_with_stormpy(game, allowed, fail=fail, optimum="max", via=via)
    return VerificationReport(storm, worst_case_fail(game, allowed, fail), tol)


def worst_case_fail(
    game: SafetyGame, allowed: BoolArray | None = None, fail: str = "fail"
) -> FloatArray:
    """Ours: ``1 -`` the worst-case safety value (``controller="min"``) under ``allowed``."""
    restricted = game if allowed is None else game.restrict(allowed)
    return 1.0 - solve_safety(restricted, fail, controller="min").value


# ---------------------------------------------------------------------- shield files
@dataclass(frozen=True)
class VerifyResult:
    """A shield file checked by :func:`verify_file`.

    Storm against ours per state, and the stored values and table against a re-solve of the
    game (``file_problem``: a ``--prism-mdp`` file that is not the shield-restricted MDP of the
    shield file).
    """

    game: SafetyGame
    shield: Shield
    report: VerificationReport
    stored_ok: bool
    table_ok: bool
    file_problem: str | None

    @property
    def storm_fail(self) -> FloatArray:
        """Storm's ``Pmax [F fail]`` under the shield, per game state."""
        return self.report.storm_fail

    @property
    def ours_fail(self) -> FloatArray:
        """``1 -`` our worst-case safety value under the shield, per game state."""
        return self.report.ours_fail

    @property
    def agree(self) -> BoolArray:
        """Per game state: Storm and ours agree (:attr:`VerificationReport.agree`)."""
        return self.report.agree

    @property
    def ok(self) -> bool:
        """Everything agrees and the files are consistent."""
        return self.report.ok and self.stored_ok and self.table_ok and not self.file_problem


def verify_file(
    path: str | os.PathLike[str], prism_mdp: str | os.PathLike[str] | None = None
) -> VerifyResult:
    """Check a shield file with Storm.

    Rebuilds the shield-restricted MDP from the file's game rows, has Storm compute
    ``Pmax [F "fail"]`` in every state (the worst an agent choosing only allowed actions, and
    the environment, can do) and compares it with :func:`worst_case_fail` on the same
    restricted game: agreement to 1e-9 and exactly on qualitative (0 / 1) states. Also
    re-solves the game and checks the stored values and table. With ``prism_mdp`` Storm
    reads that file itself (written by ``shield synth --prism``), after checking that it is
    the same restricted MDP. Raises :class:`ConfigError` for unreadable inputs.
    """
    try:
        import stormpy  # noqa: F401
    except ImportError as e:
        raise ConfigError("verify", str(path), "needs stormpy (pip install stormpy==2.0.0)") from e
    sf = read_shield_file(path)
    shield, game = sf.shield, sf.game
    restricted = game.restrict(shield.allowed)
    ours = worst_case_fail(restricted)
    problem = None
    storm: FloatArray | None = None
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
        else:
            storm = storm_prism_file(mpath, game.n_states)
            if storm is None:
                raise ConfigError(
                    "prism_mdp", str(mpath),
                    f"Storm built another number of states than the shield's {game.n_states} "
                    "(write it with `shield synth --prism`: every state initial)",
                )  # fmt: skip
    if storm is None:
        storm = verify_with_stormpy(restricted, fail=FAIL)
    sol = solve_safety(game, FAIL)
    stored_ok = bool(np.all(np.abs(sol.value - shield.value) <= VERIFY_TOL))
    table_ok = bool(np.array_equal(sol.shield_table(shield.lam), shield.allowed))
    report = VerificationReport(storm, ours, VERIFY_TOL)
    return VerifyResult(game, shield, report, stored_ok, table_ok, problem)

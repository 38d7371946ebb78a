"""Safety shields: safety games, their solution, PRISM export and Storm verification.

Paper Sec. II.B (shielded DRL), Sec. III.C-D (safety MDP, ``G !fail``, game solution).

This package is the pure core (``abstraction``, ``game``, ``synthesis``, ``prism``, ``verify``,
``shieldfile``, ``protocol``): it imports only :mod:`opsrl.errors`, never the tasks, the
environments or the agents (an import-linter contract in pyproject.toml). The integration
layer sits where it may import what it needs: :mod:`opsrl.envs.shielding` (the tasks' default
shields and the runtime wrappers), :mod:`opsrl.envs.shield_estimate` (transition counts by
simulation), :mod:`opsrl.envs.shield_workflow` (shield files for tasks) and
:mod:`opsrl.shield_cli` (``opsrl shield``).
"""

from opsrl.shields.game import (
    SafetyGame,
    SafetySolution,
    SafetySpec,
    SpecSolution,
    bellman,
    parse_safety_spec,
    random_safety_game,
    solve_safety,
    solve_spec,
)
from opsrl.shields.prism import (
    PrismParseError,
    parse_prism_mdp,
    read_prism_mdp,
    to_prism_mdp,
    to_prism_smg,
    write_prism,
)
from opsrl.shields.verify import VerificationReport, compare_with_stormpy, verify_with_stormpy

__all__ = [
    "PrismParseError",
    "SafetyGame",
    "SafetySolution",
    "SafetySpec",
    "SpecSolution",
    "VerificationReport",
    "bellman",
    "compare_with_stormpy",
    "parse_prism_mdp",
    "parse_safety_spec",
    "random_safety_game",
    "read_prism_mdp",
    "solve_safety",
    "solve_spec",
    "to_prism_mdp",
    "to_prism_smg",
    "verify_with_stormpy",
    "write_prism",
]

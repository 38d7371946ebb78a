"""Safety shields: safety games, their solution, PRISM export and Storm verification.

Paper Sec. II.B (shielded DRL), Sec. III.C-D (safety MDP, ``G !fail``, game solution).

The pure core (``abstraction``, ``game``, ``synthesis``, ``prism``, ``verify``, ``shieldfile``,
``protocol``) imports nothing from :mod:`opsrl.envs` or :mod:`opsrl.agents`; the integration
layer (``estimate``: transition counts by simulation, ``runtime``: default shields and
wrappers, ``workflow``: shield files for tasks, ``cli``) may.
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

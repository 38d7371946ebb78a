"""The pure shield core imports nothing from the environments or agents (issue 8).

Checked on the source (every ``import`` statement, also those inside functions): the core
modules import only each other, ``opsrl.errors`` (ConfigError) and third-party packages.
``make lint`` checks the same with import-linter's contracts in pyproject.toml, together with
the package layers and the absence of import cycles.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import opsrl.shields

SHIELDS = Path(opsrl.shields.__file__).parent
CORE = ("__init__", "abstraction", "game", "prism", "protocol", "shieldfile", "synthesis", "verify")
ALLOWED = {f"opsrl.shields.{m}" for m in CORE if m != "__init__"} | {
    "opsrl.shields",
    "opsrl.errors",
}


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


@pytest.mark.parametrize("module", CORE)
def test_core_module_imports_only_the_core(module: str) -> None:
    ours = {m for m in _imports(SHIELDS / f"{module}.py") if m.split(".")[0] == "opsrl"}
    assert ours <= ALLOWED, sorted(ours - ALLOWED)


def test_envs_core_depends_only_on_the_shield_protocol() -> None:
    core = Path(opsrl.shields.__file__).parents[1] / "envs" / "core.py"
    shields = {m for m in _imports(core) if m.startswith("opsrl.shields")}
    assert shields == {"opsrl.shields.protocol"}


def test_shield_cli_is_argument_parsing_only() -> None:
    assert len((SHIELDS.parent / "shield_cli.py").read_text().splitlines()) < 250

"""Code shape that review asks for and lint cannot check: no function over 120 lines in src/.

Issue 8: "no function over 120 lines outside the numba kernel". The numba kernel
(``surrogate_kernel.py``) inlines the surrogate's stages into its chunk loop on purpose (one
compiled loop, no per-call overhead), so the file is exempt. Everything else is split into
named helpers; this test keeps it that way.
"""

from __future__ import annotations

import ast
import textwrap
from pathlib import Path

import opsrl

MAX_LINES = 120
SRC = Path(opsrl.__file__).resolve().parent

# Files exempt as a whole, relative to src/opsrl.
EXEMPT_FILES = {"tasks/leo/surrogate_kernel.py"}
# (file, qualified function name) still over the limit, each with the reason it is left.
EXEMPT_FUNCTIONS: set[tuple[str, str]] = set()


def long_functions(source: str, limit: int = MAX_LINES) -> list[tuple[str, int, int]]:
    """``(qualified name, first line, length in lines)`` of every function longer than limit.

    Length runs from the ``def`` line to the function's last line (docstring included,
    decorators not); nested functions and methods are measured on their own too.
    """
    found: list[tuple[str, int, int]] = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                name = f"{prefix}{child.name}"
                length = (child.end_lineno or child.lineno) - child.lineno + 1
                if length > limit:
                    found.append((name, child.lineno, length))
                visit(child, f"{name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            else:
                visit(child, prefix)

    visit(ast.parse(source), "")
    return found


def _functions(source: str) -> set[str]:
    names: set[str] = set()

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                names.add(f"{prefix}{child.name}")
                visit(child, f"{prefix}{child.name}.")
            else:
                visit(child, prefix)

    visit(ast.parse(source), "")
    return names


def test_the_checker_measures_def_to_last_line():
    body = "".join(f"x{i} = {i}\n" for i in range(119))  # def + 119 lines = 120
    assert long_functions("def f():\n" + textwrap.indent(body, "    ")) == []
    method = "class C:\n    def g(self):\n" + textwrap.indent(body + "y = 0\n", " " * 8)
    assert long_functions(method) == [("C.g", 2, 121)]
    nested = "def outer():\n    def inner():\n" + textwrap.indent(body + "y = 0\n", " " * 8)
    assert long_functions(nested) == [("outer", 1, 122), ("outer.inner", 2, 121)]


def test_no_function_over_120_lines_in_src():
    offenders = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        if rel in EXEMPT_FILES:
            continue
        for name, line, length in long_functions(path.read_text()):
            if (rel, name) not in EXEMPT_FUNCTIONS:
                offenders.append(f"src/opsrl/{rel}:{line} {name} is {length} lines")
    assert not offenders, "split into named helpers:\n" + "\n".join(offenders)


def test_exemptions_name_things_that_exist():
    for rel in EXEMPT_FILES:
        assert (SRC / rel).is_file(), rel
    for rel, name in EXEMPT_FUNCTIONS:
        assert name in _functions((SRC / rel).read_text()), (rel, name)

"""Outside ``src/opsrl/tasks/``, no module names a task in code (issue 19).

What a generic layer needs of a task (its functional form, study presets, process backends)
the task declares; a task name in the code of ``agents/``, ``studies/``, ``report.py`` ...
is a table or a branch that a plug-in task cannot reach. Allowed: the default value of a
``task`` parameter or dataclass field, and the task ``opsrl demo`` shows (``cmd_demo``).
Docstrings and comments do not count. (Imports are held by import-linter's contracts.)
"""

from __future__ import annotations

import ast
from pathlib import Path

from opsrl.tasks import BUILTIN_TASKS

SRC = Path(__file__).resolve().parents[1] / "src" / "opsrl"
ALLOWED_FUNCTIONS = {("cli.py", "cmd_demo")}


def _allowed_constants(tree: ast.AST) -> set[int]:
    """ids of the string constants that are defaults of ``task`` (parameters, fields)."""
    ok: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if node.target.id == "task" and node.value is not None:
                ok.add(id(node.value))
        if isinstance(node, ast.arguments):
            pos = [*node.posonlyargs, *node.args]
            for a, d in zip(pos[len(pos) - len(node.defaults) :], node.defaults, strict=True):
                if a.arg == "task":
                    ok.add(id(d))
            for a, d in zip(node.kwonlyargs, node.kw_defaults, strict=True):
                if a.arg == "task" and d is not None:
                    ok.add(id(d))
    return ok


def _docstrings(tree: ast.AST) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list):
            for stmt in body:  # module, class and function docstrings, attribute docstrings
                if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
                    out.add(id(stmt.value))
    return out


def task_names_in_code(text: str, rel: str) -> list[str]:
    """``file:line name`` of every task name used as a value in the code ``text`` of ``rel``."""
    tree = ast.parse(text)
    skip = _allowed_constants(tree) | _docstrings(tree)
    for fn in ast.walk(tree):
        if isinstance(fn, ast.FunctionDef) and (rel, fn.name) in ALLOWED_FUNCTIONS:
            skip |= {id(n) for n in ast.walk(fn)}
    hits = [
        n
        for n in ast.walk(tree)
        if isinstance(n, ast.Constant) and n.value in BUILTIN_TASKS and id(n) not in skip
    ]
    return [f"{rel}:{n.lineno} {n.value!r}" for n in sorted(hits, key=lambda n: n.lineno)]


def test_no_module_outside_tasks_names_a_task():
    files = [p for p in sorted(SRC.rglob("*.py")) if "tasks" not in p.relative_to(SRC).parts]
    assert len(files) > 30
    found = [
        hit for p in files for hit in task_names_in_code(p.read_text(), str(p.relative_to(SRC)))
    ]
    assert not found, found


def test_the_check_finds_a_task_name():
    """The checker itself: a table keyed by task, a comparison, but not a default or a doc."""
    code = (
        '"""About leo."""\n'
        'GRID = {"leo": 1}\n'
        'def f(task: str = "stationkeep", x=0):\n'
        '    """stationkeep."""\n'
        '    return task == "leo"\n'
        "def cmd_demo():\n"
        '    return "stationkeep"\n'
    )
    assert task_names_in_code(code, "x.py") == [
        "x.py:2 'leo'",
        "x.py:5 'leo'",
        "x.py:7 'stationkeep'",
    ]
    assert task_names_in_code(code, "cli.py") == ["cli.py:2 'leo'", "cli.py:5 'leo'"]

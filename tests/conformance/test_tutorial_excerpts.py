"""The "Add your own task" tutorial shows the tiny test task's code verbatim (so it runs)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_add_your_own_task_excerpts_are_the_test_code():
    page = (ROOT / "docs" / "tutorials" / "add-your-own-task.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", page, flags=re.S)
    assert len(blocks) >= 5
    code = (ROOT / "tests" / "conformance" / "tiny_task.py").read_text()
    for b in blocks:
        assert b in code, b[:200]

"""README's "Add your own task" shows the tiny test task's code verbatim (so it runs)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_add_your_own_task_excerpts_are_the_test_code():
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Add your own task", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) >= 5
    code = (ROOT / "tests" / "conformance" / "tiny_task.py").read_text()
    for b in blocks:
        assert b in code, b[:200]

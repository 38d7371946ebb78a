"""Every shell and Python example of the docs is executed, or says why not (examples.py).

The static checks (a marker on every block, excerpts verbatim, a short variant after every
skipped example) run in the default suite; executing the pages is marked ``docs`` and runs
from ``make docs``.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.docs.examples import ROOT, examples, output_matches, pages, transcript

EXIT = re.compile(r"#.*\bexit (\d+)\s*$")
RUNNABLE = {"", "bash", "sh", "shell", "console", "python"}
PAGES_WITH_RUNS = [p for p in pages() if any(e.kind == "run" for e in examples(p))]


def test_every_example_carries_a_marker() -> None:
    unmarked = [e.where for p in pages() for e in examples(p) if e.kind is None]
    assert unmarked == []


def test_excerpts_are_verbatim_and_skips_say_why_and_have_a_short_variant() -> None:
    for page in pages():
        exs = examples(page)
        for i, e in enumerate(exs):
            if e.kind == "excerpt":
                assert e.code in (ROOT / e.arg).read_text(), e.where
            if e.kind == "skip":
                assert e.arg, f"{e.where}: a skipped example says why"
                if e.arg.startswith("not a command"):
                    continue
                if "tested by " in e.arg:
                    path = e.arg.split("tested by ", 1)[1].split()[0].rstrip(".,;)")
                    assert (ROOT / path).exists(), f"{e.where}: {path}"
                    continue
                nxt = exs[i + 1] if i + 1 < len(exs) else None
                assert nxt is not None and nxt.kind == "run", f"{e.where}: no short variant"
            if e.kind == "run":
                assert e.lang in RUNNABLE, f"{e.where}: cannot run a {e.lang!r} block"


def test_the_structure_check_of_shown_output_can_fail() -> None:
    printed = "time in science: 4.10 h (88.0 %)\nfailure: none\n"
    assert output_matches(["time in science: 4.30 h (90.5 %)", "failure: none"], printed) == []
    assert output_matches(["failure: battery_empty"], printed) == ["failure: battery_empty"]
    assert output_matches(["time in ... (90.5 %)"], printed) == []


def _env(work: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), str(ROOT), env.get("PYTHONPATH", "")])
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env['PATH']}"
    env["COLUMNS"] = "200"
    return env


def _run(cmd: list[str], work: Path, where: str, expect: int = 0, timeout_s: float = 600) -> str:
    r = subprocess.run(cmd, cwd=work, env=_env(work), capture_output=True, text=True,
                       timeout=timeout_s, check=False)  # fmt: skip
    out = r.stdout + r.stderr
    assert r.returncode == expect, f"{where}: exit {r.returncode}, not {expect}\n{out[-4000:]}"
    return out


@pytest.mark.docs
@pytest.mark.parametrize("page", PAGES_WITH_RUNS, ids=lambda p: str(p.relative_to(ROOT / "docs")))
def test_page_examples_run_top_to_bottom(page: Path, tmp_path: Path) -> None:
    # .venv/bin/opsrl in the examples is this interpreter's environment
    (tmp_path / ".venv").symlink_to(Path(sys.executable).parent.parent)
    for e in examples(page):
        if e.kind != "run":
            continue
        if e.lang == "python":
            _run([sys.executable, "-c", e.code], tmp_path, e.where)
            continue
        steps = transcript(e.code)
        if not steps:  # plain commands, one script
            _run(["bash", "-euo", "pipefail", "-c", e.code], tmp_path, e.where)
            continue
        for cmd, shown in steps:
            if cmd.lstrip().startswith("#"):
                continue
            m = EXIT.search(cmd)  # a command shown with "# ... exit N" exits N
            expect = int(m.group(1)) if m else 0
            printed = _run(["bash", "-c", cmd], tmp_path, f"{e.where}: {cmd}", expect)
            assert output_matches(shown, printed) == [], f"{e.where}: {cmd}\n{printed}"

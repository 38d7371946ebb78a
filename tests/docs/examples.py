"""The docs' code examples and their markers (``tests/docs/test_examples.py`` runs them).

Every fenced block of ``docs/**/*.md`` carries a marker on the line just above it:

* ``<!-- example: run -->``: executed, in page order, in one working directory per page
  (a shell block with bash, ``.venv/bin/opsrl`` being this interpreter's environment; a
  ``python`` block with this interpreter). Lines of a shell block that start with ``$ `` are
  the commands and the other lines their printed output, which the test checks by structure:
  each shown line, numbers blanked, is a line of what the command printed (``...`` elides).
* ``<!-- example: excerpt PATH -->``: a verbatim excerpt of the repository file PATH (the
  test checks it is), run by that file's own tests.
* ``<!-- example: skip REASON -->``: not executed, e.g. a one-hour preset; the REASON says
  why, and the next example of the page is its short variant (a ``run`` block), unless the
  reason starts with ``not a command`` or names the test that runs it (``tested by PATH``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
FENCE = re.compile(r"^```(\w*)\s*$")
MARKER = re.compile(r"^<!-- example: (run|excerpt|skip)(?: (.*?))? -->$")
NUMBER = re.compile(r"[-+]?\d[\d.,:eE+-]*")


@dataclass(frozen=True)
class Example:
    """One fenced block of a page, with its marker (``kind`` None when it has none)."""

    page: Path
    line: int  # 1-based line of the opening fence
    lang: str
    code: str
    kind: str | None
    arg: str

    @property
    def where(self) -> str:
        """``docs/PAGE:LINE`` for messages."""
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def examples(page: Path) -> list[Example]:
    """The fenced blocks of one page in order."""
    lines = page.read_text().splitlines()
    out, i = [], 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        end = next(j for j in range(i + 1, len(lines)) if lines[j].strip() == "```")
        mk = MARKER.match(lines[i - 1].strip()) if i > 0 else None
        kind, arg = (mk.group(1), mk.group(2) or "") if mk else (None, "")
        out.append(Example(page, i + 1, m.group(1), "\n".join(lines[i + 1 : end]) + "\n",
                           kind, arg))  # fmt: skip
        i = end + 1
    return out


def pages() -> list[Path]:
    """Every Markdown page of the site."""
    return sorted(DOCS.rglob("*.md"))


def transcript(code: str) -> list[tuple[str, list[str]]]:
    """``(command, shown output lines)`` of a block with ``$`` prompts."""
    steps: list[tuple[str, list[str]]] = []
    for line in code.splitlines():
        if line.startswith("$ "):
            steps.append((line[2:], []))
        elif steps and line.strip():
            steps[-1][1].append(line)
    return steps


def shape(line: str) -> str:
    """A line with its numbers blanked and its spacing collapsed: what is checked exactly."""
    return " ".join(NUMBER.sub("#", line).split())


def output_matches(shown: list[str], printed: str) -> list[str]:
    """The shown lines whose shape is no printed line's (``...`` elides any text)."""
    have = [shape(x) for x in printed.splitlines()]
    missing = []
    for s in shown:
        pat = re.compile(".*".join(re.escape(p) for p in shape(s).split("...")) + "$")
        if not any(pat.match(h) for h in have):
            missing.append(s)
    return missing

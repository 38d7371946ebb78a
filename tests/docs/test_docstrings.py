"""The API reference leaves no public name undocumented, and documents every module.

mkdocstrings renders what griffe loads; this test loads the package with griffe too (static
analysis, as the site's build does) and checks that every public module, class, function
and method it finds (griffe's ``is_public``: no leading underscore, or listed in
``__all__``) carries a docstring, and that every module of ``src/opsrl`` sits under one of
the ``::: module`` directives of ``docs/reference/api/`` (which render their submodules).
Attributes and magic methods (as ruff's D105 / D107 say) are
not required to have one. README, too: at most 8,000 characters.
"""

from __future__ import annotations

import re

import griffe
import pytest

from tests.docs.examples import DOCS, ROOT

KINDS = (griffe.Kind.MODULE, griffe.Kind.CLASS, griffe.Kind.FUNCTION)


@pytest.fixture(scope="module")
def package() -> griffe.Module:
    pkg = griffe.load("opsrl", search_paths=[str(ROOT / "src")], resolve_aliases=False)
    assert isinstance(pkg, griffe.Module)
    return pkg


def _public(obj: griffe.Object) -> list[griffe.Object]:
    out = []
    for member in obj.members.values():
        if member.is_alias or member.kind not in KINDS or not member.is_public:
            continue
        if member.name.startswith("__"):  # magic methods: the class documents them (D105/D107)
            continue
        out.append(member)
        out += _public(member)
    return out


def test_every_public_name_has_a_docstring(package: griffe.Module) -> None:
    names = [package, *_public(package)]
    assert len(names) > 300  # the whole package was found
    undocumented = [o.path for o in names if not (o.docstring and o.docstring.value.strip())]
    assert undocumented == []


def test_every_module_is_in_the_api_reference(package: griffe.Module) -> None:
    roots = set()
    for page in (DOCS / "reference" / "api").glob("*.md"):
        roots |= set(re.findall(r"^::: ([\w.]+)\s*$", page.read_text(), re.M))
    modules = [m.path for m in _public(package) if m.kind is griffe.Kind.MODULE]
    missing = [m for m in modules if not any(m == r or m.startswith(r + ".") for r in roots)]
    assert missing == []


def test_readme_is_a_front_door() -> None:
    text = (ROOT / "README.md").read_text()
    assert len(text) <= 8000, len(text)
    # no dated measurement: a date (2026-12-21) is a measurement tied to one day's machine
    assert re.search(r"\b20\d\d-\d\d-\d\d\b", text) is None

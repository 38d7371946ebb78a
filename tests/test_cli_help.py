"""Every option of every ``opsrl`` subcommand and task tool has a help text with its default."""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Iterator

import pytest

from opsrl.cli import build_parser
from opsrl.tasks.base import loaded_tasks


def _walk(
    parser: argparse.ArgumentParser, path: str
) -> Iterator[tuple[str, argparse.ArgumentParser]]:
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from _walk(child, f"{path} {name}")


def _tool_parsers() -> Iterator[tuple[str, argparse.ArgumentParser]]:
    """The parsers of the task tools (``opsrl gap leo``): their modules' ``build_parser``."""
    for task in loaded_tasks():
        for name, tool in task.tools.items():
            module = importlib.import_module(tool.target.split(":")[0])
            assert hasattr(module, "build_parser"), f"{tool.target}: no build_parser()"
            yield f"opsrl {name} {task.name}", module.build_parser()


def _problems(path: str, parser: argparse.ArgumentParser) -> list[str]:
    """Options without help, or with a default that their help does not show."""
    bad = []
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction | argparse._SubParsersAction):
            continue
        name = "/".join(action.option_strings) or action.dest
        help_text = action.help or ""
        if not help_text.strip() or help_text == argparse.SUPPRESS:
            bad.append(f"{path} {name}: no help")
            continue
        default = action.default
        if default is None or default is False or default == argparse.SUPPRESS:
            continue
        if "%(default)" in help_text or ("default: none" in help_text and default in ([], ())):
            continue
        bad.append(f"{path} {name}: default {default!r} not shown in its help {help_text!r}")
    return bad


def _all_parsers() -> list[tuple[str, argparse.ArgumentParser]]:
    return [*_walk(build_parser(), "opsrl"), *_tool_parsers()]


def test_every_option_has_help_with_its_default() -> None:
    parsers = _all_parsers()
    assert len(parsers) >= 15  # opsrl, its commands, shield's and study's, the task tools
    bad = [p for path, parser in parsers for p in _problems(path, parser)]
    assert not bad, "\n".join(bad)


def test_every_help_renders() -> None:
    """``--help`` of every parser formats (a stray ``%`` in a help text would raise)."""
    for path, parser in _all_parsers():
        text = parser.format_help()
        assert path.split()[-1] in text or parser.prog in text


def test_the_check_catches_what_it_should() -> None:
    """The walker flags a missing help and an unshown default (the test can fail)."""
    p = argparse.ArgumentParser(prog="x")
    p.add_argument("--a", default=3, help="no default shown")
    p.add_argument("--b")
    p.add_argument("--c", default=3, help="shown (default: %(default)s)")
    p.add_argument("--d", action="append", default=[], help="repeatable (default: none)")
    p.add_argument("--e", action="store_true", help="a flag")
    assert [s.split(":")[0] for s in _problems("x", p)] == ["x --a", "x --b"]


@pytest.mark.parametrize("argv", [["study", "sensitivity", "--help"], ["compare", "--help"]])
def test_study_help_prints_defaults(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        build_parser().parse_args(argv)
    out = " ".join(capsys.readouterr().out.split())
    assert "(default: quick)" in out
    if argv[0] == "study":
        assert "(default: local)" in out and "(default: jax)" in out

"""MkDocs hooks: the pages' generated parts (``make docs``; ``mkdocs.yml`` names this file).

A page asks for a generated part with a placeholder line ``<!-- opsrl: NAME [ARG] -->``; the
hook replaces it at build time, so no figure, option or schema field is ever typed twice:

* ``cli``: the CLI reference, walked from the parser :func:`opsrl.cli.build_parser` builds.
* ``leo_gap_table``: the surrogate-vs-Basilisk gap table of ``bench/results/leo_gap.json``,
  rendered by the gap tool's own :func:`opsrl.tasks.leo.gap.markdown_table`.
* ``basilisk_robustness_table`` / ``basilisk_robustness_bound``: the robustness study's
  Basilisk grid of ``bench/results/basilisk_robustness.json``.
* ``bench_tables``: one table per other ``bench/results/*.json`` (machine, date, command).
* ``schema PATH``: a file format from its JSON Schema (a table of fields, then the schema).
* ``include PATH``: a file of the repository, verbatim (the changelog).
* ``table4 NAME``: paper Table 4 of ``bench/results/table4/NAME.json`` (written by
  ``bench/table4.py``), as :class:`opsrl.results.compare.CompareResult` renders ``table4.md``,
  with the command, machine, date and wall time that produced it.

An unknown placeholder is an error, so ``mkdocs build --strict`` fails on a typo.
"""

from __future__ import annotations

import argparse
import functools
import json
import re
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
PLACEHOLDER = re.compile(r"<!-- opsrl: ([a-z0-9_]+)(?: ([^ ]+))? -->")
AGENTS = ("heuristic", "GA timeline", "PPO", "shielded PPO")
# files rendered by their own placeholder rather than by bench_tables
OWN_PLACE = {"leo_gap.json", "basilisk_robustness.json"}
TABLE4 = RESULTS / "table4"


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _provenance(doc: dict[str, Any]) -> str:
    machine = doc.get("machine", {})
    desc = ", ".join(f"{k} {v}" for k, v in machine.items()) if machine else "not recorded"
    lines = [f"*Machine*: {desc}; *date*: {doc.get('date', 'not recorded')}"]
    if "command" in doc:
        lines.append(f"*command*: `{doc['command']}`")
    return "; ".join(lines) + "."


def load_result(name: str) -> dict[str, Any]:
    """One recorded result file of ``bench/results/``."""
    return json.loads((RESULTS / name).read_text())


def leo_gap_table() -> str:
    """The recorded gap table, as ``opsrl gap leo --corners --markdown`` prints it."""
    from opsrl.tasks.leo import gap

    doc = load_result("leo_gap.json")
    return (
        gap.markdown_table(doc["results"])
        + f"\nFrom `bench/results/leo_gap.json`. {_provenance(doc)}\n"
    )


def basilisk_robustness_rows(doc: dict[str, Any]) -> list[list[str]]:
    """The Basilisk grid's cells: ``surrogate / basilisk (difference)`` and F when both failed."""
    rows = []
    for r in doc["rows"]:
        cells = [str(r["mass_kg"]), str(r["load_w"])]
        for a in AGENTS:
            c = r["agents"][a]
            d = c["difference"]
            diff = "0.0000" if d == 0 else f"{d:+.4f}"
            cells.append(
                f"{c['surrogate']:.4f} / {c['basilisk']:.4f} ({diff})"
                + (" F" if c["failed_on_both"] else "")
            )
        rows.append(cells)
    return rows


def basilisk_robustness_table() -> str:
    """The robustness study's surrogate-vs-Basilisk table (markdown)."""
    doc = load_result("basilisk_robustness.json")
    head = "| mass kg | load W | " + " | ".join(AGENTS) + " |\n" + "|---" * (2 + len(AGENTS))
    body = "".join("\n| " + " | ".join(c) + " |" for c in basilisk_robustness_rows(doc))
    return (
        head
        + "|"
        + body
        + f"\n\nFrom `bench/results/basilisk_robustness.json`. {_provenance(doc)}\n"
    )


def _flat(prefix: str, value: Any, out: dict[str, str]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flat(f"{prefix}: {k}" if prefix else str(k), v, out)
    elif isinstance(value, list):
        out[prefix] = (
            json.dumps(value)
            if len(value) <= 3 and len(json.dumps(value)) < 60
            else (f"{len(value)} values")
        )
    elif isinstance(value, float):
        out[prefix] = f"{value:.4g}"
    else:
        out[prefix] = str(value)


def bench_table(name: str, doc: dict[str, Any]) -> str:
    """One recorded benchmark: its provenance, then per entry of its ``rows`` their figures.

    A row's plain settings (task, trainer, timesteps, ...) label it; its nested figures
    (medians, summaries) are listed one per line; per-run figures stay in the file.
    """
    parts = [f"### `bench/results/{name}`\n\n", _provenance(doc)]
    if "note" in doc:
        parts.append(f"\n\n{doc['note']}")
    lines = []
    for r in doc.get("rows", []):
        label = ", ".join(
            f"{k} {v}" for k, v in r.items() if not isinstance(v, dict | list) and k != "command"
        )
        flat: dict[str, str] = {}
        _flat("", {k: v for k, v in r.items() if isinstance(v, dict) and k != "runs"}, flat)
        if "command" in r:
            flat = {"command": f"`{r['command']}`", **flat}
        lines += [f"| {_cell(label)} | {_cell(k)} | {_cell(v)} |" for k, v in flat.items()]
    if lines:
        parts.append("\n\n| row | figure | value |\n|---|---|---|\n" + "\n".join(lines) + "\n")
    return "".join(parts) + "\n"


def bench_tables() -> str:
    """A table per recorded benchmark file (those with their own placeholder excepted)."""
    files = sorted(p for p in RESULTS.glob("*.json") if p.name not in OWN_PLACE)
    return "\n".join(bench_table(p.name, json.loads(p.read_text())) for p in files)


def _action_row(action: argparse.Action, fmt: argparse.HelpFormatter) -> str:
    flags = ", ".join(f"`{s}`" for s in action.option_strings) or f"`{action.dest}`"
    if action.metavar is not None:
        flags += f" `{action.metavar}`"
    elif action.option_strings and action.nargs != 0:
        flags += f" `{action.dest.upper()}`"
    text = fmt._expand_help(action) if action.help else ""
    req = "yes" if action.required or not action.option_strings else ""
    return f"| {flags} | {_cell(text)} | {req} |"


def _parser_section(name: str, parser: argparse.ArgumentParser, level: int) -> list[str]:
    # a fixed width, so the page does not depend on the terminal that built it
    parser.formatter_class = functools.partial(argparse.HelpFormatter, width=88)
    fmt = parser._get_formatter()
    out = [f"{'#' * level} `{name}`\n"]
    if parser.description:
        out.append(parser.description.strip() + "\n")
    out.append("```text\n" + parser.format_usage().strip() + "\n```\n")
    subs: list[argparse._SubParsersAction[argparse.ArgumentParser]] = []
    rows = []
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            subs.append(a)
        elif not isinstance(a, argparse._HelpAction):
            rows.append(_action_row(a, fmt))
    if rows:
        out.append("| option | meaning | required |\n|---|---|---|\n" + "\n".join(rows) + "\n")
    for s in subs:
        helps = {c.dest: c.help for c in s._choices_actions}
        for sub_name, sub in s.choices.items():
            if helps.get(sub_name) and not sub.description:
                sub.description = helps[sub_name]
            out += _parser_section(f"{name} {sub_name}", sub, min(level + 1, 4))
    return out


def cli_reference() -> str:
    """Every subcommand and option of ``opsrl``, walked from the parser itself."""
    from opsrl.cli import build_parser

    return "\n".join(_parser_section("opsrl", build_parser(), 2))


def schema_section(rel: str) -> str:
    """A file format: its JSON Schema's top-level fields as a table, then the schema itself."""
    schema = json.loads((ROOT / rel).read_text())
    out = [f"Schema: `{rel}`" + (f" (`{schema['$id']}`)" if "$id" in schema else "") + ".\n"]
    if "description" in schema:
        out.append(schema["description"] + "\n")
    props = schema.get("properties", {})
    if props:
        req = set(schema.get("required", []))
        out.append("| field | type | required | meaning |\n|---|---|---|---|")
        for k, v in props.items():
            typ = v.get("type", "const" if "const" in v else ("enum" if "enum" in v else ""))
            if "const" in v:
                typ = f"`{json.dumps(v['const'])}`"
            out.append(
                f"| `{k}` | {_cell(typ)} | {'yes' if k in req else ''} "
                f"| {_cell(v.get('description', ''))} |"
            )
    out.append(
        '\n??? note "The whole schema"\n\n    ```json\n'
        + "\n".join("    " + line for line in json.dumps(schema, indent=2).splitlines())
        + "\n    ```\n"
    )
    return "\n".join(out) + "\n"


def table4(name: str) -> str:
    """A recorded comparison's Table 4, verdicts and Fig. 9 line, with its provenance."""
    from opsrl.results.compare import CompareResult

    doc = json.loads((TABLE4 / f"{name}.json").read_text())
    res = CompareResult.from_json(doc["results"])
    if doc.get("command") is None:
        doc = {k: v for k, v in doc.items() if k != "command"}
    wall = doc.get("wall_s")
    timing = (
        "wall time not recorded"
        if wall is None
        else (
            f"{wall / 60:.1f} min wall, load average "
            f"{doc['load_1min_before']:.1f} before / {doc['load_1min_after']:.1f} after"
            + (" (this call resumed an earlier one)" if doc.get("resumed") else "")
        )
    )
    note = f" {doc['note']}" if doc.get("note") else ""
    return (
        f"{_provenance(doc)} {timing}.{note} From `bench/results/table4/{name}.json`.\n\n"
        + res.table4().to_markdown()
    )


def render(name: str, arg: str | None) -> str:
    """The markdown a placeholder stands for (ValueError for an unknown one)."""
    simple = {
        "cli": cli_reference,
        "leo_gap_table": leo_gap_table,
        "basilisk_robustness_table": basilisk_robustness_table,
        "basilisk_robustness_bound": lambda: (
            f"{load_result('basilisk_robustness.json')['stated_bound']:.4f}"
        ),
        "bench_tables": bench_tables,
    }
    if name in simple and arg is None:
        return simple[name]()
    if name == "schema" and arg is not None:
        return schema_section(arg)
    if name == "table4" and arg is not None:
        return table4(arg)
    if name == "include" and arg is not None:
        text = (ROOT / arg).read_text()
        return re.sub(r"^# .*\n", "", text, count=1)  # the page carries its own title
    raise ValueError(f"unknown docs placeholder <!-- opsrl: {name} {arg or ''} -->")


def expand(markdown: str) -> str:
    """Every placeholder of a page replaced by what it stands for."""
    out = PLACEHOLDER.sub(lambda m: render(m.group(1), m.group(2)), markdown)
    if "<!-- opsrl:" in out:  # a placeholder the pattern does not read would vanish silently
        bad = out[out.index("<!-- opsrl:") :].split("-->", 1)[0]
        raise ValueError(f"malformed docs placeholder {bad}-->")
    return out


def on_page_markdown(markdown: str, **kwargs: Any) -> str:
    """MkDocs hook: expand a page's placeholders."""
    return expand(markdown)

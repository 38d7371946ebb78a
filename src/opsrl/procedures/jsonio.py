"""Reading user JSON as data: size-bounded, parsed, validated against a published JSON Schema.

Every error is one :class:`ConfigError` naming the file, the JSON path of the offending
field (``decisions[3].mode``) and its value; nothing is executed or unpickled.
"""

from __future__ import annotations

import functools
import json
from importlib import resources
from pathlib import Path
from typing import Any

from opsrl.shields.shieldfile import json_path
from opsrl.tasks.base import ConfigError

MAX_JSON_BYTES = 64 * 1024 * 1024
"""Largest JSON file read (64 MiB, about 10^5 decisions of a procedure); checked before reading."""


def read_json(path: Path, field: str, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """The parsed JSON of ``path``, refused unread when larger than ``max_bytes``.

    Args:
        path: the file.
        field: the option it came from, for messages (``procedure``, ``start``).
        max_bytes: size bound [bytes].

    Raises:
        ConfigError: missing, too large, binary, not UTF-8 or not JSON.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError as e:
        raise ConfigError(field, str(path), "file not found") from e
    except OSError as e:
        raise ConfigError(field, str(path), f"cannot read: {e.strerror or e}") from e
    if not path.is_file():
        raise ConfigError(field, str(path), "not a regular file")
    if size > max_bytes:
        raise ConfigError(field, str(path), f"{size:,} bytes: larger than {max_bytes:,}")
    data = path.read_bytes()
    if b"\0" in data:
        raise ConfigError(field, str(path), "binary file (NUL byte), not JSON")
    try:
        return json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise ConfigError(field, str(path), f"not UTF-8: {e}") from e
    except json.JSONDecodeError as e:
        raise ConfigError(field, str(path), f"not valid JSON: {e}") from e


@functools.cache
def load_schema(resource: str) -> dict[str, Any]:
    """A JSON Schema shipped as package data, named ``"package:file.json"``."""
    package, _, name = resource.partition(":")
    schema: dict[str, Any] = json.loads(resources.files(package).joinpath(name).read_text())
    return schema


def validate(doc: Any, resource: str, where: str, prefix: str = "") -> None:
    """ConfigError naming ``where``, the JSON path and value of the first schema violation.

    Args:
        doc: the parsed document.
        resource: its schema (``"package:file.json"``, see :func:`load_schema`).
        where: the file name (or a description) for the message.
        prefix: JSON path of ``doc`` inside its file (``start`` for a procedure's start).
    """
    from jsonschema import Draft202012Validator

    validator = Draft202012Validator(load_schema(resource))
    errors = sorted(validator.iter_errors(doc), key=lambda e: (len(e.absolute_path), e.message))
    if not errors:
        return
    e = errors[0]
    path = json_path([*([prefix] if prefix else []), *e.absolute_path])
    value = e.instance if not isinstance(e.instance, dict | list) else "..."
    if e.validator == "required" or e.validator == "additionalProperties":
        value = "..."
    raise ConfigError(f"{where}: {path}", value, e.message)

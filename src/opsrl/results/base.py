"""Reading helpers shared by the result types: one ConfigError naming what is missing."""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from typing import Any

from opsrl.errors import ConfigError


def slug(name: str) -> str:
    """``name`` lower-cased with runs of other characters as ``-`` (an agent's part files)."""
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")


def need(doc: Any, key: str, where: str) -> Any:
    """``doc[key]``, or a ConfigError naming ``where`` and the missing key."""
    if not isinstance(doc, Mapping):
        raise ConfigError(where, type(doc).__name__, "expected a JSON object")
    if key not in doc:
        raise ConfigError(where, sorted(doc), f"missing key {key!r}")
    return doc[key]


def opt_float(x: Any) -> float | None:
    """``x`` as a float, None kept."""
    return None if x is None else float(x)


def plain(x: Any) -> Any:
    """``x`` as JSON reads it back (tuples as lists): what a result holds once written."""
    return json.loads(json.dumps(x))

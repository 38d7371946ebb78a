"""The one error type for bad user input, at the bottom of every layer.

Every module that validates what a user hands us (configs, parameters, shield, PRISM and run
files) raises :class:`ConfigError`; the command line maps it to one message and exit code 2.
"""

from __future__ import annotations

__all__ = ["ConfigError"]


class ConfigError(ValueError):
    """Bad user input: names the offending field and value. The CLI maps it to exit code 2."""

    def __init__(self, field: str, value: object, why: str) -> None:
        self.field, self.value, self.why = field, value, why
        super().__init__(f"{field}={value!r}: {why}")

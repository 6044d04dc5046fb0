"""Errors of the Reaction Template library, rooted in the project's one exception tree."""

from __future__ import annotations

from common.errors import ConfigError

__all__ = ["FieldPath", "RtError", "RtFileError", "show"]

FieldPath = tuple[str | int, ...]
"""A field of an RT file: ``("parameters", "actions", "pour", "args", 0)``."""


def show(path: FieldPath) -> str:
    """``("parameters", "actions", "pour", "args", 0)`` -> ``parameters.actions.pour.args[0]``."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


class RtError(ConfigError):
    """An RT is invalid at field ``path``; the loader adds the file and the line.

    Raised by the checks that run after the schema (grammar, function names,
    parameters, ladders), so every error reaches the user in the same form.
    """

    def __init__(self, path: FieldPath, message: str) -> None:
        super().__init__(f"{show(path) or '(top level)'}: {message}")
        self.path = path
        self.message = message


class RtFileError(ConfigError):
    """An RT file is refused: ``<file>:<line>: <field path>: <what was expected>``."""

    def __init__(self, file: str, line: int, path: str, message: str) -> None:
        where = f"{file}:{line}" if line else file
        super().__init__(f"{where}: {path}: {message}" if path else f"{where}: {message}")
        self.file = file
        self.line = line
        self.path = path
        self.message = message

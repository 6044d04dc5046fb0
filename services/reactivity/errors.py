"""Errors of the Reaction Template library, rooted in the project's one exception tree.

They are the shared file errors of :mod:`common.yamlfile` under the RT library's own names.
"""

from __future__ import annotations

from common.yamlfile import FieldError, FieldPath, FileError, show

__all__ = ["FieldPath", "RtError", "RtFileError", "show"]


class RtError(FieldError):
    """An RT is invalid at field ``path``; the loader adds the file and the line.

    Raised by the checks that run after the schema (grammar, function names,
    parameters, ladders), so every error reaches the user in the same form.
    """


class RtFileError(FileError):
    """An RT file is refused: ``<file>:<line>: <field path>: <what was expected>``."""

"""What the commands print on stderr and exit with: one console, the exit codes, an error line, progress.

An error is one line, ``error: <what is wrong and what to do>``; the text is the user's or the program's,
never rich markup, so ``[low, high]`` in a message is printed as it is. Tables are :class:`Table`: at 80
columns a cell folds onto more lines instead of being cut short, and its text is never read as markup.
"""

from __future__ import annotations

from typing import Any

import rich.table
import typer
from rich.console import Console, RenderableType
from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

__all__ = [
    "FAILED",
    "INTERRUPTED",
    "NO_STACK",
    "USAGE",
    "Table",
    "err",
    "fail",
    "out",
    "print_error",
    "print_warning",
    "progress",
    "refuse",
]

FAILED, USAGE, NO_STACK, INTERRUPTED = 1, 2, 3, 130
"""Exit statuses: the work failed at run time; an option or a file refused; the stack did not come up
or answer, or the work stopped early; Ctrl-C."""

err = Console(stderr=True, soft_wrap=True, highlight=False, markup=False)
"""Resolves ``sys.stderr`` when it writes, so a test runner that swaps it sees the errors. Text is printed
as it is; a style is asked for with ``markup=True`` around escaped text."""
out = Console(markup=False, highlight=False, soft_wrap=True)
"""What the commands print on stdout (it too resolves ``sys.stdout`` when it writes); a long line is left
whole for the terminal to wrap, so a path can be copied as it is."""


class Table(rich.table.Table):
    """A rich table for text a terminal of any width shows whole: a column too narrow for a word folds
    it onto the next line rather than cutting it with an ellipsis, and a plain ``str`` cell or title is
    shown as it is (a styled cell is a :class:`~rich.text.Text`)."""

    def __init__(self, *headers: str, title: str | None = None, **options: Any) -> None:
        super().__init__(*headers, title=None if title is None else Text(title), **options)

    def add_column(self, header: RenderableType = "", *args: Any, **options: Any) -> None:
        super().add_column(header, *args, **{"overflow": "fold", **options})

    def add_row(self, *cells: RenderableType | None, **options: Any) -> None:
        super().add_row(*(Text(c) if isinstance(c, str) else c for c in cells), **options)


def print_error(message: str) -> None:
    """``error: message`` on stderr, the message as it is (not read as markup)."""
    err.print(f"[red]error:[/red] {escape(message)}", markup=True)


def print_warning(message: str) -> None:
    """``warning: message`` on stderr, the message as it is."""
    err.print(f"[yellow]warning:[/yellow] {escape(message)}", markup=True)


def fail(message: str, code: int = FAILED) -> typer.Exit:
    """Say why on stderr; the exit (status ``code``) to raise."""
    print_error(message)
    return typer.Exit(code)


def refuse(message: str) -> typer.Exit:
    """Say why on stderr; the exit (status :data:`USAGE`) to raise."""
    return fail(message, USAGE)


def progress(note: str, *, console: Console = err, redirect: bool = True) -> Progress:
    """A bar of description, done of total, ``note`` (a format of the task's fields, such as
    ``{task.fields[ok]} succeeded``), elapsed and remaining time; ``redirect`` puts what is printed
    meanwhile above it."""
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn(note),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        redirect_stdout=redirect,
        redirect_stderr=redirect,
    )

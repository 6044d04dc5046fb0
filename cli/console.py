"""What the commands print on stderr and exit with: one console, the exit codes, a refusal, a progress bar."""

from __future__ import annotations

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

__all__ = ["NO_STACK", "USAGE", "err", "progress", "refuse"]

USAGE, NO_STACK = 2, 3
"""Exit statuses: an option or a file refused; the stack did not come up or answer, or the work
stopped early."""

err = Console(stderr=True, soft_wrap=True, highlight=False)
"""Resolves ``sys.stderr`` when it writes, so a test runner that swaps it sees the errors."""


def refuse(message: str) -> typer.Exit:
    """Say why on stderr; the exit (status :data:`USAGE`) to raise."""
    err.print(f"[red]error:[/red] {message}")
    return typer.Exit(USAGE)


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

"""``rtamp``: the one command line for everything a user does with a stack.

Each concern lives in its own module and adds its commands to the app here. :func:`run` is the one
place an error becomes what the user sees: one line on stderr saying what is wrong and what to do, and
an exit status (2 for a usage error: an option, an argument, an input file or an output path refused;
1 for a failure at run time; 130 for Ctrl-C; a command may document one of its own, such as 3 for a
stack that did not come up or answer). ``--debug``, anywhere on the line, or ``RTAMP_DEBUG=1``, prints
the traceback above it.
"""

from __future__ import annotations

import errno
import os
import sys
import traceback
from collections.abc import Sequence

import typer
from typer._click import exceptions as click_errors

import cli.lfd
from cli import (
    access,
    bench,
    campaign,
    demo,
    detector,
    graph,
    introspect,
    plan,
    recording,
    rt,
    run,
    stack,
    teleop,
    twin,
)
from cli.console import FAILED, INTERRUPTED, USAGE, print_error
from common.errors import InputError, RtampError

__all__ = ["app", "main", "run_command"]

DEBUG = "--debug"

app = typer.Typer(
    name="rtamp",
    help=f"reactive-tamp: Reaction Templates for plan-based robots. Add {DEBUG} to any command to see the "
    "traceback of an error.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

COMMANDS = (stack, access, introspect, recording, bench, demo, twin, rt, plan, teleop, run, campaign)
COMMANDS += (detector, graph)
for module in COMMANDS:
    module.register(app)
cli.lfd.register(app)


def run_command(argv: Sequence[str] | None = None) -> int:
    """Run one ``rtamp`` command line; its exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    debug = DEBUG in args or os.environ.get("RTAMP_DEBUG") == "1"
    args = [arg for arg in args if arg != DEBUG]
    try:
        code = app(args, prog_name="rtamp", standalone_mode=False)
    except click_errors.NoArgsIsHelpError as shown:
        print(shown.ctx.get_help())
        return 0
    except click_errors.UsageError as error:
        return _report(error, f"{error.format_message()} (see `{_command(error)} --help`)", USAGE, debug)
    except click_errors.ClickException as error:
        return _report(error, error.format_message(), error.exit_code, debug)
    except (typer.Abort, KeyboardInterrupt) as error:
        return _report(error, "interrupted", INTERRUPTED, debug)
    except InputError as error:
        return _report(error, str(error), USAGE, debug)
    except RtampError as error:
        return _report(error, str(error), FAILED, debug)
    except OSError as error:
        return _report(error, _os_error(error), FAILED, debug)
    except Exception as error:
        why = f"internal error: {type(error).__name__}: {error} (run again with {DEBUG} for the traceback)"
        return _report(error, why, FAILED, debug)
    return code if isinstance(code, int) else 0


def main() -> None:
    sys.exit(run_command())


def _report(error: BaseException, message: str, code: int, debug: bool) -> int:
    if debug:
        traceback.print_exception(error)
    print_error(message)
    return code


def _command(error: click_errors.UsageError) -> str:
    return error.ctx.command_path if error.ctx is not None else "rtamp"


_CHOOSE_ANOTHER = {errno.ENOTDIR, errno.EACCES, errno.EPERM, errno.EROFS, errno.EISDIR, errno.ENOSPC}
"""Reasons a path cannot be written that another path would cure."""


def _os_error(error: OSError) -> str:
    """``cannot use runs/x.mcap: Permission denied (choose another path)``: the file and the system's
    reason, without the errno."""
    where = f" {error.filename}" if error.filename else ""
    advice = " (choose another path)" if error.errno in _CHOOSE_ANOTHER else ""
    return f"cannot use{where}: {error.strerror or error}{advice}"

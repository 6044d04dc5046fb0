"""Every shell command in the README runs as written, on a fresh scratch directory.

The README's fenced ``sh`` blocks are its commands, one a line. Those of a ``sh long`` block take longer
than a test run may (the test suite itself, campaigns of minutes): each is checked to be a command line
that ``rtamp`` (or ``make``) accepts, its options included, without running it. Every other command runs
in order, through the shell, in a scratch directory where only ``RTAMP_ROUTER`` is set (to a free port,
so the README's ``rtamp up`` cannot meet another stack), and must exit 0. A stack a block leaves up is
taken down afterwards, whatever happened.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import typer

from cli.main import app
from common.procs import ROOT, free_port

README = ROOT / "README.md"
BIN = Path(sys.executable).parent
_FENCE = re.compile(r"^```(\S*)(?: (\w+))?\n(.*?)^```$", re.M | re.S)


def blocks() -> list[tuple[bool, list[str]]]:
    """``(long, commands)`` of every ``sh`` block, in README order."""
    found = []
    for language, mark, body in _FENCE.findall(README.read_text()):
        if language == "sh":
            lines = [line.strip() for line in body.splitlines()]
            found.append((mark == "long", [line for line in lines if line and not line.startswith("#")]))
    return found


def _argv(line: str) -> list[str]:
    return shlex.split(line, comments=True)


def test_the_readme_has_commands_to_run_and_long_ones_to_check():
    found = blocks()
    assert any(long for long, _ in found) and any(not long for long, _ in found)
    assert all(commands for _, commands in found)


@pytest.mark.parametrize("line", [line for long, lines in blocks() if long for line in lines])
def test_a_long_command_of_the_readme_is_one_rtamp_or_make_accepts(line):
    argv = _argv(line)
    if argv[0] == "make":
        done = subprocess.run(["make", "-n", *argv[1:]], cwd=ROOT, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        return
    assert argv[0] == "rtamp", line
    command, args = typer.main.get_command(app), argv[1:]
    ctx = command.make_context("rtamp", list(args))
    while hasattr(command, "commands"):
        # typer's click keeps the subcommand's name apart, as _protected_args, until it invokes it
        name, command, args = command.resolve_command(ctx, [*ctx._protected_args, *ctx.args])
        ctx = command.make_context(name, list(args), parent=ctx)


@pytest.fixture
def scratch(tmp_path) -> Iterator[tuple[Path, dict[str, str]]]:
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}
    env["RTAMP_ROUTER"] = f"tcp/127.0.0.1:{free_port()}"
    env.pop("RTAMP_RUN_DIR", None)
    try:
        yield tmp_path, env
    finally:
        subprocess.run(["rtamp", "down"], cwd=tmp_path, env=env, capture_output=True, timeout=120)


@pytest.mark.timeout(900)
@pytest.mark.parametrize(
    "commands", [lines for long, lines in blocks() if not long], ids=lambda lines: lines[0].split(" #")[0]
)
def test_a_block_of_the_readme_runs_as_written(commands, scratch):
    where, env = scratch
    for line in commands:
        shell = ["bash", "-c", line]
        done = subprocess.run(shell, cwd=where, env=env, capture_output=True, text=True, timeout=900)
        said = f"{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
        assert done.returncode == 0, f"`{line}` exited {done.returncode}:\n{said}"

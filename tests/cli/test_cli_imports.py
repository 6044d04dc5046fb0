"""``rtamp`` starts light: the command line imports no physics, scenes, plotting or learning at start.

``cli.main`` imports every command module to declare its options; a heavy import there is paid by
every ``rtamp`` call, ``--help`` included. Each check runs in a fresh interpreter, as ``rtamp`` does.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("mujoco", "pinocchio", "matplotlib", "torch", "services.twin.scenes")

PROBE = """
import contextlib, io, json, sys
from cli.main import app
code = None
if {argv!r}:
    with contextlib.redirect_stdout(io.StringIO()) as shown:
        try:
            app({argv!r})
        except SystemExit as stop:
            code = stop.code
    shown = shown.getvalue()
else:
    shown = ""
print(json.dumps({{"heavy": [m for m in {heavy!r} if m in sys.modules], "code": code, "shown": shown}}))
"""


def _probe(argv: list[str]) -> dict:
    """Import ``cli.main`` (and run ``argv`` through the app) in a fresh interpreter; what it loaded."""
    script = PROBE.format(argv=argv, heavy=HEAVY)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


def test_importing_the_command_line_loads_nothing_heavy():
    found = _probe([])
    assert found["heavy"] == [], f"`import cli.main` imported {', '.join(found['heavy'])}"


@pytest.mark.parametrize(
    ("argv", "option"), [(["campaign", "--help"], "--episodes"), (["run", "--help"], "--mode")]
)
def test_command_help_shows_its_options_without_heavy_imports(argv, option):
    found = _probe(argv)
    assert found["code"] == 0
    assert option in found["shown"]
    assert found["heavy"] == [], f"`rtamp {' '.join(argv)}` imported {', '.join(found['heavy'])}"

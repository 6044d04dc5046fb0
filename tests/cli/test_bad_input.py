"""Every ``rtamp`` command given bad input says what is wrong in one line, with no traceback.

Each row runs one command line through :func:`cli.main.run_command` (what ``rtamp`` runs) with an input
a user gets wrong: no router, a file that is not MCAP or not YAML, an empty or binary file, an output
path that cannot be written, an unknown key, topic, scene, RT or scenario, a bad option. The exit
status is 2 for a usage error (an option, an argument or an input file refused), 1 for a failure at
run time, or the command's own documented status (``rtamp run``: 3 without a stack). A test checks
that every command of the app has a row, so a new command cannot go without one.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import typer

from cli.main import app, run_command
from common.messages import Header, ObservedState
from common.procs import free_port, private_router
from common.recording import McapLog
from common.topics import OBSERVED

ROWS: list[tuple[str, int, str]] = [
    ("up --graph {binary_yaml} --run-dir {root}/r", 2, "not a text file"),
    ("up --scene nope --run-dir {root}/r", 2, "unknown scene 'nope'"),
    ("up --swap twin --run-dir {root}/r", 2, "SERVICE=COMMAND"),
    ("down extra", 2, "unexpected extra argument"),
    ("status --run-dir {empty_dir}", 1, "no stack was started"),
    ("up --run-dir {a_file}/run", 2, "choose another path"),
    ("logs nope --run-dir {empty_dir}", 1, "no log for 'nope'"),
    ("topics --router {nowhere}", 1, "nothing listens at"),
    ("echo nope", 2, "neither a key"),
    ("echo twin/observed --router {nowhere}", 1, "start a stack with `rtamp up`"),
    ("record --router {nowhere}", 1, "nothing listens at"),
    ("replay {text_mcap}", 2, "not an MCAP file"),
    ("replay {empty_mcap}", 2, "is empty"),
    ("replay {good_mcap} --topics nope/x --router {router}", 2, "no recorded topic matches --topics nope/x"),
    ("demo --run-dir {a_file}/demo", 2, "choose another path"),
    ("plan on(bottle", 2, "is not a fact"),
    ("plan on(bottle,coaster) --router {nowhere}", 1, "nothing listens at"),
    ("run {binary_yaml}", 2, "not a text file"),
    ("run nope", 2, "no scenario file 'nope'"),
    ("run pour --mode bogus", 2, "is not a mode"),
    ("run pour --router {nowhere}", 3, "nothing listens at"),
    ("run pour --run-dir {a_file}/run", 2, "choose another path"),
    ("campaign --scenarios nope", 2, "no scenario file 'nope'"),
    ("campaign --scenarios plug --out {a_file}/c", 2, "choose another path"),
    ("recording info {text_mcap}", 2, "not an MCAP file"),
    ("recording info {empty_mcap}", 2, "is empty"),
    ("recording info {root}/missing.mcap", 2, "no recording at"),
    ("recording list {a_file}", 2, "is not a directory"),
    ("log recover {text_mcap}", 2, "not an MCAP file"),
    ("log recover {good_mcap} -o {a_file}/x.mcap", 2, "choose another path"),
    ("bench bus --rounds 0", 2, "--rounds"),
    ("bench fuzz --per-key 0", 2, "--per-key"),
    ("bench stall --rounds 0", 2, "--rounds"),
    ("bench cycles --cycles 0", 2, "--cycles"),
    ("acl show --graph {a_file}", 2, "graph"),
    ("graph show --graph {a_file}", 2, "graph"),
    ("bench twin --sim-s 0", 2, "--sim-s"),
    ("bench reactivity --sizes a,b", 2, "not a comma-separated list"),
    ("bench planner --reps 0", 2, "--reps"),
    ("bench executor --rates x", 2, "not a comma-separated list"),
    ("bench up --starts 0", 2, "--starts"),
    ("twin snapshot nope", 2, "unknown scene 'nope'"),
    ("twin snapshot pour -o {a_file}/x.png", 2, "choose another path"),
    ("scene list extra", 2, "unexpected extra argument"),
    ("rt check {bad_rts}", 1, "not valid YAML"),
    ("rt check {root}/missing", 2, "not a directory of RT files"),
    ("rt list {root}/missing", 2, "not a directory of RT files"),
    ("rt explain nope --action pick", 2, "no RT 'nope'"),
    ("rt schema extra", 2, "unexpected extra argument"),
    ("teleop resume --router {nowhere}", 1, "nothing listens at"),
    ("teleop skip --router {nowhere}", 1, "nothing listens at"),
    ("teleop abort --router {nowhere}", 1, "nothing listens at"),
    ("scenario list extra", 2, "unexpected extra argument"),
    ("scenario check {binary_yaml}", 2, "not a text file"),
    ("scenario check {empty_yaml}", 2, "a scenario file is a mapping"),
    ("scenario check {bad_yaml}", 2, "not valid YAML"),
    ("scenario plot pour {text_mcap} -o {root}/p", 2, "not an MCAP file"),
    ("scenario schema extra", 2, "unexpected extra argument"),
    ("detector collect --out {a_file}/d --episodes 1", 2, "choose another path"),
    ("detector demos --out {a_file}/d", 2, "choose another path"),
    ("detector train --data {root}/missing", 2, "no dataset there"),
    ("detector train --out {a_file}/m", 2, "choose another path"),
    ("detector eval --model {root}/missing", 2, "not a detector model directory"),
    ("lfd run --scene nope", 2, "--scene 'nope'"),
]
"""``(command line, exit status, what its error line says)``; ``{name}`` is an input of
:func:`inputs` (``{a_file}/x``: a path under a file, which nobody can write, root included)."""


def _write(path: Path, data: bytes) -> str:
    path.write_bytes(data)
    return str(path)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, str]:
    """The bad inputs (and one good recording) the rows name, in a scratch directory."""
    root = tmp_path_factory.mktemp("bad-input")
    (root / "rts").mkdir()
    (root / "rts" / "broken.yaml").write_text("name: broken\n  indented: [\n")
    (root / "empty").mkdir()
    with McapLog(root / "good.mcap") as log:
        log.write(OBSERVED.key("sim"), ObservedState(header=Header(robot="sim", seq=0, stamp_ns=0)), 1)
    return {
        "root": str(root),
        "text_mcap": _write(root / "text.mcap", b"not an MCAP file\n"),
        "empty_mcap": _write(root / "empty.mcap", b""),
        "binary_yaml": _write(root / "binary.yaml", bytes(range(256))),
        "empty_yaml": _write(root / "empty.yaml", b""),
        "bad_yaml": _write(root / "bad.yaml", b"name: [unclosed\n"),
        "a_file": _write(root / "a_file", b"a file, where a directory would have to be\n"),
        "bad_rts": str(root / "rts"),
        "empty_dir": str(root / "empty"),
        "good_mcap": str(root / "good.mcap"),
        "nowhere": f"tcp/127.0.0.1:{free_port()}",
    }


def _commands() -> set[str]:
    """Every leaf command of the app, as ``recording info``."""

    def walk(node, path: tuple[str, ...]) -> set[str]:
        children = getattr(node, "commands", None)
        if not children:
            return {" ".join(path)}
        return set().union(*(walk(child, (*path, name)) for name, child in children.items()))

    return walk(typer.main.get_command(app), ())


def test_every_command_has_a_row_of_bad_input():
    commands = _commands()
    covered = {" ".join(line.split()[:2]) for line, _, _ in ROWS} | {line.split()[0] for line, _, _ in ROWS}
    assert commands - covered == set(), "commands without a bad-input row"


@pytest.fixture(scope="module")
def a_router(tmp_path_factory) -> Iterator[str]:
    """One router for the module (the rows that need a bus to get that far)."""
    with private_router(tmp_path_factory.mktemp("router")) as endpoint:
        yield endpoint


@pytest.mark.parametrize(("line", "code", "says"), ROWS, ids=[line for line, _, _ in ROWS])
def test_bad_input_gives_one_line_and_the_exit_status(
    line, code, says, inputs, a_router, capsys, monkeypatch, tmp_path
):
    monkeypatch.chdir(tmp_path)
    argv = [arg.format(**inputs, router=a_router) for arg in line.split()]
    got = run_command(argv)
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert "Traceback" not in out + err, err
    assert (got, len(lines)) == (code, 1), (argv, err)
    assert says in lines[0], (argv, lines[0])


def test_debug_anywhere_on_the_line_shows_the_traceback_above_the_error_line(inputs, capsys):
    assert run_command(["recording", "info", inputs["text_mcap"], "--debug"]) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err
    assert err.strip().splitlines()[-1].startswith("error: ") and "not an MCAP file" in err

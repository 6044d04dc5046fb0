"""At 80 columns nothing the commands print is cut short, and no text is taken for rich markup.

Rich tables shorten a word wider than its column with an ellipsis, and read ``[low, high]`` in a cell
or message as a style tag and drop it; the commands' tables fold instead and their text is printed as
it is. Paths are printed whole, on lines of their own.
"""

from __future__ import annotations

import io

from rich.console import Console
from typer.testing import CliRunner

from cli.console import Table, print_error
from cli.main import app
from cli.run import show
from cli.scenario.result import Latency, PlanEnd, Reactions, RunResult

runner = CliRunner()
LATENCY = Latency(
    "release force [20, 45] N", rt="disconnect", policy="step.complete", detection_sim_s=0.02,
    detection_wall_s=0.013, reacted_by="step a1.pull finished",
)  # fmt: skip
LONG_PATH = "/home/someone/robot-experiments/2026/december/pour-with-an-offset/recordings/run-0001.mcap"


def _render(renderable: object) -> str:
    buffer = io.StringIO()
    Console(file=buffer, width=80).print(renderable)
    return buffer.getvalue()


def test_a_table_cell_wider_than_its_column_folds_instead_of_being_cut():
    table = Table("what", "where")
    table.add_row("log [low, high]", LONG_PATH)
    shown = _render(table)
    assert "…" not in shown
    assert LONG_PATH in "".join(line.strip(" │┃") for line in shown.splitlines())
    assert "[low, high]" in shown


def test_an_error_message_keeps_its_brackets(capsys):
    said = "what.force_n: [20.0, 45.0] is not a range [low, high] with low < high"
    print_error(said)
    assert capsys.readouterr().err == f"error: {said}\n"


def test_rt_list_names_every_rt_and_its_file_whole_at_80_columns():
    done = runner.invoke(app, ["rt", "list"], env={"COLUMNS": "80"})
    assert done.exit_code == 0, done.output
    lines = done.output.splitlines()
    for name in ("disconnect", "estop", "in_hand", "object_localization"):
        assert name in lines, f"{name} not on a line of its own"
        assert f"  file        services/reactivity/library/{name}.yaml" in lines
    assert "…" not in done.output


def test_a_runs_log_and_plots_are_printed_whole_on_lines_of_their_own(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    result = RunResult(
        scenario="pour", file="pour.yaml", mode="reactive", seed=0, success=False, outcome={"fraction": 0.5},
        criteria=[], plan=PlanEnd(end="failed", reason="a reason [with brackets]"), reactions=Reactions(),
        latency=[LATENCY],
        perturbations=[], expected={}, errors=["the twin said [no]"], sim_s=1.0, wall_s=2.0,
        log=LONG_PATH, plots=[LONG_PATH.replace(".mcap", "-trajectory.png")],
    )  # fmt: skip
    show(result)
    lines = capsys.readouterr().out.splitlines()
    assert f"log: {LONG_PATH}" in lines
    assert f"plot: {LONG_PATH.replace('.mcap', '-trajectory.png')}" in lines
    shown = "\n".join(lines)
    assert "[with brackets]" in shown and "[no]" in shown
    heading = f"latency of {LATENCY.perturbation} (disconnect, step.complete, ended by {LATENCY.reacted_by}):"
    assert heading in lines
    detection = "detection, first violating sample -> trigger 20 ms sim, 13 ms wall"
    assert any(" ".join(line.split()) == detection for line in lines), lines

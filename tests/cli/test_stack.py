"""The stack commands' answers when there is no stack, and their refusals of bad input.

These run in-process with typer's CliRunner and start nothing; bringing a real
stack up and down is tests/integration/test_stack.py.
"""

from __future__ import annotations

import json

from typer.testing import CliRunner

from cli.main import app
from cli.supervise import StackDir

runner = CliRunner()


def rtamp(*args: str):
    return runner.invoke(app, list(args))


def test_status_of_a_run_dir_without_a_stack_exits_1_and_says_down(tmp_path):
    result = rtamp("status", "--json", "--run-dir", str(tmp_path))
    assert result.exit_code == 1
    assert json.loads(result.stdout)["up"] is False


def test_down_without_a_stack_is_a_no_op(tmp_path):
    result = rtamp("down", "--run-dir", str(tmp_path))
    assert result.exit_code == 0
    assert "no stack is up" in result.stdout


def test_up_with_a_broken_graph_names_the_field_and_starts_nothing(tmp_path):
    bad = tmp_path / "graph.yaml"
    bad.write_text("processes:\n  twin: {comand: x}\n")
    result = rtamp("up", "--run-dir", str(tmp_path / "run"), "--graph", str(bad))
    assert result.exit_code == 2
    assert "processes.twin" in result.stderr and "`comand`" in result.stderr
    assert not StackDir(tmp_path / "run").conf.exists()


def test_up_refuses_a_swap_without_a_command(tmp_path):
    result = rtamp("up", "--run-dir", str(tmp_path), "--swap", "twin")
    assert result.exit_code == 2
    assert "SERVICE=COMMAND" in result.stderr


def test_logs_prints_the_last_lines(tmp_path):
    stack = StackDir(tmp_path)
    stack.logs.mkdir(parents=True)
    stack.log("twin").write_text("".join(f"line {i}\n" for i in range(10)))
    result = rtamp("logs", "twin", "--run-dir", str(tmp_path), "--lines", "2")
    assert result.exit_code == 0
    assert result.stdout == "line 8\nline 9\n"


def test_logs_of_an_unknown_service_lists_the_logs_there(tmp_path):
    stack = StackDir(tmp_path)
    stack.logs.mkdir(parents=True)
    stack.log("twin").write_text("")
    result = rtamp("logs", "twn", "--run-dir", str(tmp_path))
    assert result.exit_code == 1
    assert "no log for 'twn'" in result.stderr and "twin" in result.stderr

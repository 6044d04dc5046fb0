"""The generated supervisord configuration follows the graph, one program per process."""

from __future__ import annotations

import configparser
import shlex
import sys

import pytest

from cli import graph
from cli.supervise import StackDir, StackState, pid_alive, render_config
from common.errors import ConfigError

ROUTER = "tcp/127.0.0.1:7999"


def parsed(text: str) -> configparser.RawConfigParser:
    config = configparser.RawConfigParser()
    config.read_string(text)
    return config


@pytest.fixture
def shipped(tmp_path) -> tuple[configparser.RawConfigParser, StackDir]:
    stack = StackDir(tmp_path / "run")
    text = render_config(graph.load(), stack, router=ROUTER, robot="r2", workdir=tmp_path)
    return parsed(text), stack


def test_one_program_per_process(shipped):
    config, _ = shipped
    programs = [s.removeprefix("program:") for s in config.sections() if s.startswith("program:")]
    assert programs == list(graph.load().processes)


def test_program_runs_its_command_with_router_and_robot_from_this_interpreter(shipped):
    config, stack = shipped
    argv = shlex.split(config["program:recorder"]["command"])
    assert argv[:3] == [sys.executable, "-m", "services.recorder"]
    assert f"directory={stack.run_dir}/recordings" in argv
    assert argv[-4:] == ["--router", ROUTER, "--robot", "r2"]


def test_restart_policy_log_file_and_start_order(shipped):
    config, stack = shipped
    twin = config["program:twin"]
    assert twin["autorestart"] == "true"
    assert int(twin["startsecs"]) <= 1
    assert twin["stdout_logfile"] == str(stack.log("twin"))
    assert twin["redirect_stderr"] == "true"
    assert int(config["program:router"]["priority"]) < int(twin["priority"])


def test_daemon_is_controlled_over_a_unix_socket_in_the_run_dir(shipped):
    config, stack = shipped
    assert config["unix_http_server"]["file"] == str(stack.socket)
    assert config["supervisorctl"]["serverurl"] == f"unix://{stack.socket}"
    assert config["supervisord"]["pidfile"] == str(stack.root / "supervisord.pid")
    assert "rpcinterface:supervisor" in config


def test_restart_policies_map_onto_autorestart(tmp_path):
    g = graph.Graph(
        processes={
            name: graph.Process(command="$python -m x", restart=policy)
            for name, policy in (("a", "always"), ("b", "on-failure"), ("c", "never"))
        }
    )
    config = parsed(render_config(g, StackDir(tmp_path), router=ROUTER, robot="sim", workdir=tmp_path))
    assert [config[f"program:{n}"]["autorestart"] for n in "abc"] == ["true", "unexpected", "false"]


def test_percent_signs_are_escaped_and_env_is_passed(tmp_path):
    g = graph.Graph(processes={"twin": graph.Process(command="$python -m x --set a=5%", env={"RATE": "90%"})})
    config = parsed(render_config(g, StackDir(tmp_path), router=ROUTER, robot="sim", workdir=tmp_path))
    assert "a=5%%" in config["program:twin"]["command"]
    credential = StackDir(tmp_path).credentials / "twin"
    expected = f'PYTHONUNBUFFERED="1",RATE="90%%",RTAMP_CREDENTIAL="{credential}"'
    assert config["program:twin"]["environment"] == expected


def test_env_value_with_a_quote_is_refused(tmp_path):
    g = graph.Graph(processes={"twin": graph.Process(command="$python -m x", env={"A": 'say "hi"'})})
    with pytest.raises(ConfigError, match="environment A"):
        render_config(g, StackDir(tmp_path), router=ROUTER, robot="sim", workdir=tmp_path)


def test_long_run_dir_gets_a_short_socket_path(tmp_path):
    deep = StackDir(tmp_path / ("d" * 120))
    assert len(str(deep.socket)) < 100
    assert deep.socket == StackDir(tmp_path / ("d" * 120)).socket
    assert deep.socket != StackDir(tmp_path / ("e" * 120)).socket


def test_pid_alive_tells_a_running_pid_from_a_gone_one():
    assert pid_alive(1)
    assert not pid_alive(0)
    assert not pid_alive(2**22 + 1)


def test_state_file_round_trips(tmp_path):
    stack = StackDir(tmp_path)
    stack.root.mkdir()
    state = StackState(router=ROUTER, robot="r2", graph="g.yaml", processes=["router"], started_unix=1.0)
    stack.write_state(state)
    assert stack.read_state() == state


def test_paths_live_under_the_run_dir(tmp_path):
    stack = StackDir(tmp_path / "runs")
    assert stack.root == (tmp_path / "runs" / "stack").resolve()
    assert stack.log("twin") == stack.root / "logs" / "twin.log"

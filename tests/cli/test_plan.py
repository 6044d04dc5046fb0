"""``rtamp plan`` against a real twin and planner on a private router."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import typer

from cli.plan import parse_fact
from common.messages import Fact
from tests.services.planner.test_service import planning_stack

RTAMP = str(Path(sys.executable).parent / "rtamp")


def rtamp(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "200"}
    return subprocess.run(
        [RTAMP, *args], capture_output=True, text=True, timeout=timeout, check=False, env=env
    )


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with planning_stack(tmp_path_factory.mktemp("plan_cli_stack")) as running:
        yield running


def test_goal_facts_parse_with_arguments_negation_and_none():
    assert parse_fact("on(bottle,coaster)") == Fact("on", ("bottle", "coaster"))
    assert parse_fact(" not on( bottle , table ) ") == Fact("on", ("bottle", "table"), value=False)
    assert parse_fact("estop") == parse_fact("estop()") == Fact("estop", ())


@pytest.mark.parametrize("text", ["on(bottle", "on(bottle,)", "on bottle", "2on(x)", ""])
def test_a_goal_that_is_not_a_fact_is_refused_with_an_example(text):
    with pytest.raises(typer.BadParameter, match=r"on\(bottle, coaster\)"):
        parse_fact(text)


def test_plan_prints_the_actions_and_steps_of_the_plan(stack):
    out = rtamp("plan", "on(bottle, coaster)", "--router", stack.router)
    assert out.returncode == 0, out.stderr
    assert "(revision 0) for [on(bottle, coaster)]: 2 actions" in out.stdout
    assert "pick(right, bottle, table)" in out.stdout and "place(" in out.stdout
    assert "duration (s)" in out.stdout


def test_a_failure_is_printed_with_its_layer_and_exits_1(stack):
    out = rtamp("plan", "on(bottle, ceiling)", "--router", stack.router)
    assert out.returncode == 1
    assert "no plan (input layer):" in out.stderr and "'ceiling'" in out.stderr


def test_json_prints_the_answer_with_the_request_id_it_waited_for(stack):
    out = rtamp("plan", "on(bottle, coaster)", "--scene", "pour", "--router", stack.router, "--json")
    assert out.returncode == 1
    answer = json.loads(out.stdout)
    assert answer["layer"] == "input" and "scene 'pour'" in answer["reason"]
    assert answer["request_id"].startswith("operator-")


def test_a_goal_that_is_not_a_fact_exits_2_before_joining_the_bus():
    out = rtamp("plan", "on(bottle", "--router", "tcp/127.0.0.1:1", "--timeout", "1")
    assert out.returncode == 2
    assert "is not a fact" in out.stderr


def test_without_a_planner_it_says_none_is_alive_and_exits_3(router):
    out = rtamp("plan", "on(bottle, coaster)", "--router", router, "--timeout", "1")
    assert out.returncode == 3
    assert "no answer from the planner within 1 s; no planner is alive for robot 'sim'" in out.stderr

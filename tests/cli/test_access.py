"""Identities, credentials and access rules derived from the process graph, and how a stack hands them
to its processes and tools (the router enforcing them is probed in tests/integration/test_access.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cli import access, graph
from cli.supervise import StackDir, StackState, render_config
from common.bus import read_credential
from common.errors import ConfigError
from common.messages import Header, ObservedState
from common.recording import McapLog
from common.topics import OBSERVED, robot_pattern

RTAMP = str(Path(sys.executable).parent / "rtamp")
SHIPPED = graph.load(graph.DEFAULT_GRAPH)


def by_name(replay: bool = False) -> dict[str, access.Grant]:
    return {g.identity: g for g in access.grants(SHIPPED, "sim", replay=replay)}


def test_a_process_may_publish_what_the_graph_says_and_its_health_and_subscribe_to_its_inputs():
    twin = by_name()["twin"]
    assert set(twin.puts) == {
        *(f"rt/sim/{use.id}" for use in graph.uses(SHIPPED.processes["twin"].publishes)),
        "rt/sim/twin/health",
    }
    assert "rt/sim/executor/joint_command" in twin.subscribes and not twin.reads
    assert "rt/sim/executor/joint_command" not in twin.puts
    assert twin.token == "rt/sim/@alive/twin"
    assert by_name()["recorder"].subscribes == (robot_pattern("sim"),), "the recorder reads, by its grant"


def test_the_command_line_identities_operator_commands_observer_reads_replay_only_when_started_for_it():
    grants = by_name()
    operator = {"rt/sim/operator/" + t for t in ("plan_request", "injection", "answer", "episode", "plan")}
    assert set(grants["operator"].puts) == operator
    assert grants["observer"].puts == () and grants["observer"].reads
    assert grants["replay"].puts == () and grants["replay"].reads
    assert by_name(replay=True)["replay"].puts == (robot_pattern("sim"),)


def test_the_access_control_denies_by_default_and_has_one_policy_per_identity():
    granted = access.grants(SHIPPED, "sim")
    acl = access.access_control(granted, "sim")
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert [p["subjects"] for p in acl["policies"]] == [[g.identity] for g in granted]
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["twin puts"]["key_exprs"] == list(by_name()["twin"].puts)
    assert all(r["permission"] == "allow" and r["key_exprs"] for r in acl["rules"])
    assert "observer puts" not in rules


def test_every_program_gets_its_own_credential_a_swapped_one_the_replaced_processs_and_the_router_the_acl(
    tmp_path,
):
    stack = StackDir(tmp_path)
    swapped = graph.swapped(SHIPPED, {"twin": "$python -m tests.fakes.twin"})
    conf = render_config(swapped, stack, router="tcp/127.0.0.1:7447", robot="sim", workdir=tmp_path)
    programs = conf.split("[program:")[1:]
    for program in programs:
        name = program.split("]")[0]
        env = next(line for line in program.splitlines() if line.startswith("environment="))
        assert f'RTAMP_CREDENTIAL="{stack.credentials / name}"' in env, name
        assert ("RTAMP_ACCESS" in env) == (name == "router"), name
    assert "tests.fakes.twin" in next(p for p in programs if p.startswith("twin]"))


def test_written_credentials_are_private_fresh_per_stack_and_read_back(tmp_path):
    stack = StackDir(tmp_path)
    stack.root.mkdir()
    granted = access.grants(SHIPPED, "sim")
    access.write(stack, granted, "sim")
    first = read_credential(str(stack.credentials / "twin"))
    assert first[0] == "twin" and len(first[1]) >= 32
    access.write(stack, granted, "sim")
    assert read_credential(str(stack.credentials / "twin"))[1] != first[1], "a new stack, new secrets"
    acl = json.loads(stack.access.read_text())
    assert acl["access_control"]["default_permission"] == "deny"
    assert f"twin:{read_credential(str(stack.credentials / 'twin'))[1]}" in Path(acl["users"]).read_text()


def test_a_malformed_credential_is_named_without_showing_its_content(tmp_path):
    bad = tmp_path / "cred"
    bad.write_text("no-colon-secret-value\n")
    with pytest.raises(ConfigError, match="is not one line of the form user:password") as raised:
        read_credential(str(bad))
    assert "secret-value" not in str(raised.value)
    with pytest.raises(ConfigError, match="cannot read the bus credential"):
        read_credential(str(tmp_path / "missing"))


def test_a_tool_finds_its_credential_only_for_the_stack_of_that_router(tmp_path):
    stack = StackDir(tmp_path)
    stack.root.mkdir()
    access.write(stack, access.grants(SHIPPED, "sim"), "sim")
    state = StackState(router="tcp/127.0.0.1:7001", robot="sim", graph="g", processes=[], started_unix=0)
    stack.write_state(state)
    assert access.credential_for("tcp/127.0.0.1:7001", "observer", tmp_path) == str(
        stack.credentials / "observer"
    )
    assert access.credential_for("tcp/127.0.0.1:7002", "observer", tmp_path) == ""
    assert access.credential_for("tcp/127.0.0.1:7001", "observer", tmp_path / "elsewhere") == ""


def test_replay_onto_a_stack_not_started_for_it_is_refused_before_sending(tmp_path):
    stack = StackDir(tmp_path / "run")
    stack.root.mkdir(parents=True)
    router = "tcp/127.0.0.1:7003"
    stack.write_state(StackState(router=router, robot="sim", graph="g", processes=[], started_unix=0))
    sample = tmp_path / "one.mcap"
    with McapLog(sample, metadata={"robot": "sim"}) as log:
        log.write(OBSERVED.key("sim"), ObservedState(header=Header(robot="sim", seq=0, stamp_ns=0)), 1)
    env = {**os.environ, "RTAMP_RUN_DIR": str(stack.run_dir)}
    done = subprocess.run([RTAMP, "replay", str(sample), "--router", router], capture_output=True, text=True,
                          env=env, timeout=60, check=False)  # fmt: skip
    assert done.returncode == 1 and "rtamp up --replay" in done.stderr, done.stderr


def test_acl_show_prints_every_identity_and_json_is_zenohs_section():
    done = subprocess.run([RTAMP, "acl", "show"], capture_output=True, text=True, timeout=60, check=False,
                          env={**os.environ, "COLUMNS": "250"})  # fmt: skip
    assert done.returncode == 0, done.stderr
    for identity in (*SHIPPED.processes, "operator", "observer", "replay"):
        assert f" {identity} " in done.stdout, identity
    shown = subprocess.run([RTAMP, "acl", "show", "--json", "--replay"], capture_output=True, text=True,
                           timeout=60, check=False)  # fmt: skip
    acl = json.loads(shown.stdout)
    assert acl["default_permission"] == "deny"
    assert any(r["id"] == "replay puts" for r in acl["rules"])

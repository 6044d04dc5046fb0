"""The whole stack through supervisord: up, status, a killed service restarted, a swap, down.

Each test runs ``rtamp`` as a subprocess on a private router port and run
directory, and ``rtamp down`` runs in the fixture's finally, so a failing test
leaves no process and no port behind.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from cli.access import OPERATOR
from common.bus import Bus, BusConfig
from common.errors import BusError
from common.messages import Fact, Health, ObservedState, PlanRequest
from common.procs import ROOT, free_port, port_is_listening, wait_for
from common.topics import COMMAND_RESULT, OBSERVED, PLAN_REQUEST, SERVICES, health_topic
from tests.fakes.twin import MARK

RTAMP = str(Path(sys.executable).parent / "rtamp")
ROBOT = "sim"


class Stack:
    """One test's stack: its run directory and router port, driven through the CLI."""

    def __init__(self, run_dir: Path, port: int) -> None:
        self.run_dir = run_dir
        self.port = port
        self.router = f"tcp/127.0.0.1:{port}"

    def rtamp(self, *args: str, run_dir: Path | None = None) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [RTAMP, *args, "--run-dir", str(run_dir or self.run_dir)],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=180,
            check=False,
        )

    def up(self, *args: str) -> subprocess.CompletedProcess[str]:
        done = self.rtamp("up", "--router", self.router, "--robot", ROBOT, *args)
        assert done.returncode == 0, done.stdout + done.stderr
        return done

    def status(self) -> dict[str, Any]:
        return json.loads(self.rtamp("status", "--json").stdout)

    def credential(self, identity: str) -> str:
        return str(self.run_dir / "stack" / "credentials" / identity)

    def bus(self, identity: str = OPERATOR) -> Bus:
        """A session as one of the stack's identities (the operator's: it reads all, and asks plans)."""
        return Bus(BusConfig(router=self.router, credential=self.credential(identity)), ROBOT, identity)


@pytest.fixture
def stack(tmp_path) -> Iterator[Stack]:
    s = Stack(tmp_path / "run", free_port())
    try:
        yield s
    finally:
        s.rtamp("down")


def processes_mentioning(text: str) -> list[int]:
    """Pids of live processes whose command line contains ``text``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmdline:
            found.append(int(entry.name))
    return found


def running(pid: int) -> bool:
    """True while ``pid`` runs; an exited process its parent has not reaped yet (a zombie) does not."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rpartition(")")[2].split()[0] != "Z"


def health_pid(bus: Bus, service: str) -> int | None:
    replies = bus.query(health_topic(service).key(ROBOT), timeout=0.5)
    return next((msg.pid for _, msg in replies if isinstance(msg, Health)), None)


def every_service_ready(stack) -> bool:
    """A service can be alive yet degraded until its inputs arrive (the planner until the twin's world);
    the detector of a fresh clone stays degraded, saying it has no model, and its stack still comes up."""
    services = stack.status()["services"]
    detector = services.pop("detector")["health"]
    no_model = detector["state"] == "degraded" and "no model" in detector["reason"]
    others = all(s["health"]["state"] == "ready" for s in services.values())
    return others and (detector["state"] == "ready" or no_model)


def test_up_brings_every_process_alive_and_down_leaves_nothing(stack):
    done = stack.up()
    said = done.stderr.splitlines()
    for name in SERVICES:
        assert any(line.split()[:3] == [name, "ready", "in"] for line in said), (name, done.stderr)
    assert "stack up in" in done.stdout and f"logs: {stack.run_dir / 'stack' / 'logs'}/" in done.stdout
    status = stack.status()
    assert set(status["services"]) == set(SERVICES)
    assert all(s["alive"] and s["state"] == "RUNNING" for s in status["services"].values()), status
    wait_for(lambda: every_service_ready(stack), timeout=60)
    with pytest.raises(BusError, match="admits only sessions with a credential"):
        Bus(BusConfig(router=stack.router, connect_timeout_ms=1000), ROBOT, "outsider")
    again = stack.rtamp("up", "--router", stack.router)
    assert again.returncode == 1 and "already up" in again.stderr
    elsewhere = stack.rtamp("up", "--router", stack.router, run_dir=stack.run_dir.with_name("other"))
    assert elsewhere.returncode == 1 and "already listens" in elsewhere.stderr
    pids = [s["pid"] for s in status["services"].values()]
    daemon = int((stack.run_dir / "stack" / "supervisord.pid").read_text())

    done = stack.rtamp("down")

    assert done.returncode == 0, done.stderr
    assert [pid for pid in [daemon, *pids] if running(pid)] == []
    assert processes_mentioning(str(stack.run_dir)) == []
    assert not port_is_listening(stack.port)
    assert stack.rtamp("status").returncode == 1


def test_a_killed_service_is_restarted_by_the_supervisor_and_alive_again(stack):
    """How fast it comes back is a timing (the restart issue's to measure), not asserted here."""
    stack.up()
    with stack.bus() as bus:
        old = health_pid(bus, "twin")
        assert old is not None
        os.kill(old, signal.SIGKILL)

        def restarted() -> bool:
            pid = health_pid(bus, "twin")
            return pid not in (None, old) and (ROBOT, "twin") in bus.alive(ROBOT)

        wait_for(restarted, timeout=60, period=0.05)
    assert stack.status()["services"]["twin"]["alive"] is True


def test_swapped_twin_runs_in_its_place_and_is_heard_on_the_bus(stack):
    stack.up("--swap", "twin=$python -m tests.fakes.twin")
    assert stack.status()["services"]["twin"]["alive"] is True
    heard = threading.Event()

    def on_observed(msg: ObservedState) -> None:
        if MARK in msg.facts:
            heard.set()

    with stack.bus() as bus:
        bus.subscribe(OBSERVED, on_observed)
        assert heard.wait(5), "no observed state from the swapped twin"


def test_up_that_fails_names_the_service_shows_its_log_and_stops_the_stack(stack):
    broken = "twin=$python -c 'import sys; print(\"twin is broken\"); sys.exit(3)'"
    done = stack.rtamp("up", "--router", stack.router, "--swap", broken, "--timeout", "15")
    assert done.returncode == 1
    assert "twin did not come up" in done.stderr
    assert "twin is broken" in done.stderr
    assert processes_mentioning(str(stack.run_dir)) == []
    assert not port_is_listening(stack.port)


def test_up_gives_up_on_a_process_that_never_joins_the_bus_naming_it_and_stops_the_stack(stack):
    silent = "twin=$python -c 'import time; time.sleep(600)'"
    done = stack.rtamp("up", "--router", stack.router, "--swap", silent, "--timeout", "8")
    assert done.returncode == 1, done.stderr
    said = done.stderr.splitlines()[-1]
    named = said.split("did not come up: ")[0].removeprefix("error: ").strip()
    assert "after 8 s (--timeout)" in said and named in {"router", "recorder", "twin"}, said
    assert named == "twin" or "twin not on the bus yet" in said, "named first, or among those still waiting"
    assert processes_mentioning(str(stack.run_dir)) == []
    assert not port_is_listening(stack.port)


LEASE_NS = 50_000_000
"""The executor's default lease (``lease_s``)."""


def test_an_executor_stopped_mid_motion_leaves_the_arm_still_within_100_ms_of_its_last_word(stack):
    """SIGSTOP (a silent executor: alive, its leases no longer sent) while the arm moves: the twin brakes
    the arm when the lease (50 ms from the last word) runs out and says so (``held``), and every observed
    joint speed is below 0.01 rad/s from 100 ms (sim) after the last word on. Then the executor goes on."""
    stack.up("--scene", "coaster")
    observed, held = [], []
    with stack.bus() as bus:
        bus.subscribe(OBSERVED, observed.append)
        bus.subscribe(COMMAND_RESULT, lambda r: held.append(r) if r.status == "held" else None)
        wait_for(lambda: every_service_ready(stack), timeout=60)
        requests = bus.publisher(PLAN_REQUEST)
        goal = [Fact("on", ("bottle", "coaster"))]
        requests.publish(PlanRequest(header=requests.header(0), request_id="lease-test", goal=goal))
        wait_for(lambda: bool(observed) and _arm_speed(observed[-1]) > 0.05, timeout=60, period=0.01)
        executor = health_pid(bus, "executor")
        os.kill(executor, signal.SIGSTOP)
        try:
            wait_for(lambda: bool(held), timeout=30)
            last_word_ns = held[0].header.stamp_ns - LEASE_NS
            seen_until = held[0].header.stamp_ns + 300_000_000
            wait_for(lambda: observed[-1].header.stamp_ns >= seen_until, timeout=30)
        finally:
            os.kill(executor, signal.SIGCONT)
    later = [o for o in observed if o.header.stamp_ns >= last_word_ns + 100_000_000]
    assert later, "observed states after the executor fell silent"
    fastest = max(_arm_speed(o) for o in later)
    assert fastest < 0.01, f"an arm joint moved at {fastest:.4f} rad/s 100 ms after the executor fell silent"
    assert "lease ran out" in held[0].reason


def _arm_speed(observed: ObservedState) -> float:
    joints = zip(observed.joints.names, observed.joints.velocities, strict=True)
    return max((abs(v) for name, v in joints if "finger" not in name), default=0.0)

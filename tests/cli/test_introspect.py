"""``rtamp topics`` and ``rtamp echo`` against live traffic on a private router."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from common.messages import JointState, ObservedState
from common.topics import OBSERVED

RTAMP = str(Path(sys.executable).parent / "rtamp")


@pytest.fixture
def streaming(bus):
    """Publish observed states at about 200 Hz until the test ends."""
    stop = threading.Event()
    pub = bus.publisher(OBSERVED)

    def loop() -> None:
        seq = 0
        while not stop.wait(0.005):
            header = pub.header(seq * 5_000_000)
            pub.publish(ObservedState(header=header, joints=JointState(names=["j"], positions=[seq * 1e-3])))
            seq += 1

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    yield bus
    stop.set()
    thread.join()


def run(*args: str, timeout: float = 20) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "400"}
    return subprocess.run(
        [RTAMP, *args], capture_output=True, text=True, timeout=timeout, check=False, env=env
    )


def test_topics_lists_keys_with_type_and_rate(router, streaming):
    out = run("topics", "--router", router, "--duration", "1.5", "--json")
    assert out.returncode == 0, out.stderr
    rows = {row["key"]: row for row in json.loads(out.stdout)}
    row = rows["rt/sim/twin/observed"]
    assert row["type"] == "ObservedState"
    assert 5 < row["rate_hz"] < 400, "about 200 Hz; a loaded machine publishes fewer"


def test_echo_prints_decoded_messages_and_stops_after_count(router, streaming):
    out = run("echo", "twin/observed", "--router", router, "--count", "3", "--json", "--timeout", "10")
    assert out.returncode == 0, out.stderr
    lines = [json.loads(line) for line in out.stdout.splitlines()]
    assert len(lines) == 3
    assert lines[0]["header"]["robot"] == "sim" and lines[0]["joints"]["names"] == ["j"]
    seqs = [line["header"]["seq"] for line in lines]
    assert seqs == sorted(seqs)


def test_echo_times_out_with_a_clear_message_when_nothing_comes(router):
    out = run("echo", "rt/sim/planner/plan", "--router", router, "--count", "1", "--timeout", "0.5")
    assert out.returncode == 1
    assert "timed out after 0.5 s with 0 of 1 messages" in out.stderr


def test_echo_refuses_an_unknown_topic_id(router):
    out = run("echo", "twin/nope", "--router", router)
    assert out.returncode != 0
    assert "topic ids:" in out.stderr


def test_echo_yaml_output_names_key_and_type(router, streaming):
    out = run("echo", "rt/sim/twin/observed", "--router", router, "-n", "1", "--timeout", "10")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("--- rt/sim/twin/observed (ObservedState)")


def test_echo_on_a_key_nobody_publishes_says_so_and_names_the_closest_that_carry_traffic(router, streaming):
    out = run("echo", "twin/outcome", "--router", router, "--count", "1", "--timeout", "5")
    assert out.returncode == 1
    said = out.stderr.splitlines()
    assert said[0].startswith("nothing published on rt/sim/twin/outcome in 3 s (still listening); "), said
    assert "closest: rt/sim/twin/observed" in said[0]
    assert said[1] == "timed out after 5 s with 0 of 1 messages"

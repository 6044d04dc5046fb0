"""Record -> replay -> record: the second recording holds the same messages, in the same order.

Every process is real (router, two recorders, ``rtamp replay``); the test only
publishes the first traffic and compares the files. Both files also pass the
check the issue names: every recorded message validates against its channel's
JSON Schema, with the ``jsonschema`` package.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import jsonschema
from mcap.reader import make_reader

from benchmarks.payloads import observed_state
from common.bus import Bus
from common.messages import (
    DetectorVerdict,
    Header,
    Injection,
    MonitorInfo,
    MonitorStatus,
    MoveObject,
    Pose,
    ReactionRequest,
    SetEStop,
    StepEvent,
    Trigger,
    Vec3,
)
from common.procs import Proc, wait_for
from common.recording import Recording
from common.recording.channels import KEY
from common.topics import INJECTION, MONITOR_STATUS, OBSERVED, REACTION, STEP_EVENT, VERDICT, Topic

RTAMP = str(Path(sys.executable).parent / "rtamp")


@contextmanager
def recorder(router: str, bus: Bus, directory: Path, name: str) -> Iterator[Proc]:
    proc = Proc.module("services.recorder", "--router", router, "--set", f"directory={directory}",
                       "--set", f"file={name}", log=directory / f"{name}.log")  # fmt: skip
    try:
        wait_for(lambda: ("sim", "recorder") in bus.alive() or not proc.alive(), timeout=30)
        assert proc.alive(), proc.log.read_text()
        time.sleep(0.2)  # the subscription reaches the router just after the token
        yield proc
    finally:
        proc.stop()


def traffic(i: int) -> list[tuple[Topic, object]]:
    """Round ``i`` of a varied sequence: six types on six keys, unions and nested structs included."""
    h = Header(robot="sim", seq=i, stamp_ns=i * 2_000_000)
    fault = SetEStop(pressed=i % 2 == 0) if i % 3 else MoveObject(object="cup", delta=Vec3(0.01 * i))
    trigger = Trigger(rt="geom", monitor_id=f"m{i}", bindings={"o": "cup"}, value=0.5 * i,
                      offsets={"cup": Pose(position=Vec3(0.0, 0.01, 0.0))})  # fmt: skip
    return [
        (OBSERVED, observed_state(i)),
        (STEP_EVENT, StepEvent(header=h, plan_id="p", revision=i % 4, action_id=f"a{i}", step_id="s",
                               event=("started", "finished", "failed")[i % 3], reason="r" * (i % 2))),
        (INJECTION, Injection(header=h, request_id=f"inj{i}", fault=fault)),
        (REACTION, ReactionRequest(header=h, request_id=f"q{i}", policy="geom.adapt", plan_id="p",
                                   revision=1, triggers=[trigger], attempt=i % 3)),
        (MONITOR_STATUS, MonitorStatus(header=h, monitors=[MonitorInfo(monitor_id=f"m{i}", rt="geom")])),
        (VERDICT, DetectorVerdict(header=h, plan_id="p", action_id=f"a{i}", action_name="pick",
                                  success=0.9, failure=0.1, final=i % 5 == 0)),
    ]  # fmt: skip


def publish_traffic(bus: Bus, rounds: int) -> int:
    publishers = {topic: bus.publisher(topic) for topic, _msg in traffic(0)}
    sent = 0
    for i in range(rounds):
        for topic, msg in traffic(i):
            publishers[topic].publish(msg)
            sent += 1
        time.sleep(0.002)
    return sent


def replayable(path: Path) -> list[tuple[str, str, object]]:
    """(key, type, decoded message) of everything but health, in file order."""
    return [(r.key, r.type_name, r.message()) for r in Recording(path).messages() if "/health" not in r.key]


def assert_validates_against_channel_schemas(path: Path) -> int:
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        validators = {
            channel.id: jsonschema.Draft202012Validator(json.loads(summary.schemas[channel.schema_id].data))
            for channel in summary.channels.values()
            if KEY in channel.metadata
        }
        checked = 0
        for _schema, channel, message in reader.iter_messages():
            if channel.id in validators:
                validators[channel.id].validate(json.loads(message.data))
                checked += 1
    return checked


def test_record_replay_record_gives_the_same_messages_in_the_same_order(router, bus, tmp_path):
    with recorder(router, bus, tmp_path, "first.mcap") as first:
        sent = publish_traffic(bus, rounds=40)
        time.sleep(0.3)
        assert first.stop() == 0
    with recorder(router, bus, tmp_path, "second.mcap") as second:
        replay = [RTAMP, "replay", str(tmp_path / "first.mcap"), "--router", router, "--rate", "0"]
        out = subprocess.run(replay, capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        time.sleep(0.5)
        assert second.stop() == 0
    recorded, replayed = replayable(tmp_path / "first.mcap"), replayable(tmp_path / "second.mcap")
    assert len(recorded) == sent >= 200
    assert len({key for key, _t, _m in recorded}) == 6
    assert replayed == recorded
    for path in (tmp_path / "first.mcap", tmp_path / "second.mcap"):
        assert assert_validates_against_channel_schemas(path) >= sent

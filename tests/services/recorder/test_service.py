"""The recorder process on a private router: what it records, and what a crash costs."""

from __future__ import annotations

import re
import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import msgspec
import pytest
from mcap.reader import make_reader

from benchmarks.payloads import observed_state
from common import codec
from common.bus import Bus, encoding_for
from common.messages import Header, ObservedState, Pose, StepEvent, WorldDescription
from common.procs import Proc, wait_for
from common.recording import Recording
from common.recording.parts import part_path, parts
from common.topics import OBSERVED, STEP_EVENT, WORLD, health_topic

FLUSH_PERIOD_S = 1.0


def start_recorder(router: str, tmp_path: Path, *extra: str) -> Proc:
    return Proc.module(
        "services.recorder",
        "--router", router,
        "--set", f"directory={tmp_path}",
        "--set", "file=rec.mcap",
        "--set", f"flush_period_s={FLUSH_PERIOD_S}",
        *extra,
        log=tmp_path / "recorder.log",
    )  # fmt: skip


@contextmanager
def running_recorder(router: str, bus: Bus, tmp_path: Path, *extra: str) -> Iterator[Proc]:
    """A recorder that is ready (token seen, subscription settled), stopped on exit."""
    proc = start_recorder(router, tmp_path, *extra)
    try:
        wait_for(lambda: ("sim", "recorder") in bus.alive() or not proc.alive(), timeout=30)
        assert proc.alive(), proc.log.read_text()
        time.sleep(0.2)  # the recorder's subscription reaches the router just after its token
        yield proc
    finally:
        proc.stop()


@pytest.fixture
def recorder(router, bus, tmp_path) -> Iterator[Proc]:
    with running_recorder(router, bus, tmp_path) as proc:
        yield proc


def observed(seq: int) -> ObservedState:
    return ObservedState(header=Header(robot="sim", seq=seq, stamp_ns=seq * 2_000_000))


def test_records_the_robots_traffic_and_finishes_the_file_on_sigterm(bus, recorder, tmp_path):
    pub, steps = bus.publisher(OBSERVED), bus.publisher(STEP_EVENT)
    for i in range(50):
        pub.publish(observed(i))
    steps.publish(StepEvent(header=steps.header(1), plan_id="p", revision=0, action_id="a", step_id="s",
                            event="finished"))  # fmt: skip
    bus.publisher(OBSERVED, robot="other").publish(observed(99))
    time.sleep(0.3)
    assert recorder.stop() == 0
    rec = Recording(tmp_path / "rec.mcap")
    got = list(rec.messages())
    assert [r.message().header.seq for r in got if r.key == OBSERVED.key("sim")] == list(range(50))
    assert {r.key for r in got} >= {OBSERVED.key("sim"), STEP_EVENT.key("sim"), "rt/sim/recorder/health"}
    assert not any(r.key.startswith("rt/other/") for r in got)
    assert not rec.truncated
    with (tmp_path / "rec.mcap").open("rb") as f:
        assert make_reader(f).get_summary() is not None  # Foxglove seeks with it


def _recorded_seqs(rec: Recording) -> list[int]:
    return [r.message().header.seq for r in rec.messages() if r.key == OBSERVED.key("sim")]


def test_a_killed_recorder_keeps_everything_its_periodic_flush_wrote(bus, recorder, tmp_path):
    """What a kill can lose is bounded by the flush period (a timing, measured by `rtamp bench bus`); what
    is observable whatever the load is that the recorder flushes by itself, and that a kill loses none of
    what it flushed."""
    pub, path = bus.publisher(OBSERVED), tmp_path / "rec.mcap"
    for seq in range(100):
        pub.publish(observed(seq))
    wait_for(lambda: 99 in _recorded_seqs(Recording(path)), timeout=30, period=0.2)
    for seq in range(100, 150):
        pub.publish(observed(seq))
    recorder.signal(signal.SIGKILL)
    recorder.stop()
    rec = Recording(path)
    seqs = _recorded_seqs(rec)
    assert rec.truncated, "killed: no summary"
    assert seqs[:100] == list(range(100))
    assert seqs == list(range(len(seqs))), "what survives is everything up to a point, in order"


def test_undecodable_payloads_are_counted_in_health_and_not_recorded(bus, recorder, tmp_path):
    bad = bus.publisher(OBSERVED)
    bad.put_raw(b"\xc1 is never valid msgpack")
    bus.session.put(OBSERVED.key("sim"), b"untyped: the encoding names no message type")
    bad.publish(observed(7))

    def decode_errors() -> int:
        replies = bus.query(health_topic("recorder").key("sim"))
        return replies[0][1].counters.get("decode_errors", 0) if replies else 0

    wait_for(lambda: decode_errors() == 2, timeout=30)
    assert recorder.stop() == 0
    seqs = [
        r.message().header.seq for r in Recording(tmp_path / "rec.mcap").messages() if "observed" in r.key
    ]
    assert seqs == [7]


def test_only_the_catalogued_type_is_recorded_on_each_key_the_rest_counted_by_key_and_reason(
    bus, recorder, tmp_path
):
    steps_as_observed = bus.session.declare_publisher(OBSERVED.key("sim"), encoding=encoding_for(StepEvent))
    step = StepEvent(header=Header("sim", 0, 0), plan_id="p", revision=0, action_id="a", step_id="s",
                     event="finished")  # fmt: skip
    steps_as_observed.put(codec.encode(step))
    uncatalogued = bus.session.declare_publisher("rt/sim/stranger/thing", encoding=encoding_for(StepEvent))
    uncatalogued.put(codec.encode(step))
    world = bus.publisher(WORLD)
    empty = WorldDescription(Header("sim", 0, 0), scene="plug", seed=0, robot="openarm")
    world.publish(empty)
    box = {"name": "table", "shape": "box", "size": [0.5], "pose": msgspec.to_builtins(Pose())}
    world.put_raw(msgspec.msgpack.encode({**msgspec.to_builtins(empty), "objects": [box]}))
    bus.publisher(OBSERVED).publish(observed(7))

    def rejected() -> dict:
        replies = bus.query(health_topic("recorder").key("sim"))
        return replies[0][1].rejected if replies else {}

    wait_for(lambda: len(rejected()) == 3, timeout=30)
    assert rejected() == {
        OBSERVED.key("sim"): {"wrong type": 1},
        "rt/sim/stranger/thing": {"not catalogued": 1},
        WORLD.key("sim"): {"does not decode": 1},
    }
    health = bus.query(health_topic("recorder").key("sim"))[0][1]
    assert health.state == "ready", health.reason
    assert recorder.stop() == 0
    got = list(Recording(tmp_path / "rec.mcap").messages())
    assert [r.message().header.seq for r in got if r.key == OBSERVED.key("sim")] == [7]
    assert not [r for r in got if "stranger" in r.key]
    assert [type(r.message()) for r in got if r.key == WORLD.key("sim")] == [WorldDescription]


def test_refuses_to_start_over_an_existing_recording(router, tmp_path):
    (tmp_path / "rec.mcap").write_bytes(b"an older run")
    proc = start_recorder(router, tmp_path)
    code = proc.exit_code(15)
    assert code == 1
    assert f"cannot create recording {tmp_path / 'rec.mcap'}" in proc.log.read_text()
    assert (tmp_path / "rec.mcap").read_bytes() == b"an older run"


def test_invalid_config_names_the_field(router, tmp_path):
    proc = start_recorder(router, tmp_path, "--set", "flush_period_s=0")
    code = proc.exit_code(15)
    assert code == 2
    assert "flush_period_s" in proc.log.read_text()


def test_refuses_to_start_where_the_directory_cannot_be_made(router, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    proc = start_recorder(router, tmp_path, "--set", f"directory={blocker / 'recordings'}")
    code = proc.exit_code(15)
    assert code == 1
    assert f"cannot create the recordings directory {blocker / 'recordings'}" in proc.log.read_text()


@pytest.mark.parametrize("limit", ["rotate_s=0.5", "rotate_mb=0.004"])
def test_rotation_splits_the_recording_into_complete_parts_losing_nothing(router, bus, tmp_path, limit):
    with running_recorder(router, bus, tmp_path, "--set", "flush_period_s=0.25", "--set", limit) as proc:
        pub = bus.publisher(OBSERVED)
        for i in range(200):  # 2 s at 100 Hz, a kilobyte a message
            pub.publish(observed_state(i))
            time.sleep(0.01)
        time.sleep(0.3)
        assert proc.stop() == 0
    files = parts(tmp_path / "rec.mcap")
    assert len(files) >= 3, [f.name for f in files]
    seqs: list[int] = []
    for n, path in enumerate(files):
        with path.open("rb") as f:
            assert make_reader(f).get_summary() is not None, f"{path.name} is not finished"
        rec = Recording(path)
        seqs += [r.message().header.seq for r in rec.messages() if r.key == OBSERVED.key("sim")]
        assert (rec.metadata["robot"], rec.metadata["part"]) == ("sim", str(n))
    assert seqs == list(range(200))


def test_retention_deletes_the_oldest_parts_keeping_room_for_the_current_one_within_the_bound(
    router, bus, tmp_path
):
    rotate_mb, keep_mb = 0.004, 0.1
    notes = tmp_path / "notes.txt"
    notes.write_text("not a recording: never deleted")
    bounds = ("--set", "flush_period_s=0.25", "--set", f"rotate_mb={rotate_mb}",
              "--set", f"keep_mb={keep_mb}")  # fmt: skip
    with running_recorder(router, bus, tmp_path, *bounds) as proc:
        pub = bus.publisher(OBSERVED)
        for i in range(300):  # 3 s at 100 Hz, a kilobyte a message: over ten parts
            pub.publish(observed_state(i))
            time.sleep(0.01)
        time.sleep(0.3)
        assert proc.stop() == 0
    first = tmp_path / "rec.mcap"
    deleted = re.findall(r"deleted recording (\S+) \(", proc.output())
    left = parts(first)
    assert deleted, proc.output()
    assert deleted == [str(part_path(first, i)) for i in range(len(deleted))], "the oldest first"
    assert left == [part_path(first, i) for i in range(len(deleted), len(deleted) + len(left))]
    on_disk = sum(p.stat().st_size for p in left[:-1])  # all but the part being written at the stop
    assert on_disk <= (keep_mb - rotate_mb) * 1e6, "room left for the part being written to reach rotate_mb"
    assert notes.exists()


def test_a_size_bound_below_the_part_size_is_refused_naming_both(router, tmp_path):
    proc = start_recorder(router, tmp_path, "--set", "rotate_mb=100", "--set", "keep_mb=50")
    code = proc.exit_code(15)
    assert code == 2
    assert "keep_mb=50 must be above rotate_mb=100" in proc.log.read_text()

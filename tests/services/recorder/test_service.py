"""The recorder process on a private router: what it records, and what a crash costs."""

from __future__ import annotations

import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from mcap.reader import make_reader

from benchmarks.payloads import observed_state
from common.bus import Bus
from common.messages import Header, ObservedState, StepEvent
from common.procs import Proc, wait_for
from common.recording import Recording
from common.recording.parts import parts
from common.topics import OBSERVED, STEP_EVENT, health_topic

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
        wait_for(lambda: ("sim", "recorder") in bus.alive() or not proc.alive(), timeout=15)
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


def test_a_killed_recorder_loses_at_most_about_a_flush_period(bus, recorder, tmp_path):
    pub = bus.publisher(OBSERVED)
    sent_at: list[float] = []
    while len(sent_at) < 250:  # 2.5 s at 100 Hz
        pub.publish(observed(len(sent_at)))
        sent_at.append(time.monotonic())
        time.sleep(0.01)
    recorder.signal(signal.SIGKILL)
    killed_at = time.monotonic()
    recorder.stop()
    rec = Recording(tmp_path / "rec.mcap")
    seqs = [r.message().header.seq for r in rec.messages() if r.key == OBSERVED.key("sim")]
    assert rec.truncated
    assert seqs == list(range(len(seqs)))
    lost_s = killed_at - sent_at[seqs[-1]]
    assert lost_s <= FLUSH_PERIOD_S + 0.3, f"lost the last {lost_s:.2f} s"


def test_undecodable_payloads_are_counted_in_health_and_not_recorded(bus, recorder, tmp_path):
    bad = bus.publisher(OBSERVED)
    bad.put_raw(b"\xc1 is never valid msgpack")
    bus.session.put(OBSERVED.key("sim"), b"untyped: the encoding names no message type")
    bad.publish(observed(7))

    def decode_errors() -> int:
        replies = bus.query(health_topic("recorder").key("sim"))
        return replies[0][1].counters.get("decode_errors", 0) if replies else 0

    wait_for(lambda: decode_errors() == 2, timeout=5)
    assert recorder.stop() == 0
    seqs = [
        r.message().header.seq for r in Recording(tmp_path / "rec.mcap").messages() if "observed" in r.key
    ]
    assert seqs == [7]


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

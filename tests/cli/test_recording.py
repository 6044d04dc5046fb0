"""``rtamp record``, ``rtamp replay`` and ``rtamp recording info|list`` as a user runs them."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import msgspec
import pytest
from mcap.reader import make_reader

from common.messages import Header, ObservedState
from common.procs import Proc, free_port, port_is_listening, wait_for
from common.recording import McapLog, Recording
from common.topics import OBSERVED

RTAMP = str(Path(sys.executable).parent / "rtamp")
T0 = 1_700_000_000_000_000_000


def run(*args: str, timeout: float = 30) -> subprocess.CompletedProcess[str]:
    return subprocess.run([RTAMP, *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def sample(tmp_path) -> Path:
    """Ten observed states 10 ms apart, recorded as the recorder would have."""
    path = tmp_path / "sample.mcap"
    with McapLog(path, metadata={"robot": "sim"}) as log:
        for i in range(10):
            state = ObservedState(header=Header(robot="sim", seq=i, stamp_ns=i * 1000))
            log.write(OBSERVED.key("sim"), state, T0 + i * 10_000_000)
    return path


def test_info_lists_channels_counts_and_metadata(sample):
    out = run("recording", "info", str(sample))
    assert out.returncode == 0, out.stderr
    assert "rt/sim/twin/observed" in out.stdout and "ObservedState" in out.stdout
    assert "robot: sim" in out.stdout


def test_list_shows_recordings_of_a_directory(sample):
    out = run("recording", "list", str(sample.parent))
    assert out.returncode == 0, out.stderr
    assert "sample.mcap" in out.stdout


def test_replay_of_a_missing_file_says_so(tmp_path):
    out = run("replay", str(tmp_path / "nope.mcap"))
    assert out.returncode == 2
    assert "no recording at" in out.stderr


def test_replay_publishes_the_recording_on_the_bus(router, bus, sample):
    got: list[ObservedState] = []
    bus.subscribe(OBSERVED, got.append)
    time.sleep(0.3)
    out = run("replay", str(sample), "--router", router, "--rate", "0")
    assert out.returncode == 0, out.stderr
    wait_for(lambda: len(got) == 10, timeout=30)
    assert [m.header.seq for m in got] == list(range(10))


def test_record_writes_what_is_published_until_stopped(router, bus, tmp_path):
    proc = Proc([RTAMP, "record", "--router", router, "--directory", str(tmp_path), "--out", "r.mcap"],
                log=tmp_path / "record.log")  # fmt: skip
    try:
        wait_for(lambda: ("sim", "recorder") in bus.alive() or not proc.alive(), timeout=30)
        time.sleep(0.2)
        pub = bus.publisher(OBSERVED)
        for i in range(5):
            pub.publish(ObservedState(header=pub.header(i)))
        time.sleep(0.3)
    finally:
        code = proc.stop()
    assert code == 0, proc.log.read_text()
    keys = [r.key for r in Recording(tmp_path / "r.mcap").messages()]
    assert keys.count(OBSERVED.key("sim")) == 5


def publish_until_killed(bus, proc: Proc, rate_hz: float, seconds: float) -> tuple[list[float], float]:
    """Publish observed states with seq 0, 1, ... at ``rate_hz``, then SIGKILL ``proc``.

    Returns when each seq was sent and when the kill happened (monotonic seconds).
    """
    pub = bus.publisher(OBSERVED)
    sent_at: list[float] = []
    start = time.monotonic()
    while (now := time.monotonic()) - start < seconds:
        pub.publish(ObservedState(header=pub.header(len(sent_at))))
        sent_at.append(now)
        time.sleep(max(0.0, start + len(sent_at) / rate_hz - time.monotonic()))
    proc.signal(signal.SIGKILL)
    return sent_at, time.monotonic()


def test_log_recover_restores_a_killed_recorders_file_up_to_about_a_second_before(router, bus, tmp_path):
    proc = Proc.module("services.recorder", "--router", router, "--set", f"directory={tmp_path}",
                       "--set", "file=rec.mcap", log=tmp_path / "recorder.log")  # fmt: skip
    try:
        wait_for(lambda: ("sim", "recorder") in bus.alive() or not proc.alive(), timeout=30)
        time.sleep(0.2)
        sent_at, killed_at = publish_until_killed(bus, proc, rate_hz=500, seconds=3.0)
    finally:
        assert proc.stop() == -signal.SIGKILL
    out = run("log", "recover", str(tmp_path / "rec.mcap"))
    assert out.returncode == 0, out.stderr
    assert "ended early" in out.stdout
    with (tmp_path / "rec.recovered.mcap").open("rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        messages = [(c.topic, m.data) for _s, c, m in reader.iter_messages()]
    seqs = [
        msgspec.json.decode(d, type=ObservedState).header.seq for t, d in messages if t == OBSERVED.key("sim")
    ]
    assert seqs == list(range(len(seqs)))
    old_enough = sum(1 for t in sent_at if t < killed_at - 1.5)
    assert len(seqs) >= old_enough > 0, f"kept {len(seqs)} of {len(sent_at)}; {old_enough} were > 1.5 s old"
    assert f"{len(messages)} messages" in out.stdout


def test_log_recover_refuses_to_overwrite_without_force(sample, tmp_path):
    target = tmp_path / "out.mcap"
    target.write_bytes(b"keep me")
    out = run("log", "recover", str(sample), "-o", str(target))
    assert out.returncode == 2
    assert "--force" in out.stderr and target.read_bytes() == b"keep me"
    out = run("log", "recover", str(sample), "-o", str(target), "--force")
    assert out.returncode == 0, out.stderr
    assert [r.message().header.seq for r in Recording(target).messages()] == list(range(10))


def test_record_live_serves_foxglove_websocket(router, bus, tmp_path):
    port = free_port()
    proc = Proc([RTAMP, "record", "--router", router, "--directory", str(tmp_path), "--out", "r.mcap",
                 "--live", "--live-port", str(port)], log=tmp_path / "record.log")  # fmt: skip
    try:
        wait_for(lambda: port_is_listening(port) or not proc.alive(), timeout=30)
        assert proc.alive(), proc.log.read_text()
    finally:
        assert proc.stop() == 0, proc.log.read_text()
    assert not port_is_listening(port)

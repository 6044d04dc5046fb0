"""Retention: the oldest recordings go first, beyond a size or an age; nothing else is ever deleted."""

from __future__ import annotations

import logging
import os
import struct
import subprocess
import sys
from pathlib import Path

import foxglove

from common.procs import ROOT
from common.recording import McapLog, recover
from common.recording.retention import is_recording, prune
from tests.common.recording.test_writer import T0, observed

NOW = 1_800_000_000.0
HOUR = 3600.0


def recording(path: Path, messages: int, written_s: float) -> Path:
    """A recording like the recorder's (``rtamp.recording`` metadata first), last written at ``written_s``."""
    with McapLog(path, metadata={"robot": "sim"}) as log:
        for i in range(messages):
            log.write("rt/sim/twin/observed", observed(i), T0 + i)
    os.utime(path, (written_s, written_s))
    return path


def sizes(*paths: Path) -> int:
    return sum(p.stat().st_size for p in paths)


def test_the_oldest_go_first_until_the_rest_and_room_for_the_current_part_fit(tmp_path, caplog):
    old = [recording(tmp_path / f"r{i}.mcap", 50, NOW - (10 - i) * HOUR) for i in range(4)]
    current = recording(tmp_path / "now.mcap", 1, NOW)
    reserve = old[0].stat().st_size
    keep = reserve + sizes(*old[2:])  # room for the current part to grow to one old part's size
    with caplog.at_level(logging.INFO, logger="common.recording.retention"):
        deleted = prune(tmp_path, current=current, keep_bytes=keep, keep_age_s=0, reserve_bytes=reserve,
                        now_s=NOW)  # fmt: skip
    assert [d.path for d in deleted] == old[:2]
    assert sorted(p.name for p in tmp_path.glob("*.mcap")) == ["now.mcap", "r2.mcap", "r3.mcap"]
    assert deleted[0].size_bytes > 0 and deleted[0].age_s == 10 * HOUR
    logged = [r.getMessage() for r in caplog.records]
    assert len(logged) == 2 and str(old[0]) in logged[0] and "10.00 h ago" in logged[0], logged


def test_recordings_older_than_the_age_bound_go_whatever_their_size(tmp_path):
    week = 7 * 24 * HOUR
    stale = recording(tmp_path / "stale.mcap", 5, NOW - week - 1)
    fresh = recording(tmp_path / "fresh.mcap", 5, NOW - week + 60)
    current = recording(tmp_path / "now.mcap", 1, NOW - 2 * week)  # old as it looks, it is being written
    deleted = prune(tmp_path, current=current, keep_bytes=0, keep_age_s=week, reserve_bytes=0, now_s=NOW)
    assert [d.path for d in deleted] == [stale]
    assert "older than 7 days" in deleted[0].why
    assert fresh.exists() and current.exists()


def test_the_part_being_written_stays_even_when_it_alone_is_over_the_bound(tmp_path):
    current = recording(tmp_path / "now.mcap", 50, NOW - HOUR)
    older = recording(tmp_path / "older.mcap", 50, NOW - 2 * HOUR)
    deleted = prune(tmp_path, current=current, keep_bytes=100, keep_age_s=60, reserve_bytes=0, now_s=NOW)
    assert [d.path for d in deleted] == [older]
    assert current.exists()


def test_a_part_another_writer_still_writes_is_never_deleted(tmp_path):
    other = McapLog(tmp_path / "other.mcap", metadata={"robot": "sim"})  # another recorder, still writing
    other.write("rt/sim/twin/observed", observed(0), T0)
    other.flush()
    os.utime(other.path, (NOW - 30 * 24 * HOUR,) * 2)
    current = recording(tmp_path / "now.mcap", 1, NOW)
    try:
        assert prune(tmp_path, current=current, keep_bytes=1, keep_age_s=60, reserve_bytes=0, now_s=NOW) == []
        assert other.path.exists()
    finally:
        other.close()
    os.utime(other.path, (NOW - 30 * 24 * HOUR,) * 2)
    assert [d.path for d in prune(tmp_path, current=current, keep_bytes=0, keep_age_s=60, reserve_bytes=0,
                                  now_s=NOW)] == [other.path], "closed, it goes like any old one"  # fmt: skip


def test_only_recordings_directly_in_the_directory_are_ever_deleted(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("not a recording")
    not_ours = tmp_path / "other-tool.mcap"
    foxglove.open_mcap(not_ours, context=foxglove.Context()).close()  # MCAP, but not the recorder's
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"a .mcap that is not MCAP")
    damaged = tmp_path / "damaged.mcap"  # MCAP's magic, then a header whose profile is not UTF-8
    profile = struct.pack("<I", 2) + b"\xff\xfe" + struct.pack("<I", 0)
    damaged.write_bytes(b"\x89MCAP0\r\n\x01" + struct.pack("<Q", len(profile)) + profile)
    (tmp_path / "sub").mkdir()
    nested = recording(tmp_path / "sub" / "nested.mcap", 5, NOW - 100 * HOUR)
    link = tmp_path / "link.mcap"
    link.symlink_to(nested)
    unmarked = tmp_path / "unmarked.mcap"
    with McapLog(unmarked) as log:  # no metadata: written by McapLog, but not by a recorder
        log.write("rt/sim/twin/observed", observed(0), T0)
    keep = {notes, not_ours, garbage, damaged, nested, link, unmarked}
    for path in keep - {link}:
        os.utime(path, (NOW - 100 * HOUR, NOW - 100 * HOUR))
    current = recording(tmp_path / "now.mcap", 1, NOW)
    deleted = prune(tmp_path, current=current, keep_bytes=1, keep_age_s=1, reserve_bytes=0, now_s=NOW)
    assert deleted == []
    assert all(p.exists() for p in keep)


def test_a_recovered_copy_and_a_killed_recorders_file_are_recordings(tmp_path):
    killed = tmp_path / "killed.mcap"
    script = (
        "import os, signal\n"
        "from common.recording import McapLog\n"
        "from tests.common.recording.test_writer import observed\n"
        f"log = McapLog({str(killed)!r}, metadata={{'robot': 'sim'}})\n"
        "log.write('rt/sim/twin/observed', observed(0), 1)\n"
        "log.flush()\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, timeout=30)
    assert proc.returncode == -9, proc.stderr.decode()
    recovered = tmp_path / "killed.recovered.mcap"
    recover(killed, recovered)
    assert is_recording(killed) and is_recording(recovered)
    assert not is_recording(tmp_path / "missing.mcap")

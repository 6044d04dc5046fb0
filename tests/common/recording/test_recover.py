"""Recovery: a cut recording becomes a complete MCAP with every message that was readable."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from common.recording import McapLog, Recording, RecordingError
from common.recording.recover import RECOVERY_METADATA, recover, recovered_path
from tests.common.recording.test_writer import T0, health, observed

N = 60


def read_back(path: Path) -> tuple[list[tuple[str, int, bytes]], object]:
    """Every message (topic, log time, data) through the summary-seeking reader, and the summary."""
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = [(c.topic, m.log_time, m.data) for _s, c, m in reader.iter_messages(log_time_order=False)]
    return messages, summary


@pytest.fixture(scope="module")
def complete(tmp_path_factory) -> Path:
    """A finished recording of several small chunks: states, health, and a metadata record."""
    path = tmp_path_factory.mktemp("recover") / "complete.mcap"
    with McapLog(path, chunk_size=4096, metadata={"robot": "sim"}, view_rate_hz=0) as log:
        for i in range(N):
            log.write("rt/sim/twin/observed", observed(i), T0 + i * 1_000_000)
            if i % 20 == 0:
                log.write("rt/sim/twin/health", health("ready" if i else "starting", i), T0 + i * 1_000_000)
                log.flush()
    return path


def test_a_complete_recording_is_copied_whole(complete, tmp_path):
    got = recover(complete, tmp_path / "copy.mcap")
    original, _ = read_back(complete)
    copied, summary = read_back(tmp_path / "copy.mcap")
    assert copied == original
    assert not got.truncated
    assert (got.messages, got.metadata) == (len(original), 1)
    assert summary.statistics.message_count == len(original)
    assert {m.name for m in summary.metadata_indexes} == {"rtamp.recording", RECOVERY_METADATA}


@settings(max_examples=40, deadline=None)
@given(fraction=st.floats(0, 1))
def test_a_recording_cut_anywhere_recovers_to_a_readable_prefix(complete, fraction):
    data = complete.read_bytes()
    cut = round(fraction * len(data))
    original, _ = read_back(complete)
    with tempfile.TemporaryDirectory() as tmp:
        source, target = Path(tmp) / "cut.mcap", Path(tmp) / "out.mcap"
        source.write_bytes(data[:cut])
        got = recover(source, target)
        messages, summary = read_back(target)
    assert summary is not None
    assert messages == original[: len(messages)]
    assert got.messages == len(messages)
    assert got.truncated == (cut < len(data))


@pytest.mark.parametrize("cut", [0, 3, 8, 9, 100])
def test_a_file_cut_in_its_first_bytes_recovers_empty(complete, tmp_path, cut):
    source = tmp_path / "cut.mcap"
    source.write_bytes(complete.read_bytes()[:cut])
    got = recover(source, tmp_path / "out.mcap")
    messages, summary = read_back(tmp_path / "out.mcap")
    assert (messages, got.messages, got.truncated) == ([], 0, True)
    assert summary.statistics.message_count == 0


def test_recovered_file_reads_back_as_a_recording_with_its_metadata(complete, tmp_path):
    source = tmp_path / "cut.mcap"
    source.write_bytes(complete.read_bytes()[: complete.stat().st_size // 2])
    recover(source, tmp_path / "out.mcap")
    rec = Recording(tmp_path / "out.mcap")
    seqs = [r.message().header.seq for r in rec.messages() if r.key.endswith("/observed")]
    assert seqs == list(range(len(seqs))) and seqs
    assert rec.metadata["robot"] == "sim"
    assert not rec.truncated


def test_refuses_to_overwrite_unless_asked(complete, tmp_path):
    target = tmp_path / "out.mcap"
    target.write_bytes(b"keep me")
    with pytest.raises(RecordingError, match="already exists"):
        recover(complete, target)
    assert target.read_bytes() == b"keep me"
    assert recover(complete, target, overwrite=True).messages > 0


def test_refuses_to_recover_onto_its_source(complete):
    with pytest.raises(RecordingError, match="onto itself"):
        recover(complete, complete, overwrite=True)


def test_raises_if_source_is_missing_or_not_mcap(tmp_path):
    with pytest.raises(RecordingError, match="no recording at"):
        recover(tmp_path / "missing.mcap", tmp_path / "out.mcap")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"definitely not an mcap file")
    with pytest.raises(RecordingError, match="is not an MCAP file"):
        recover(bad, tmp_path / "out.mcap")
    assert not (tmp_path / "out.mcap").exists()


def test_default_output_sits_beside_the_source():
    assert recovered_path(Path("runs/rec.mcap")) == Path("runs/rec.recovered.mcap")

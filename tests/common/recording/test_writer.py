"""McapLog and Recording: what is written is read back, also from a writer that was killed."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from mcap.reader import make_reader

from common.messages import (
    Header,
    Health,
    ObservedState,
    Pose,
    ReactionRequest,
    StepEvent,
    Vec3,
)
from common.procs import ROOT
from common.recording import McapLog, Recording, RecordingError, ViewError
from common.recording.channels import DERIVED, KEY, TYPE
from common.recording.parts import part_path, parts
from common.recording.views import RobotViews

T0 = 1_700_000_000_000_000_000


def observed(seq: int) -> ObservedState:
    return ObservedState(
        header=Header(robot="sim", seq=seq, stamp_ns=seq * 2_000_000),
        objects={"cup": Pose(position=Vec3(0.3, 0.0, 0.01 * seq))},
        end_effectors={"left": Pose()},
    )


def health(state: str, seq: int) -> Health:
    return Health(header=Header(robot="sim", seq=seq, stamp_ns=0), service="twin", state=state)


def write_sample(path) -> list[tuple[str, object]]:
    sent = [("rt/sim/twin/observed", observed(i)) for i in range(5)]
    sent.append(("rt/sim/executor/step_event", StepEvent(
        header=Header(robot="sim", seq=0, stamp_ns=9), plan_id="p", revision=1,
        action_id="a1", step_id="s2", event="failed", reason="slipped",
    )))  # fmt: skip
    sent += [("rt/sim/twin/health", health(s, i)) for i, s in enumerate(["ready", "ready", "degraded"])]
    with McapLog(path, metadata={"robot": "sim"}, view_rate_hz=0) as log:
        for i, (key, msg) in enumerate(sent):
            log.write(key, msg, T0 + i * 1_000_000)
    return sent


def test_messages_read_back_equal_in_order_with_keys_and_log_times(tmp_path):
    path = tmp_path / "a.mcap"
    sent = write_sample(path)
    rec = Recording(path)
    got = list(rec.messages())
    assert [(r.key, r.message()) for r in got] == sent
    assert [r.log_time_ns for r in got] == [T0 + i * 1_000_000 for i in range(len(sent))]
    assert not rec.truncated
    assert rec.metadata == {"robot": "sim", "part": "0"}


def test_a_message_the_views_cannot_show_is_recorded_all_the_same(tmp_path, monkeypatch):
    def cannot(*_args) -> None:
        raise IndexError("list index out of range")

    path = tmp_path / "a.mcap"
    with McapLog(path, metadata={"robot": "sim"}, view_rate_hz=0) as log:
        monkeypatch.setattr(RobotViews, "show", cannot)
        said = r"cannot show the ObservedState on rt/sim/twin/observed.*IndexError"
        with pytest.raises(ViewError, match=said):
            log.write("rt/sim/twin/observed", observed(1), T0)
        monkeypatch.undo()
        log.write("rt/sim/twin/observed", observed(2), T0 + 1)
    assert [r.message().header.seq for r in Recording(path).messages()] == [1, 2]


def test_select_keeps_only_the_keys_it_accepts(tmp_path):
    path = tmp_path / "a.mcap"
    write_sample(path)
    keys = {r.key for r in Recording(path).messages(lambda key: key.endswith("/observed"))}
    assert keys == {"rt/sim/twin/observed"}


def test_channels_are_json_with_jsonschema_named_after_the_type(tmp_path):
    path = tmp_path / "a.mcap"
    write_sample(path)
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    recorded = {c.topic: c for c in summary.channels.values() if KEY in c.metadata}
    assert set(recorded) == {"rt/sim/twin/observed", "rt/sim/executor/step_event", "rt/sim/twin/health"}
    for channel in recorded.values():
        schema = summary.schemas[channel.schema_id]
        assert (channel.message_encoding, schema.encoding) == ("json", "jsonschema")
        assert schema.name == channel.metadata[TYPE]


def test_foxglove_views_show_frames_scene_and_events(tmp_path):
    path = tmp_path / "a.mcap"
    write_sample(path)
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    derived = {c.topic: c for c in summary.channels.values() if DERIVED in c.metadata}
    schemas = {topic: summary.schemas[c.schema_id].name for topic, c in derived.items()}
    assert schemas == {
        "/sim/tf": "foxglove.FrameTransforms",
        "/sim/scene": "foxglove.SceneUpdate",
        "/sim/log": "foxglove.Log",
    }
    counts = {
        derived_topic: summary.statistics.channel_message_counts[c.id] for derived_topic, c in derived.items()
    }
    # a transform per state, one scene (the object set never changed), and log lines for
    # the failed step and the two health *changes* (the repeated "ready" is not one)
    assert counts == {"/sim/tf": 5, "/sim/scene": 1, "/sim/log": 3}


def test_a_killed_writer_keeps_everything_up_to_its_last_flush(tmp_path):
    path = tmp_path / "killed.mcap"
    script = textwrap.dedent(f"""
        import os, signal
        from common.recording import McapLog
        from tests.common.recording.test_writer import observed
        log = McapLog({str(path)!r})
        for i in range(30):
            log.write("rt/sim/twin/observed", observed(i), {T0} + i)
            if i == 19:
                log.flush()
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, timeout=30)
    assert proc.returncode == -9, proc.stderr.decode()
    rec = Recording(path)
    seqs = [r.message().header.seq for r in rec.messages()]
    assert seqs == list(range(20))
    assert rec.truncated


def test_raises_if_recording_already_exists(tmp_path):
    path = tmp_path / "a.mcap"
    write_sample(path)
    with pytest.raises(RecordingError, match="cannot create recording"):
        McapLog(path)


def test_raises_if_file_is_missing_or_not_mcap(tmp_path):
    with pytest.raises(RecordingError, match="no recording at"):
        Recording(tmp_path / "missing.mcap")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"definitely not an mcap file")
    with pytest.raises(RecordingError, match="is not an MCAP file"):
        list(Recording(bad).messages())


def test_reaction_request_becomes_a_log_line(tmp_path):
    path = tmp_path / "r.mcap"
    msg = ReactionRequest(header=Header(robot="sim", seq=0, stamp_ns=1), request_id="q", policy="geom.adapt",
                          plan_id="p", revision=0)  # fmt: skip
    with McapLog(path) as log:
        log.write("rt/sim/reactivity/reaction", msg, T0)
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    by_topic = {c.topic: c.id for c in summary.channels.values()}
    assert summary.statistics.channel_message_counts[by_topic["/sim/log"]] == 1


def test_raises_if_key_is_not_a_robot_key(tmp_path):
    with McapLog(tmp_path / "k.mcap") as log, pytest.raises(RecordingError, match="keys are rt/<robot>/"):
        log.write("twin/observed", observed(0), T0)


def test_rotation_makes_self_contained_parts_that_together_hold_every_message_once(tmp_path):
    first = tmp_path / "rot.mcap"
    with McapLog(first, metadata={"robot": "sim"}, view_rate_hz=0) as log:
        for i in range(30):
            log.write("rt/sim/twin/observed", observed(i), T0 + i)
            if i % 10 == 9:
                log.flush()
                log.rotate()
    paths = parts(first)
    assert [p.name for p in paths] == ["rot.mcap", "rot.001.mcap", "rot.002.mcap", "rot.003.mcap"]
    seqs = []
    for n, path in enumerate(paths):
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()  # each part is finished on its own
        topics = {c.topic for c in summary.channels.values()}
        rec = Recording(path)
        part_seqs = [r.message().header.seq for r in rec.messages()]
        assert rec.metadata == {"robot": "sim", "part": str(n)}
        if part_seqs:  # the last part, opened by the last rotate, holds nothing yet
            assert {"rt/sim/twin/observed", "/sim/tf", "/sim/scene"} <= topics
        seqs += part_seqs
    assert seqs == list(range(30))


def test_rotation_refuses_to_write_over_an_existing_part(tmp_path):
    (tmp_path / "rot.001.mcap").write_bytes(b"an older run")
    with (
        McapLog(tmp_path / "rot.mcap") as log,
        pytest.raises(RecordingError, match=r"cannot create recording .*rot\.001\.mcap"),
    ):
        log.rotate()
    assert (tmp_path / "rot.001.mcap").read_bytes() == b"an older run"


def test_frames_are_derived_at_most_at_the_view_rate(tmp_path):
    path = tmp_path / "v.mcap"
    with McapLog(path, view_rate_hz=10) as log:
        for i in range(100):  # 1 s of states at 100 Hz of log time
            log.write("rt/sim/twin/observed", observed(i), T0 + i * 10_000_000)
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    counts = {c.topic: summary.statistics.channel_message_counts[c.id] for c in summary.channels.values()}
    assert counts == {"rt/sim/twin/observed": 100, "/sim/tf": 10, "/sim/scene": 1}


def test_part_names_keep_the_first_and_number_the_rest():
    first = Path("runs/bench.mcap")
    assert [part_path(first, i).name for i in (0, 1, 12, 1000)] == [
        "bench.mcap",
        "bench.001.mcap",
        "bench.012.mcap",
        "bench.1000.mcap",
    ]


def test_parts_lists_what_is_left_once_retention_deleted_the_first_ones(tmp_path):
    first = tmp_path / "rec.mcap"
    for name in ("rec.002.mcap", "rec.003.mcap", "rec.0004.mcap", "rec.recovered.mcap", "other.001.mcap"):
        (tmp_path / name).write_bytes(b"")
    assert [p.name for p in parts(first)] == ["rec.002.mcap", "rec.003.mcap"]
    first.write_bytes(b"")
    assert [p.name for p in parts(first)] == ["rec.mcap", "rec.002.mcap", "rec.003.mcap"]

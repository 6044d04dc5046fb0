"""A recording says whether it is complete, still being written, or was cut short by a kill."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from cli.main import app
from common.messages import Header, ObservedState
from common.recording import McapLog
from common.recording.writing import being_written, state_of
from common.topics import OBSERVED

runner = CliRunner()


def _observed(seq: int) -> ObservedState:
    return ObservedState(header=Header(robot="sim", seq=seq, stamp_ns=seq))


def _written(log: McapLog, n: int) -> None:
    for seq in range(n):
        log.write(OBSERVED.key("sim"), _observed(seq), seq + 1)
    log.flush()


def test_an_open_recording_is_being_written_until_it_is_closed(tmp_path):
    log = McapLog(tmp_path / "rec.mcap")
    _written(log, 5)
    assert being_written(log.path) and state_of(log.path) == "being written"
    log.close()
    assert not being_written(log.path) and state_of(log.path) == "complete"


def test_a_copy_of_what_a_killed_writer_left_is_cut_short(tmp_path):
    with McapLog(tmp_path / "rec.mcap") as log:
        _written(log, 50)
        flushed = log.path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(flushed)  # what a SIGKILL after the flush leaves: no summary, no writer
    assert state_of(cut) == "cut short"


def test_a_rotated_recordings_earlier_part_is_complete_while_the_current_one_is_written(tmp_path):
    with McapLog(tmp_path / "rec.mcap") as log:
        _written(log, 3)
        current = log.rotate()
        _written(log, 3)
        assert (state_of(tmp_path / "rec.mcap"), state_of(current)) == ("complete", "being written")


def test_recording_info_tells_a_file_being_written_from_one_cut_short(tmp_path):
    log = McapLog(tmp_path / "rec.mcap")
    _written(log, 5)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log.path.read_bytes())
    live = runner.invoke(app, ["recording", "info", str(log.path)])
    dead = runner.invoke(app, ["recording", "info", str(cut)])
    log.close()
    assert "being written" in live.output and "killed" not in live.output
    assert "cut short: its recorder was killed" in dead.output and "rtamp log recover" in dead.output


def test_recording_list_finds_recordings_in_every_folder_below(tmp_path):
    below = ("recordings", "scenarios/recordings", "campaign/x/stacks/w0/recordings")
    folders = [tmp_path / folder for folder in below]
    for folder in folders:
        folder.mkdir(parents=True)
        with McapLog(folder / "rec.mcap") as log:
            _written(log, 1)
    done = runner.invoke(app, ["recording", "list", str(tmp_path)], env={"COLUMNS": "80"})
    assert done.exit_code == 0, done.output
    lines = done.output.splitlines()
    for folder in folders:
        assert any(line.endswith(f"{folder}/rec.mcap") and "complete" in line for line in lines), lines
    assert "3 recordings under" in done.output


def test_a_recording_list_of_a_folder_without_any_says_so(tmp_path: Path):
    done = runner.invoke(app, ["recording", "list", str(tmp_path)])
    assert done.exit_code == 0 and f"no recordings under {tmp_path}" in done.output


def test_a_file_that_is_empty_or_not_mcap_says_so(tmp_path):
    (tmp_path / "empty.mcap").write_bytes(b"")
    (tmp_path / "text.mcap").write_bytes(b"not a recording\n")
    assert (state_of(tmp_path / "empty.mcap"), state_of(tmp_path / "text.mcap")) == ("empty", "not MCAP")

"""``rtamp record``, ``rtamp replay``, ``rtamp recording info|list``, ``rtamp log recover``: MCAP logs."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Annotated

import typer

from cli import access
from cli.access import OBSERVER, REPLAY
from cli.console import USAGE, Table, fail, out
from cli.options import DEFAULT_ROUTER, Robot, Router, join, require_router, writable_file
from common.recording import Recording, RecordingError, replay, topic_filter
from common.recording.errors import NotARecording
from common.recording.recover import recover, recovered_path
from common.recording.replay import DEFAULT_EXCLUDE
from common.recording.writing import being_written, state_of
from common.runtime import main_for
from services.recorder.service import RecorderService, default_directory

__all__ = ["register"]

recording_app = typer.Typer(help="Inspect recordings.", no_args_is_help=True)
log_app = typer.Typer(help="Repair recordings.", no_args_is_help=True)

File = Annotated[Path, typer.Argument(help="an MCAP file written by the recorder")]


def record(
    out: Annotated[str, typer.Option("--out", help="file name or path (default <robot>-<time>.mcap)")] = "",
    directory: Annotated[
        str, typer.Option(help="where recordings go [default: $RTAMP_RUN_DIR/recordings/record]")
    ] = "",
    live: Annotated[
        bool, typer.Option("--live", help="also serve the channels to Foxglove over WebSocket")
    ] = False,
    live_port: Annotated[int, typer.Option(help="port of the live server (on 127.0.0.1)")] = 8765,
    router: Router = DEFAULT_ROUTER,
    robot: Robot = "sim",
) -> None:
    """Record everything the robot publishes until Ctrl-C (the stack's recorder does this too).

    Its default folder is one of its own, below the stack's: the stack's recorder deletes its oldest
    recordings beyond its bounds, in its folder only."""
    require_router(router)
    folder = directory or str(Path(default_directory()) / "record")
    args = ["--router", router, "--robot", robot, "--set", f"directory={folder}"]
    if credential := access.credential_for(router, OBSERVER):  # reads as the observer: it sends nothing
        args += ["--set", f"bus.credential={credential}"]
    if out:
        args += ["--set", f"file={out}"]
    if live:
        args += ["--set", "live=true", "--set", f"live_port={live_port}"]
    raise typer.Exit(main_for(RecorderService, args))


def _open(path: Path) -> Recording:
    try:
        return Recording(path)
    except NotARecording as err:
        raise typer.BadParameter(str(err), param_hint="FILE") from None


def replay_cmd(
    path: File,
    topics: Annotated[
        list[str] | None,
        typer.Option("--topics", help="topic id globs to replay, e.g. 'twin/*,executor/*' (repeat)"),
    ] = None,
    rate: Annotated[float, typer.Option(min=0, help="time factor; 0 replays as fast as possible")] = 1.0,
    exclude: Annotated[
        list[str] | None,
        typer.Option(
            "--exclude", help=f"topic id glob to leave out (repeat) [default: {', '.join(DEFAULT_EXCLUDE)}]"
        ),
    ] = None,
    router: Router = DEFAULT_ROUTER,
    robot: Annotated[str, typer.Option("--robot", help="publish as this robot (default: as recorded)")] = "",
) -> None:
    """Re-publish a recording onto the bus with its original timing (or faster)."""
    rec = _open(path)
    stop = threading.Event()
    globs = [glob for t in topics or () for glob in t.split(",") if glob]
    select = topic_filter(globs, DEFAULT_EXCLUDE if exclude is None else exclude)
    _refuse_unless_for_replay(router)
    with join(router, robot or "replay", REPLAY) as bus:
        signal.signal(signal.SIGINT, lambda *_: stop.set())
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        sent = replay(bus, rec, rate=rate, select=select, robot=robot or None, stop=stop)
    if not sent and not stop.is_set():
        recorded = sorted({"/".join(r.key.split("/")[2:]) for r in rec.messages()})
        asked = f"--topics {','.join(globs)}" if globs else "the recording"
        why = f"no recorded topic matches {asked}; recorded: {', '.join(recorded) or 'none'}"
        raise fail(f"nothing replayed: {why}", USAGE)
    _print_counts("replayed", sent, rec)


def _refuse_unless_for_replay(router: str) -> None:
    """A stack's router drops what the replay identity publishes unless the stack was started for it:
    say so before sending into the void."""
    found = access.stack_of(router)
    if found is not None and not found[1].replay:
        raise fail(
            f"the stack at {router} was not started for replay, so its router drops what `rtamp replay` "
            "publishes; bring it up with `rtamp up --replay` (for replay and swap testing, never on a stack "
            "that drives a robot)"
        )


def _print_counts(title: str, counts: Counter[str], rec: Recording) -> None:
    table = Table("key", "messages", title=f"{title} {sum(counts.values())} messages from {rec.path}")
    for key, n in sorted(counts.items()):
        table.add_row(key, str(n))
    out.print(table)
    if rec.truncated:
        print(
            f"{rec.path} ends early (the recorder was killed); read up to the last flush. "
            f"`rtamp log recover {rec.path}` writes a complete copy.",
            file=sys.stderr,
        )


@recording_app.command("info")
def info(path: File) -> None:
    """Channels, message counts, duration and who recorded it."""
    rec = _open(path)
    counts: Counter[str] = Counter()
    types: dict[str, str] = {}
    first = last = 0
    for msg in rec.messages():
        counts[msg.key] += 1
        types[msg.key] = msg.type_name
        first, last = first or msg.log_time_ns, msg.log_time_ns
    table = Table("key", "type", "messages", title=f"{rec.path}: {(last - first) / 1e9:.1f} s")
    for key, n in sorted(counts.items()):
        table.add_row(key, types[key], str(n))
    out.print(table)
    for name, value in sorted(rec.metadata.items()):
        print(f"{name}: {value}")
    if rec.truncated and being_written(rec.path):
        print("being written: a recorder is still writing it; this is what it had flushed so far")
    elif rec.truncated:
        print("cut short: its recorder was killed; everything up to its last flush is here")
        print(f"`rtamp log recover {rec.path}` writes a complete copy Foxglove can seek in")


@recording_app.command("list")
def list_recordings(
    directory: Annotated[
        Path | None,
        typer.Argument(help="where to look, folders below included [default: $RTAMP_RUN_DIR or runs]"),
    ] = None,
) -> None:
    """Every recording under a directory (stacks', scenarios', campaigns', demos'), newest first: when it
    was last written, its size, whether it is complete, and its path."""
    directory = directory or Path(os.environ.get("RTAMP_RUN_DIR", "runs"))
    if not directory.is_dir():
        raise fail(f"{directory} is not a directory; `rtamp recording list DIR` looks under DIR", USAGE)
    found = sorted(filter(None, map(_listed, directory.rglob("*.mcap"))), reverse=True)
    if not found:
        print(f"no recordings under {directory}")
        return
    for mtime, size, state, path in found:
        when = time.strftime("%Y-%m-%d %H:%M", time.localtime(mtime))
        print(f"{when}  {size / 2**20:8.2f} MiB  {state:13}  {path}")
    print(f"{len(found)} recording{'s' if len(found) != 1 else ''} under {directory}")


def _listed(path: Path) -> tuple[float, int, str, Path] | None:
    """When a file was last written, its size, its state, itself; None if it went meanwhile (a stack's
    retention deletes its oldest while the list is made)."""
    try:
        info = path.stat()
        return info.st_mtime, info.st_size, state_of(path), path
    except FileNotFoundError:
        return None


@log_app.command("recover")
def recover_cmd(
    path: File,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="where to write [default: FILE.recovered.mcap]")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="overwrite the output if it exists")] = False,
) -> None:
    """Write a complete copy of a recording a killed recorder left without its summary."""
    target = writable_file(out or recovered_path(path), "--out")
    if target.exists() and not force:
        raise typer.BadParameter(f"{target} exists; --force overwrites it", param_hint="--out")
    try:
        got = recover(path, target, overwrite=force)
    except RecordingError as err:
        raise typer.BadParameter(str(err), param_hint="FILE") from None
    cut = "it ended early (cut after the last complete record)" if got.truncated else "it was complete"
    print(f"recovered {target} from {path}; {cut}")
    print(
        f"{got.messages} messages, {got.channels} channels, {got.schemas} schemas, "
        f"{got.metadata} metadata, {got.attachments} attachments"
    )


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.command()(record)
    app.command("replay")(replay_cmd)
    app.add_typer(recording_app, name="recording")
    app.add_typer(log_app, name="log")

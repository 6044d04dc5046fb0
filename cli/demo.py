"""``rtamp demo``: the main job a newcomer runs first.

For now it shows the foundation end to end: the whole stack comes up under the
supervisor on a private router, the recorder logs a few seconds of traffic,
``status`` shows every process alive, the stack goes down, and the MCAP it left
is summarised. The end-to-end scenarios issue turns this into a paper scenario.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from cli import recording, stack, watchdog
from cli.console import fail, out
from cli.graph import DEFAULT_GRAPH
from cli.options import writable_dir
from common.procs import free_port

__all__ = ["register"]


def newest_recording(run_dir: Path) -> Path | None:
    files = sorted((run_dir / "recordings").glob("*.mcap"), key=lambda p: p.stat().st_mtime)
    return files[-1] if files else None


def _down(run_dir: Path) -> None:
    out.rule("rtamp down")
    stack.down(run_dir=run_dir)


def demo(
    run_dir: Annotated[
        Path, typer.Option("--run-dir", callback=writable_dir, help="where the stack and its recording go")
    ] = Path("runs/demo"),
    seconds: Annotated[float, typer.Option(help="how long to record")] = 3.0,
    router: Annotated[
        str, typer.Option("--router", help="router endpoint (default: a free local port)")
    ] = "",
    robot: Annotated[str, typer.Option("--robot", help="robot name")] = "sim",
) -> None:
    """Bring the stack up, record a few seconds, show status and the MCAP, bring it down."""
    router = router or f"tcp/127.0.0.1:{free_port()}"
    out.rule("rtamp up")
    stack.up(router=router, robot=robot, run_dir=run_dir, graph=DEFAULT_GRAPH, swap=[], scene=None)
    with watchdog.watched(run_dir, lambda: _down(run_dir)):  # down even should this be killed
        out.print(f"recording for {seconds:g} s ...")
        time.sleep(seconds)
        out.rule("rtamp status")
        stack.status(as_json=False, run_dir=run_dir)
    path = newest_recording(run_dir)
    if path is None:
        raise fail(f"no recording was written in {run_dir / 'recordings'}")
    out.rule("the recording")
    recording.info(path)
    out.print(f"\nMCAP: {path.resolve()}  (open it in Foxglove, or `rtamp replay {path}`)")


def register(app: typer.Typer) -> None:
    app.command()(demo)

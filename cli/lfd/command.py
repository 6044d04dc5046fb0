"""``rtamp lfd run``: learn the demonstrated pick-and-place and run it, as DMP-controlled actions, on a stack.

The demonstrations (``rtamp detector demos``) are segmented by the Action Model of the detector's model
directory (``rtamp detector train``), or with ``--segments true`` by the true segments their manifest
keeps (for debugging, and for tests without a trained model); one DMP per action is learned
(:mod:`services.detector.lfd`). A stack comes up as ``rtamp run`` brings one (twin in lockstep on the
scene and seed, executor open loop: the DMP plan is not the planner's to adapt, recorder on, the
detector judging with ``--model``'s models), or the running one at ``--router`` is used (its detector
keeps the model it was started with); the twin is reset, the bottle and the coaster moved to a new
placement (:func:`cli.lfd.trials.new_task`), the plan made from what is observed then and published as the
planner publishes plans; the executor runs it. What is shown: the learned sequence, per action its DMP
fit error and the detector's verdict (when a detector judges it), the outcome and the log.

Exit status: 0 the bottle ended on the coaster, 1 it did not, 2 an option, the demonstrations or the
model refused, 3 the stack did not come up or answer.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from cli.console import NO_STACK, fail, refuse
from cli.options import writable_dir
from common.errors import BusError, RtampError
from services.detector.paths import DEFAULT_DEMOS, MODEL_DIR

__all__ = ["lfd_app", "register"]

DEFAULT_RUN_DIR = Path("runs/lfd")
VERDICTS = ("ignore", "wait")

lfd_app = typer.Typer(help="Learning from demonstration: DMP-controlled actions.", no_args_is_help=True)


@lfd_app.command("run")
def run(
    model: Annotated[
        Path, typer.Option(help="the detector's model directory (its Action Model; the stack's detector)")
    ] = MODEL_DIR,
    demos: Annotated[Path, typer.Option(help="the demonstrations' directory")] = DEFAULT_DEMOS,
    scene: Annotated[
        str, typer.Option(help="the scene (the demonstrations' pick-and-place: coaster)")
    ] = "coaster",
    seed: Annotated[int, typer.Option(min=0, help="the new placement's seed")] = 0,
    segments: Annotated[
        str, typer.Option(help="model (the Action Model's) or true (the manifest's)")
    ] = "model",
    router: Annotated[str, typer.Option("--router", help="use the stack running on this router")] = "",
    robot: Annotated[str, typer.Option("--robot", help="robot name")] = "sim",
    run_dir: Annotated[
        Path, typer.Option("--run-dir", callback=writable_dir, help="where the stack and log go")
    ] = DEFAULT_RUN_DIR,
    verdicts: Annotated[
        str, typer.Option(help="ignore, or wait: the executor waits for each verdict")
    ] = "ignore",
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object instead of tables")] = False,
) -> None:
    """Learn the demonstrated task (one DMP per action) and run it for a new placement on a stack."""
    if segments not in ("model", "true"):
        raise refuse(f"--segments must be model or true; got {segments!r}")
    if verdicts not in VERDICTS:
        raise refuse(f"--verdicts must be {' or '.join(VERDICTS)}; got {verdicts!r}")
    if scene != "coaster":
        raise refuse(f"--scene {scene!r}: the demonstrations are pick-and-places in the coaster scene")
    from cli.lfd.session import learned_from, run_lfd, show, summary_of

    try:
        learned = learned_from(demos, segments=segments, model=model)
    except RtampError as error:
        raise refuse(str(error)) from None
    log = (
        run_dir / "recordings" / f"lfd-seed{seed}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}.mcap"
    ).resolve()
    try:
        result = run_lfd(learned, seed, router, robot, run_dir, log, verdicts, model)
    except (BusError, RtampError) as error:
        raise fail(str(error), NO_STACK) from None
    summary = summary_of(learned, result, log)
    if as_json:
        sys.stdout.write(json.dumps(summary) + "\n")
    else:
        show(summary)
    if not summary["success"]:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.add_typer(lfd_app, name="lfd")

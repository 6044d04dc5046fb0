"""What ``rtamp lfd run`` does once its options are checked: learn the demonstrated task, bring up or
join a stack, publish the DMP plan, follow it to its outcome, and show it.

Kept apart from :mod:`cli.lfd.command` so the command line starts without importing torch and the
planner.
"""

from __future__ import annotations

import functools
import queue
import time
from pathlib import Path
from typing import Any

from cli.access import OPERATOR
from cli.console import Table, err, out, print_error
from cli.detector.collect.store import load_demos
from cli.lfd.episode import LfdEpisode
from cli.lfd.trials import new_task
from cli.options import join
from cli.run import lockstep_settings, own_stack, publish_all, recording
from common.bus import Bus
from common.errors import RtampError
from common.robot import Kinematics, load_robot
from common.topics import (
    COMMAND_RESULT,
    EPISODE,
    INJECTION,
    INJECTION_RESULT,
    OBSERVED,
    OPERATOR_PLAN,
    OUTCOME,
    PLAN_EVENT,
    VERDICT,
    WORLD,
)
from services.detector.bundle import load_bundle
from services.detector.lfd import LearnedTask, action_ids, learn_demos
from services.detector.paths import MODEL_DIR

__all__ = ["learned_from", "run_lfd", "show", "summary_of"]

INPUTS = (OBSERVED, WORLD, OUTCOME, COMMAND_RESULT, INJECTION_RESULT, PLAN_EVENT, VERDICT)
OUTPUTS = (EPISODE, INJECTION, OPERATOR_PLAN)
"""The learned plan goes to the executor as the operator's (``operator/plan``), not the planner's."""
STALL_S = 30.0
"""Wall seconds without an answer (or an observed state while the plan runs) before giving up."""
VERDICT_SETTINGS = {"ignore": [], "wait": ["verdicts=wait"]}
"""The executor's settings per ``--verdicts``: ``wait`` is the executor's option to wait for each
action's final verdict and stop the task on a negative one."""


def learned_from(demos_dir: Path, *, segments: str = "model", model: Path = MODEL_DIR) -> LearnedTask:
    """The task learned from the demonstrations in ``demos_dir``, segmented as ``segments`` says
    (``model``: the Action Model in ``model``; ``true``: the manifest's). A missing directory or model is
    an error naming the command that makes it."""
    if not Path(demos_dir).is_dir():
        raise RtampError(f"{demos_dir}: no demonstrations there; record them with `rtamp detector demos`")
    demos = load_demos(Path(demos_dir))
    return learn_demos(demos, load_bundle(model) if segments == "model" else None)


def _drive(bus: Bus, episode: LfdEpisode, timeout_s: float) -> None:
    """Feed ``episode`` the stack's messages until it is done (or the stack stalls)."""
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    subs = [bus.subscribe(t, inbox.put) for t in INPUTS]
    pubs = {t.type: bus.publisher(t) for t in OUTPUTS}
    publish = functools.partial(publish_all, pubs)
    began = last = time.monotonic()
    try:
        publish(episode.start())
        while not episode.done:
            now = time.monotonic()
            if now - last > STALL_S or now - began > timeout_s:
                episode.give_up(f"the stack stopped answering (in {episode.phase}) within {now - last:.0f} s")
                return
            try:
                msg = inbox.get(timeout=0.2)
            except queue.Empty:
                continue
            last = time.monotonic()
            publish(episode.handle(msg))
    finally:
        for sub in subs:
            sub.undeclare()
        for pub in pubs.values():
            pub.undeclare()


def run_lfd(
    learned: LearnedTask,
    seed: int,
    router: str,
    robot: str,
    run_dir: Path,
    log: Path,
    verdicts: str,
    model: Path = MODEL_DIR,
) -> dict[str, Any]:
    """Run ``learned`` for placement ``seed`` on the stack at ``router``, or on one of its own whose
    detector judges with the models in ``model``; the episode's result."""
    task = new_task(seed, 0)
    episode = LfdEpisode(learned, task, Kinematics(load_robot(learned.robot)), robot=robot)
    if router:
        err.print(f"note: the detector at {router} judges with the model it was started with, not --model")
        with join(router, robot, OPERATOR, run_dir=run_dir) as bus, recording(bus, log):
            _drive(bus, episode, 600.0)
        return episode.result()
    settings = {
        **lockstep_settings(task.scene, task.seed, log.name),
        "executor": ["mode=open_loop", *VERDICT_SETTINGS[verdicts]],
        "detector": [f"model_dir={model.resolve()}"],
    }
    with (
        own_stack(run_dir, robot, settings, quiet=True) as own,
        join(own, robot, OPERATOR, run_dir=run_dir) as bus,
    ):
        _drive(bus, episode, 600.0)
    return episode.result()


def summary_of(learned: LearnedTask, result: dict[str, Any], log: Path) -> dict[str, Any]:
    """The JSON of a run: the learned sequence, each action's fit and verdicts, the run's result."""
    actions = []
    for action, action_id in zip(learned.actions, action_ids(learned), strict=True):
        verdicts = [
            v for v in result["verdicts"] if (v["action_id"], v["label"]) == (action_id, action.label)
        ]
        actions.append(
            {
                "label": action.label,
                "arm": action.arm,
                "fit_rad": action.fit_rad,
                "phases": len(action.phases),
                "demos": min(p.demos for p in action.phases),
                "verdict": verdicts[-1] if verdicts else None,
            }
        )
    return {
        "sequence": learned.sequence,
        "demos": learned.demos,
        "used": learned.used,
        "actions": actions,
        **result,
        "log": str(log) if log.is_file() else "",
    }


def show(summary: dict[str, Any]) -> None:
    """The table of ``rtamp lfd run``: each learned action's fit and verdict, then the run."""
    ok = "success" if summary["success"] else "failure"
    title = f"lfd: {' -> '.join(summary['sequence'])} ({summary['used']} of {summary['demos']} demos): {ok}"
    table = Table(
        "action", "arm", "DMP fit (mrad RMS)", "demos", "verdict", title=title, title_justify="left"
    )
    for a in summary["actions"]:
        v = a["verdict"]
        judged = "-" if v is None else "unavailable" if not v["available"] else f"success {v['success']:.2f}"
        table.add_row(a["label"], a["arm"], f"{a['fit_rad'] * 1e3:.1f}", str(a["demos"]), judged)
    out.print(table)
    measures = ", ".join(f"{k} {v:g}" for k, v in summary["outcome"].items())
    out.print(f"outcome: {measures or '-'}")
    plan = summary["plan"]
    why = f" ({plan['reason']})" if plan["reason"] else ""
    out.print(f"plan: {plan['end'] or '-'}{why} after {summary['sim_s']:.2f} s of sim time")
    for e in summary["errors"]:
        print_error(e)
    print(f"log: {summary['log'] or '-'}")

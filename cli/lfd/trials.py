"""A learned task's plan run in the twin in-process (:mod:`cli.loop`): one trial, and the success rate.

A trial is a new pick-and-place task drawn as the demonstrations' are (:func:`~cli.detector.collect.
tasks.demo_task`: the bottle and the coaster somewhere else before the right arm), from a generator
seeded apart from theirs, so the placements are new ones. The twin is reset to it, the objects moved
and settled, the plan of DMP-controlled actions made from what is observed then (with the twin's
observation noise, its free motion checked against the planner's collision model) and run open loop, as
the executor runs it; the scene's own criterion judges it
(the bottle standing on the coaster).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from cli.detector.collect.tasks import Task, demo_task, staged
from cli.lfd.scene import scene_check
from cli.loop import ROBOT, Loop
from common.messages import Header, PlanEvent
from common.robot import Kinematics, load_robot
from services.detector.lfd import LearnedTask, LfdError, plan_for
from services.executor.runner import Runner, RunnerConfig
from services.twin.sim import Sim

__all__ = ["STREAM", "SuccessRate", "Trial", "lfd_success_rate", "new_task", "run_trial"]

STREAM = 8
"""Trial ``i`` of seed ``s`` draws from ``default_rng([STREAM, s, i])``: never a demonstration's stream
(``[seed, index]``), so its placement is one the demonstrations did not show."""


class Trial(NamedTuple):
    """One run: whether the scene's criterion holds, its measures, how the plan ended, the sim time it
    took (s), and why no plan was made (``""``: one was)."""

    success: bool
    measures: dict[str, float]
    plan_end: str
    sim_s: float
    error: str = ""


class SuccessRate(NamedTuple):
    """``successes`` of ``n`` trials (``rate`` = their fraction), each trial's result in order."""

    n: int
    successes: int
    rate: float
    trials: list[Trial]


def new_task(seed: int, index: int) -> Task:
    """Trial ``index``'s task: a pick-and-place drawn as the demonstrations' are (module docstring)."""
    return demo_task(np.random.default_rng([STREAM, seed, index]))


def run_trial(
    learned: LearnedTask,
    task: Task,
    kinematics: Kinematics,
    *,
    sim: Sim | None = None,
    timeout_s: float = 40.0,
) -> Trial:
    """Plan ``learned`` for ``task`` from what the twin observes and run it (module docstring)."""
    sim = staged(task, sim)
    header = Header(robot=ROBOT, seq=0, stamp_ns=sim.time_ns)
    observed = sim.observe(header)
    collides = scene_check(observed, sim.world(header), kinematics)
    try:
        plan = plan_for(learned, observed, kinematics, plan_id="lfd", header=header, collides=collides)
    except LfdError as error:
        outcome = sim.outcome(header, final=True)
        return Trial(False, dict(outcome.measures), "not planned", 0.0, str(error))
    loop = Loop(sim, Runner(RunnerConfig(mode="open_loop"), kinematics))
    start = sim.time_ns
    ended: PlanEvent | None = loop.run_plan(plan, timeout_s=timeout_s)
    outcome = loop.outcome()
    return Trial(
        outcome.success,
        dict(outcome.measures),
        ended.event if ended is not None else "timeout",
        (sim.time_ns - start) * 1e-9,
    )


def lfd_success_rate(
    learned: LearnedTask, n: int, seed: int = 0, *, kinematics: Kinematics | None = None
) -> SuccessRate:
    """The success rate of the DMP-executed plan over ``n`` new tasks (trials ``0 .. n-1`` of ``seed``)."""
    if n < 1:
        raise LfdError(f"the success rate needs n >= 1 trials; got {n}")
    kinematics = kinematics or Kinematics(load_robot(learned.robot))
    sim: Sim | None = None
    trials = []
    for index in range(n):
        task = new_task(seed, index)
        sim = sim or Sim(task.scene, task.seed)
        trials.append(run_trial(learned, task, kinematics, sim=sim))
    successes = sum(t.success for t in trials)
    return SuccessRate(n, successes, successes / n, trials)

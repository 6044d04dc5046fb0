"""Pick-and-place demonstrations: a handful of trajectories with natural variation, without labels.

The second seed learns its task from five demonstrations, which its Action Model segments into
<move, pick, transport, place>. Ours are played by the executor in the twin (there is no person to
demonstrate): the bottle and the coaster stand somewhere else each time (:func:`~.tasks.demo_task`),
each action runs at its own speed (its trajectories stretched in time by a factor drawn from
``config.speed``) and the robot stands still for a drawn time before it starts. What is stored is the
state vectors alone; the true segments stay in the manifest, for judging a segmentation.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from cli.detector.collect.config import DemoConfig
from cli.detector.collect.episode import Episode, Recorder, Timing
from cli.detector.collect.store import FORMAT, VERSION, write_demos
from cli.detector.collect.tasks import ATTEMPTS, demo_task
from common.messages import Plan, Step, TrajectoryPoint
from services.detector.errors import DatasetError
from services.detector.features import features_for
from services.detector.labels import label_map
from services.planner.errors import PlannerError
from services.planner.hybrid import HybridPlanner

__all__ = ["record_demos", "retimed"]


def retimed(plan: Plan, factors: list[float]) -> Plan:
    """``plan`` with action ``i``'s steps taking ``factors[i]`` times as long (velocities scaled back)."""
    if len(factors) != len(plan.actions):
        raise DatasetError(f"{len(factors)} speed factors for {len(plan.actions)} actions")
    actions = [
        msgspec.structs.replace(action, steps=[_stretched(step, f) for step in action.steps])
        for action, f in zip(plan.actions, factors, strict=True)
    ]
    return msgspec.structs.replace(plan, actions=actions)


def _stretched(step: Step, factor: float) -> Step:
    trajectory = step.trajectory
    if trajectory is not None:
        points = [
            TrajectoryPoint(round(p.t_ns * factor), p.positions, [v / factor for v in p.velocities])
            for p in trajectory.points
        ]
        trajectory = msgspec.structs.replace(trajectory, points=points)
    return msgspec.structs.replace(step, trajectory=trajectory, duration_ns=round(step.duration_ns * factor))


def _demo(recorder: Recorder, config: DemoConfig, index: int) -> Episode:
    rng = np.random.default_rng([config.seed, index])
    for _ in range(ATTEMPTS):
        task = demo_task(rng)
        try:
            plan = recorder.prepare(task, plan_id=f"demo-{index}")
            break
        except PlannerError:
            continue
    else:
        raise DatasetError(f"demo {index}: no placement of {ATTEMPTS} draws could be planned")
    factors = [float(f) for f in rng.uniform(*config.speed, len(plan.actions))]
    timing = Timing(lead_s=float(rng.uniform(*config.lead_s)), settle_s=config.settle_s)
    episode = recorder.record(retimed(plan, factors), timing=timing)
    meta = {
        "index": index,
        "scene": task.scene,
        "seed": task.seed,
        "moves": msgspec.to_builtins(task.moves),
        "speed": factors,
        "lead_s": timing.lead_s,
        **episode.meta,
    }
    return episode._replace(meta=meta)


def record_demos(
    config: DemoConfig,
    out: Path,
    *,
    on_demo: Callable[[int, Episode], None] | None = None,
    planner: HybridPlanner | None = None,
) -> dict[str, Any]:
    """Record ``config.n`` demonstrations into directory ``out`` (existing, empty); their manifest."""
    started = time.monotonic()
    recorder = Recorder(planner or HybridPlanner(config.robot), noise=config.noise)
    demos = []
    for index in range(config.n):
        demos.append(_demo(recorder, config, index))
        if on_demo is not None:
            on_demo(index, demos[-1])
    manifest = {
        "format": FORMAT,
        "version": VERSION,
        "kind": "demos",
        "robot": config.robot,
        "rate_hz": 100,
        "features": list(features_for(config.robot).names),
        "labels": list(label_map().labels),
        "config": msgspec.to_builtins(config),
        "timing": {"wall_s": round(time.monotonic() - started, 1)},
    }
    return write_demos(out, demos, manifest)

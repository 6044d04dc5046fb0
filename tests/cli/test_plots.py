"""The Fig. 4 plots read a run's MCAP: observed against expected object points, the initial and updated
targets, and for the plug the commanded minus executed x with the release; they are written as PNG."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from cli import plots
from cli.scenario import find, load
from common.messages import (
    Action,
    ExpectedState,
    Fact,
    Header,
    InHand,
    ObservedState,
    Plan,
    PlanEvent,
    PlanUpdate,
    Pose,
    Step,
    StepEvent,
    Vec3,
)
from common.recording import McapLog
from common.topics import EXPECTED, OBSERVED, PLAN, PLAN_EVENT, PLAN_UPDATE, STEP_EVENT

MS = 1_000_000
PNG = b"\x89PNG\r\n\x1a\n"


def _h(t_ms: int) -> Header:
    return Header("sim", 0, t_ms * MS)


def _at(x: float, y: float = 0.0, z: float = 0.0) -> Pose:
    return Pose(position=Vec3(x, y, z))


def _write(path, messages) -> None:
    keys = {Plan: PLAN, PlanUpdate: PLAN_UPDATE, PlanEvent: PLAN_EVENT, StepEvent: STEP_EVENT}
    keys |= {ObservedState: OBSERVED, ExpectedState: EXPECTED}
    with McapLog(path) as log:
        for i, msg in enumerate(messages):
            log.write(keys[type(msg)].key("sim"), msg, 1_700_000_000_000_000_000 + i * MS)


def _plug_run() -> list[msgspec.Struct]:
    pull = Step("a1.pull", "pull", arm="right", monitors=["disconnect"], may_end_early=True)
    plan = Plan(_h(0), "p", 0, [], [Action("a1", "pull", steps=[pull])])
    messages = [ObservedState(_h(900)), plan, PlanEvent(_h(1000), "p", 0, "accepted")]
    for k in range(10):
        t = 1000 + 10 * k
        connected = [Fact("connected", ("plug", "socket"))] if k < 6 else []
        executed = 0.40 - 0.001 * k if k < 6 else 0.40 - 0.001 * k - 0.004
        messages.append(ObservedState(_h(t), end_effectors={"right": _at(executed)}, facts=connected))
        messages.append(ExpectedState(_h(t), plan_id="p", commanded_ee={"right": _at(0.40 - 0.002 * k)}))
    messages.append(StepEvent(_h(1100), "p", 0, "a1", "a1.pull", "finished", "ended early: step.complete"))
    return messages


def test_the_plug_trace_has_commanded_minus_executed_x_the_release_and_the_pulls_end(tmp_path):
    log = tmp_path / "plug.mcap"
    _write(log, _plug_run())
    trace = plots.read_trace(log, load(find("plug")))
    assert trace.dx_t == pytest.approx([0.01 * k for k in range(10)])
    expected = [-0.001 * k if k < 6 else -0.001 * k + 0.004 for k in range(10)]
    assert trace.dx == pytest.approx(expected)
    assert trace.release_s == pytest.approx(0.06)
    assert trace.pull_end_s == pytest.approx(0.10)
    (png,) = plots.plot_runs([("reactive", log)], load(find("plug")), tmp_path / "plug")
    assert png == tmp_path / "plug-dx.png" and png.read_bytes().startswith(PNG)


def _coaster_run() -> list[msgspec.Struct]:
    place = Step("a1.lower", "lower", arm="right", expected_objects={"bottle": _at(0.34, -0.05, -0.23)})
    plan = Plan(_h(0), "p", 0, [], [Action("a1", "place", steps=[place])])
    moved = msgspec.structs.replace(place, expected_objects={"bottle": _at(0.34, 0.00, -0.23)})
    update = PlanUpdate(
        _h(0), "r", "geom.adapt", "p", 0, 1, "a1", "a1.lower", [Action("a1", "place", steps=[moved])]
    )
    hand = InHand("right", _at(0.0, 0.0, -0.05))
    messages = [plan, PlanEvent(_h(0), "p", 0, "accepted")]
    for k in range(6):
        t, revision = 10 * k, 0 if k < 3 else 1
        if k == 3:
            messages.append(update)
        messages.append(ObservedState(_h(t), objects={"bottle": _at(0.30 + 0.01 * k, 0.0, 0.0)}))
        ee = {"right": _at(0.30 + 0.01 * k, 0.0, 0.10)}
        messages.append(
            ExpectedState(_h(t), plan_id="p", revision=revision, in_hand={"bottle": hand}, commanded_ee=ee)
        )
    return messages


def test_the_object_trace_has_the_observed_point_the_expected_one_in_the_hand_and_both_targets(tmp_path):
    log = tmp_path / "coaster.mcap"
    _write(log, _coaster_run())
    loaded = load(find("coaster"))
    trace = plots.read_trace(log, loaded)
    bottom = -0.10  # the scenario plots the bottle's bottom centre: 0.10 m below its centre
    observed = [[0.30 + 0.01 * k, 0, bottom] for k in range(6)]
    np.testing.assert_allclose(np.array(trace.observed), observed, atol=1e-12)
    in_hand = [[0.30 + 0.01 * k, 0, 0.05 + bottom] for k in range(6)]
    np.testing.assert_allclose(np.array(trace.expected), in_hand, atol=1e-12)
    assert trace.revision == [0, 0, 0, 1, 1, 1]
    assert trace.targets[0].tolist() == pytest.approx([0.34, -0.05, -0.23 + bottom])
    assert trace.targets[1].tolist() == pytest.approx([0.34, 0.0, -0.23 + bottom])
    (png,) = plots.plot_runs([("open_loop", log), ("reactive", log)], loaded, tmp_path / "coaster")
    assert png.name == "coaster-trajectory.png" and png.read_bytes().startswith(PNG)

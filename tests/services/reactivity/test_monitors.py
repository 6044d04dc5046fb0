"""Monitoring functions, each over a batch of instances, and the registry users extend."""

from __future__ import annotations

import math
import textwrap

import msgspec
import numpy as np
import pytest

from common.messages import DetectorVerdict, Fact, ObservedState, Pose, Quat, Vec3
from services.reactivity import monitors
from services.reactivity.conditions import parse
from services.reactivity.facts import ViewCache
from services.reactivity.instances import ground
from services.reactivity.monitors import (
    FactMonitor,
    LearnedFailure,
    MonitorFunction,
    PoseDeviation,
    SignalDrop,
    StateError,
)
from services.reactivity.snapshot import Snapshot, TableCache
from tests.services.reactivity.builders import expected, header, observed

YAW_90 = Quat(math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))


def snapshot(obs: ObservedState, exp=None, verdicts=None) -> Snapshot:
    exp = exp or expected()
    return Snapshot(obs, exp, ViewCache().views(obs, exp), verdicts or {}, TableCache())


def measure(function: type[MonitorFunction], states: list[tuple[str, dict]], snap: Snapshot, **params: float):
    fn = function()
    grounded = [ground(parse(text).literals, binding) for text, binding in states]
    defaults = {k: p.default for k, p in function.parameters().items() if p.default is not None}
    columns = {k: np.full(len(states), v) for k, v in {**defaults, **params}.items()}
    memory = np.full(len(states), function.memory_start)
    prepared = fn.prepare(grounded)
    return fn, prepared, fn.measure(prepared, snap, columns, memory), memory


HELD = ("in_hand(?o, ?h)", {"o": "container", "h": "right"})
PLUG = {"h": "right", "p": "plug", "s": "socket"}


def test_pose_deviation_compares_an_object_in_hand_in_the_hands_frame():
    rotated = observed(0).end_effectors["right"]
    obs = ObservedState(
        header=header(0),
        objects={"container": Pose(position=Vec3(0.3, 0.0, 0.15), orientation=YAW_90)},
        end_effectors={"right": Pose(position=rotated.position, orientation=YAW_90)},
    )
    _, _, m, _ = measure(PoseDeviation, [HELD], snapshot(obs), position_m=0.01)
    assert m.value[0] == pytest.approx(0.0, abs=1e-9)
    assert not m.violated[0]


def test_pose_deviation_triggers_on_position_or_orientation_and_reports_both_poses():
    obs = observed(0, container_dx=0.02, target_dx=0.001)
    states = [HELD, ("object_pose(?o)", {"o": "target"})]
    fn, prepared, m, _ = measure(PoseDeviation, states, snapshot(obs), position_m=0.01)
    assert m.value == pytest.approx([0.02, 0.001])
    assert m.violated.tolist() == [True, False]
    ctx = fn.context(prepared, snapshot(obs), 0)
    assert ctx.offsets["container"].position.x == pytest.approx(0.02)
    assert ctx.observed["container"].position.x == pytest.approx(0.32)  # world frame
    assert (ctx.expected["container"].position.x, ctx.expected["container"].position.z) == pytest.approx(
        (0.3, 0.15)
    )


def test_pose_deviation_counts_as_clear_only_below_the_release_ratio():
    _, _, m, _ = measure(PoseDeviation, [HELD], snapshot(observed(0, container_dx=0.009)), position_m=0.01)
    assert not m.violated[0] and not m.clear[0]
    _, _, m, _ = measure(PoseDeviation, [HELD], snapshot(observed(0, container_dx=0.007)), position_m=0.01)
    assert m.clear[0]


def test_pose_deviation_orientation_tolerance():
    obs = observed(0)
    turned = ObservedState(
        header=obs.header,
        objects={**obs.objects, "target": Pose(position=obs.objects["target"].position, orientation=YAW_90)},
        end_effectors=obs.end_effectors,
    )
    states = [("object_pose(?o)", {"o": "target"})]
    _, _, m, _ = measure(PoseDeviation, states, snapshot(turned), position_m=0.01, orientation_rad=1.0)
    assert m.violated[0]
    _, _, m, _ = measure(PoseDeviation, states, snapshot(turned), position_m=0.01, orientation_rad=2.0)
    assert not m.violated[0]


def test_pose_deviation_makes_no_decision_without_data():
    obs = ObservedState(header=header(0))
    _, _, m, _ = measure(PoseDeviation, [HELD], snapshot(obs), position_m=0.01)
    assert math.isnan(m.value[0]) and not m.violated[0] and not m.clear[0]


def test_pose_deviation_refuses_a_state_it_cannot_read():
    with pytest.raises(StateError, match=r"expected one of object_pose\(object\), in_hand\(object, hand\)"):
        PoseDeviation.check_state(parse("velocity(?o)"))


def test_fact_holds_or_not_on_the_observed_facts_and_the_estop():
    states = [("observed: not estop", {}), ("observed: connected(?p, socket)", {"p": "plug"})]
    obs = ObservedState(header=header(0), facts=[Fact("connected", ("plug", "socket"))])
    _, _, m, _ = measure(FactMonitor, states, snapshot(obs))
    assert m.violated.tolist() == [False, False]
    _, _, m, _ = measure(FactMonitor, states, snapshot(ObservedState(header=header(0), estop=True)))
    assert m.violated.tolist() == [True, True]


def _lagging(t: int, lag: float) -> ObservedState:
    return ObservedState(header=header(t), end_effectors={"right": Pose(position=Vec3(0.3 - lag, 0.0, 0.1))})


def test_signal_drop_fires_when_the_lag_falls_from_its_peak():
    exp = expected(commanded_ee={"right": Pose(position=Vec3(0.3, 0.0, 0.1))})
    fn = SignalDrop()
    prepared = fn.prepare([ground(parse("ee_lag(?h, x)").literals, {"h": "right"})])
    params = {
        "min_peak": np.array([0.01]),
        "drop_fraction": np.array([0.5]),
        "debounce_s": np.array([0.0]),
        "smooth_s": np.array([0.0]),
    }
    memory = np.array([SignalDrop.memory_start])
    verdicts = []
    for lag in (0.002, 0.008, 0.015, 0.02, 0.018, 0.012, 0.004):
        verdicts.append(
            bool(fn.measure(prepared, snapshot(_lagging(0, lag), exp), params, memory).violated[0])
        )
    assert verdicts == [False, False, False, False, False, False, True]
    assert memory[0, 0] == pytest.approx(0.02)


def test_signal_drop_smoothed_ignores_a_noise_spike_and_its_fall_but_not_a_lasting_rise_and_drop():
    exp = expected(commanded_ee={"right": Pose(position=Vec3(0.3, 0.0, 0.1))})
    fn = SignalDrop()
    prepared = fn.prepare([ground(parse("ee_lag(?h, x)").literals, {"h": "right"})])
    params = {
        "min_peak": np.array([0.004]),
        "drop_fraction": np.array([0.5]),
        "debounce_s": np.array([0.0]),
        "smooth_s": np.array([0.05]),
    }

    def fired(lags: list[float]) -> bool:
        memory = np.array([SignalDrop.memory_start])
        period = 10_000_000
        return any(
            fn.measure(prepared, snapshot(_lagging(k * period, lag), exp), params, memory).violated[0]
            for k, lag in enumerate(lags)
        )

    assert not fired([0.002] * 5 + [0.006] + [0.001] * 20), "one noisy sample is no peak"
    assert fired([0.002] * 5 + [0.008] * 30 + [0.001] * 20), "a lag that built up and fell is"


def test_signal_drop_counts_a_drop_only_while_the_conditions_after_its_signal_hold():
    exp = expected(commanded_ee={"right": Pose(position=Vec3(0.3, 0.0, 0.1))})
    state = ground(parse("ee_lag(?h, x) and observed: not connected(?p, ?s)").literals, PLUG)
    fn = SignalDrop()
    prepared = fn.prepare([state])
    params = {"min_peak": np.array([0.01]), "drop_fraction": np.array([0.5])}
    params |= {"debounce_s": np.array([0.0]), "smooth_s": np.array([0.0])}
    memory = np.array([SignalDrop.memory_start])
    seated = [Fact("connected", ("plug", "socket"))]

    def violated(lag: float, facts: list[Fact]) -> bool:
        obs = msgspec.structs.replace(_lagging(0, lag), facts=facts)
        return bool(fn.measure(prepared, snapshot(obs, exp), params, memory).violated[0])

    assert [violated(lag, seated) for lag in (0.004, 0.015, 0.02, 0.004)] == [False] * 4, "a slip"
    assert violated(0.004, []), "the same drop, the plug out"
    detail = fn.context(prepared, snapshot(_lagging(0, 0.004), exp), 0).detail
    assert detail == "ee_lag(right, x) dropped from its peak with observed: not connected(plug, socket)"


def test_conditions_may_follow_the_signal_of_signal_drop_only():
    SignalDrop.check_state(parse("ee_lag(?h) and observed: not connected(?p, ?s) and expected: step(pull)"))
    with pytest.raises(
        StateError, match=r"reads one state, one of ee_lag\(hand, \[axis\]\).*; conditions may"
    ):
        SignalDrop.check_state(parse("not ee_lag(?h)"))
    with pytest.raises(StateError, match="pose_deviation reads one state"):
        PoseDeviation.check_state(parse("in_hand(?o, ?h) and observed: not connected(?o, ?_s)"))


def test_signal_drop_axis_is_checked_at_load():
    with pytest.raises(StateError, match="the axis of ee_lag is one of x, y, z, norm"):
        SignalDrop.check_state(parse("ee_lag(?h, w)"))


def test_learned_failure_reads_the_verdict_of_the_running_action():
    exp = expected()
    verdict = DetectorVerdict(
        header=header(0), plan_id="p1", action_id="p1-a1", action_name="pour", success=0.2, failure=0.8
    )
    stale = DetectorVerdict(
        header=header(0), plan_id="old", action_id="p1-a1", action_name="pour", success=0.2, failure=0.8
    )
    states = [("verdict", {}), ("verdict(pick)", {})]
    _, _, m, _ = measure(
        LearnedFailure, states, snapshot(observed(0), exp, {"p1-a1": verdict}), threshold=0.7
    )
    assert m.violated.tolist() == [True, False]
    _, _, m, _ = measure(LearnedFailure, states, snapshot(observed(0), exp, {"p1-a1": stale}), threshold=0.7)
    assert m.violated.tolist() == [False, False]


def _pour_verdict(**fields) -> DetectorVerdict:
    base = {"plan_id": "p1", "action_id": "p1-a1", "action_name": "pour", "success": 0.1, "failure": 0.9}
    return DetectorVerdict(header=header(0), **{**base, **fields})


def test_learned_failure_reads_final_verdicts_and_labels_when_asked_and_skips_unavailable_ones():
    states = [
        ("verdict", {}),
        ("final_verdict", {}),
        ("verdict(pour, pour)", {}),
        ("final_verdict(pour, transport)", {}),
    ]
    readings = {
        "live pour": (_pour_verdict(final=False, label="pour"), [True, False, True, False]),
        "final transport": (_pour_verdict(label="transport"), [True, True, False, True]),
        "no model": (_pour_verdict(success=0.0, failure=0.0, available=False), [False] * 4),
    }
    for what, (verdict, violated) in readings.items():
        _, _, m, _ = measure(LearnedFailure, states, snapshot(observed(0), expected(), {"p1-a1": verdict}))
        assert m.violated.tolist() == violated, what
    assert np.isnan(m.value).all(), "an unavailable verdict is no decision"


def test_learned_failure_says_which_execution_the_detector_judged():
    fn, prepared, _, _ = measure(LearnedFailure, [("final_verdict", {})], snapshot(observed(0), expected()))
    verdict = _pour_verdict(label="transport", model="detect@10-abc")
    detail = fn.context(prepared, snapshot(observed(0), expected(), {"p1-a1": verdict}), 0).detail
    assert detail == "detector (detect@10-abc) gives pour transport at its end failure p=0.90"


def test_learned_failure_refuses_a_state_it_cannot_read():
    with pytest.raises(StateError, match=r"expected verdict\(\[action_name\], \[label\]\), got"):
        LearnedFailure.check_state(parse("verdict(pour, pour, extra)"))
    with pytest.raises(StateError, match=r"cannot read 'verdicts'; expected one of verdict\(.*final_verdict"):
        LearnedFailure.check_state(parse("verdicts"))


def test_the_registry_lists_the_builtins_and_imports_a_users_function(tmp_path, monkeypatch):
    assert {"pose_deviation", "fact", "signal_drop", "learned_failure"} <= set(monitors.names())
    (tmp_path / "my_monitors.py").write_text(
        textwrap.dedent(
            """
            from services.reactivity.monitors import MonitorFunction

            class Always(MonitorFunction):
                name = "always_broken"
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    assert monitors.lookup("my_monitors:Always").name == "always_broken"
    with pytest.raises(LookupError, match="registered: fact"):
        monitors.lookup("nope")
    with pytest.raises(LookupError, match="cannot import"):
        monitors.lookup("no_such_module:X")

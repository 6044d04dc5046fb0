"""Every wire type round-trips through msgpack and JSON, and non-finite numbers are refused."""

from __future__ import annotations

import math

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common import codec
from common.errors import DecodeError
from common.messages import (
    MESSAGE_TYPES,
    POLICIES,
    SEVERITY,
    EpisodeRequest,
    Fact,
    Header,
    JointState,
    JointTrajectory,
    JointTrajectorySegment,
    ObservedState,
    Pose,
    Quat,
    TrajectoryPoint,
    Vec3,
)
from tests.strategies import strategy_for

ALL_TYPES = sorted(MESSAGE_TYPES.values(), key=lambda t: t.__name__)
H = Header(robot="sim", seq=0, stamp_ns=0)


def test_registry_holds_every_contract_the_architecture_names():
    expected = {
        "ObservedState",
        "ExpectedState",
        "Plan",
        "PlanRequest",
        "PlanUpdate",
        "PlanFailure",
        "StepEvent",
        "MonitorCommand",
        "ReactionRequest",
        "PolicyResult",
        "PlanUpdateResult",
        "MonitorStatus",
        "DetectorVerdict",
        "JointTrajectorySegment",
        "GripperCommand",
        "Injection",
        "InjectionResult",
        "TickAck",
        "OperatorRequest",
        "OperatorAnswer",
        "Health",
    }
    assert expected <= set(MESSAGE_TYPES)


@pytest.mark.parametrize("type_", ALL_TYPES, ids=lambda t: t.__name__)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_every_message_type_round_trips_msgpack_and_json(type_, data):
    msg = data.draw(strategy_for(type_))
    assert codec.decode(codec.encode(msg), type_) == msg
    assert codec.decode_json(codec.encode_json(msg), type_) == msg
    assert codec.decode_named(codec.encode(msg), type_.__name__) == msg


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_joint_position_is_refused_with_its_path(bad):
    msg = ObservedState(header=H, joints=JointState(names=["j1"], positions=[bad]))
    with pytest.raises(DecodeError, match=r"non-finite.*\$\.joints\.positions\[0\]"):
        codec.encode(msg)


@settings(max_examples=60, deadline=None)
@given(
    msg=strategy_for(ObservedState),
    bad=st.sampled_from([math.nan, math.inf, -math.inf]),
    name=st.text(min_size=1, max_size=5),
)
def test_non_finite_anywhere_is_refused_on_decode(msg, bad, name):
    poisoned = msgspec.structs.replace(msg, objects={**msg.objects, name: Pose(position=Vec3(x=bad))})
    raw = msgspec.msgpack.encode(poisoned)
    with pytest.raises(DecodeError, match="non-finite"):
        codec.decode(raw, ObservedState)


def test_wrong_type_payload_names_the_type_and_field():
    raw = codec.encode(Fact(predicate="on", args=("a", "b")))
    with pytest.raises(DecodeError, match="cannot decode ObservedState"):
        codec.decode(raw, ObservedState)


def test_truncated_payload_is_a_decode_error():
    raw = codec.encode(ObservedState(header=H, joints=JointState(names=["a"], positions=[1.0])))
    with pytest.raises(DecodeError):
        codec.decode(raw[:-3], ObservedState)


def test_a_negative_seed_or_rearm_is_refused_on_decode_naming_the_field():
    reset = EpisodeRequest(H, "ep-1", "reset", seed=-1)
    with pytest.raises(DecodeError, match=r"seed"):
        codec.decode(codec.encode(reset, check=False), EpisodeRequest)
    trajectory = JointTrajectory(["j"], [TrajectoryPoint(0, [0.0])])
    segment = JointTrajectorySegment(H, "jc-1", 0, trajectory, rearm=-1)
    with pytest.raises(DecodeError, match=r"rearm"):
        codec.decode(codec.encode(segment, check=False), JointTrajectorySegment)


def test_unknown_type_name_lists_known_types():
    with pytest.raises(DecodeError, match=r"known types: .*ObservedState"):
        codec.decode_named(b"\x80", "NoSuchThing")


def test_joint_state_refuses_mismatched_lengths():
    with pytest.raises(ValueError, match="positions has 1 entries for 2 joint names"):
        JointState(names=["a", "b"], positions=[0.0])


def test_trajectory_refuses_non_monotonic_times():
    with pytest.raises(ValueError, match=r"points\[1\]\.t_ns is not after"):
        JointTrajectory(["a"], [TrajectoryPoint(10, [0.0]), TrajectoryPoint(10, [1.0])])


def test_quaternion_travels_as_w_x_y_z():
    raw = codec.encode_json(Pose())
    assert raw == b'{"position":[0.0,0.0,0.0],"orientation":[1.0,0.0,0.0,0.0]}'


def test_a_quaternion_of_other_than_unit_length_is_refused_built_or_decoded():
    with pytest.raises(ValueError, match=r"unit length, this one's norm is 0\.5"):
        Quat(0.5, 0.0, 0.0, 0.0)
    with pytest.raises(DecodeError, match=r"norm is 2 - at `\$.orientation`"):
        codec.decode_json(b'{"position":[0,0,0],"orientation":[2.0,0,0,0]}', Pose)
    turned = codec.decode_json(b'{"position":[0,0,0],"orientation":[0.0,0.6,0.0,0.8]}', Pose)
    assert turned.orientation.z == 0.8


def test_policy_severity_follows_the_escalation_order():
    assert [SEVERITY[p] for p in POLICIES] == sorted(SEVERITY.values())
    assert (
        SEVERITY["geom.adapt"] < SEVERITY["geom.replan"] < SEVERITY["symb.replan"] < SEVERITY["teleop.error"]
    )
    assert max(SEVERITY, key=SEVERITY.get) == "exec.halt"


def test_fact_prints_as_a_literal():
    assert str(Fact("bound", ("container", "right"))) == "bound(container, right)"
    assert str(Fact("connected", ("plug", "socket"), value=False)) == "not connected(plug, socket)"

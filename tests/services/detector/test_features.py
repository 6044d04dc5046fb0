"""The state vector and the action labels: names, lengths, and the values the twin put there."""

from __future__ import annotations

import numpy as np
import pytest

from common.messages import Action, Header, JointState, MoveObject, ObservedState, SetNoise
from common.robot.transforms import (
    pose_from_arrays,
    pose_to_arrays,
    quat_conjugate,
    quat_from_axis_angle,
    quat_rotate,
)
from services.detector.errors import DatasetError
from services.detector.features import LOG_FLOOR, FeatureContext, context_of, features_for
from services.detector.labels import IDLE, LabelError, label_map, load_labels
from services.planner.templates.actions import TEMPLATES
from services.twin.sim import Sim

H = Header(robot="sim", seq=0, stamp_ns=0)


@pytest.fixture(scope="module")
def features():
    return features_for("openarm")


@pytest.fixture(scope="module")
def coaster() -> Sim:
    sim = Sim("coaster", 0)
    sim.inject(SetNoise())
    return sim


def test_every_feature_is_named_once_and_the_vector_has_that_length(features, coaster):
    vector = features.vector(coaster.observe(H), FeatureContext("bottle", "coaster"))
    assert len(set(features.names)) == len(features.names) == len(features) == 103
    assert vector.shape == (103,) and vector.dtype == np.float32


def test_a_joint_reads_where_the_twin_put_it(features, coaster):
    coaster.reset(seed=0)
    coaster.set_joint_positions({"openarm_right_joint4": 0.8, "openarm_left_joint2": -0.3})
    vector = features.vector(coaster.observe(H))
    assert vector[features.names.index("openarm_right_joint4.pos")] == pytest.approx(0.8, abs=1e-6)
    assert vector[features.names.index("openarm_left_joint2.pos")] == pytest.approx(-0.3, abs=1e-6)


def test_the_object_and_target_are_where_the_twin_has_them_and_in_each_hand(features, coaster):
    coaster.reset(seed=0)
    observed = coaster.observe(H)
    vector = dict(
        zip(features.names, features.vector(observed, FeatureContext("bottle", "coaster")), strict=True)
    )
    bottle, coaster_at = coaster.true_pose("bottle")[0], coaster.true_pose("coaster")[0]
    assert vector["object.present"] == vector["target.present"] == 1.0
    assert [vector[f"object.{c}"] for c in "xyz"] == pytest.approx(bottle, abs=1e-6)
    assert [vector[f"target_from_object.{c}"] for c in "xyz"] == pytest.approx(coaster_at - bottle, abs=1e-6)
    hand, quat = pose_to_arrays(observed.end_effectors["right"])
    in_hand = quat_rotate(quat_conjugate(quat), bottle - hand)
    assert [vector[f"object_in_right.{c}"] for c in "xyz"] == pytest.approx(in_hand, abs=1e-5)


def test_the_relations_are_log_distances_and_the_objects_tilt(features, coaster):
    """The bottle stands upright on the table; set 5 cm beside the coaster's centre, then tipped over."""
    coaster.reset(seed=0)
    context = FeatureContext("bottle", "coaster")
    target = coaster.true_pose("coaster")[0]
    coaster.inject(MoveObject("bottle", pose_from_arrays(target + np.array([0.05, 0.0, 0.1]))))
    vector = dict(zip(features.names, features.vector(coaster.observe(H), context), strict=True))
    bottle = np.array([vector[f"object.{c}"] for c in "xyz"])
    assert vector["target_from_object.log_xy"] == pytest.approx(np.log(0.05 + LOG_FLOOR), abs=2e-3)
    in_left = np.linalg.norm([vector[f"object_in_left.{c}"] for c in "xyz"])
    assert vector["object_in_left.log_distance"] == pytest.approx(np.log(in_left + LOG_FLOOR), abs=1e-5)
    assert vector["object.tilt"] == pytest.approx(0.0, abs=0.02)
    tipped = quat_from_axis_angle((1.0, 0.0, 0.0), np.pi / 2)
    coaster.inject(MoveObject("bottle", pose_from_arrays(bottle, tipped)))
    vector = dict(zip(features.names, features.vector(coaster.observe(H), context), strict=True))
    assert vector["object.tilt"] == pytest.approx(np.pi / 2, abs=0.02)


def test_without_a_context_the_object_features_are_zero(features, coaster):
    vector = dict(zip(features.names, features.vector(coaster.observe(H)), strict=True))
    object_features = [v for name, v in vector.items() if name.startswith(("object", "target"))]
    assert len(object_features) == 33 and not any(object_features)


def test_a_state_missing_a_joint_is_refused_naming_it(features):
    observed = ObservedState(H, JointState(names=["openarm_left_joint1"], positions=[0.0]))
    with pytest.raises(DatasetError, match="openarm_left_joint2"):
        features.vector(observed)


def test_a_state_without_velocities_is_refused_naming_the_field(features):
    joints = [n.removesuffix(".pos") for n in features.names if n.endswith(".pos")]
    observed = ObservedState(H, JointState(names=joints, positions=[0.0] * len(joints)))
    with pytest.raises(DatasetError, match="0 velocities for"):
        features.vector(observed)


def test_the_context_is_the_plans_object_and_where_it_goes():
    pick = Action("a0", "pick", {"a": "right", "o": "bottle", "s": "table"})
    place = Action("a1", "place", {"a": "right", "o": "bottle", "s": "coaster"})
    grasp = Action("a0", "grasp", {"a": "right", "p": "plug", "s": "socket"})
    home = Action("a2", "home", {"a": "right"})
    assert context_of([pick, place, home]) == FeatureContext("bottle", "coaster")
    assert context_of([pick]) == FeatureContext("bottle", "")
    assert context_of([grasp]) == FeatureContext("plug", "socket")


def test_a_pick_and_place_reads_move_pick_transport_place():
    labels = label_map()
    steps = [("pick", "approach"), ("pick", "reach"), ("pick", "lift"), ("place", "carry"), ("place", "open")]
    assert [labels.label_of(a, s) for a, s in steps] == ["move", "pick", "pick", "transport", "place"]
    assert labels.label_of("", "") == IDLE and labels.labels[0] == IDLE


def test_every_template_action_has_labels_and_an_unknown_step_is_refused():
    labels = label_map()
    assert set(labels.steps) == set(TEMPLATES)
    with pytest.raises(LabelError, match=r"step 'wiggle' of action 'pick'.*approach, reach, close, lift"):
        labels.label_of("pick", "wiggle")


def test_a_label_file_mapping_to_an_unknown_label_is_refused(tmp_path):
    path = tmp_path / "labels.toml"
    path.write_text('labels = ["idle", "move"]\n[steps.home]\nhome = "fly"\n')
    with pytest.raises(LabelError, match=r"steps\.home\.home = 'fly' is not a label; labels: move"):
        load_labels(path)

"""The twin's robot geometry stream on a private router, and what a recorder makes of it in Foxglove."""

from __future__ import annotations

import itertools
import time

import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader

from common.messages import Header, Rgba, RobotGeometry
from common.procs import Proc, wait_for
from common.robot import load_robot
from common.topics import GEOMETRY, OBSERVED
from services.twin.geometry import RobotBodies
from tests.common.recording.protobuf import Descriptors
from tests.services.twin.test_service import Inbox, start_twin

ROBOT_BODIES = {body for arm in load_robot().arms.values() for body in arm.bodies}
GRASP_OFFSET_M = 0.16
"""The grasp site sits this far along the hand axis from the ``ee_base_link`` body (common.robot)."""


@pytest.fixture
def recording(router, bus, tmp_path):
    """A recorder writing ``rec.mcap``; yields its path, stops the recorder (summary written) after."""
    proc = Proc.module(
        "services.recorder", "--router", router, "--set", f"directory={tmp_path}", "--set", "file=rec.mcap",
        log=tmp_path / "recorder.log",
    )  # fmt: skip
    wait_for(lambda: ("sim", "recorder") in bus.alive() or not proc.alive(), timeout=30)
    assert proc.alive(), proc.output()
    time.sleep(0.2)  # its subscription reaches the router just after its token
    yield proc, tmp_path / "rec.mcap"
    proc.stop()


def test_geometry_holds_every_robot_body_at_about_the_configured_rate(router, bus, tmp_path):
    geometry, observed = Inbox(), Inbox()
    bus.subscribe(GEOMETRY, geometry)
    bus.subscribe(OBSERVED, observed)
    twin = start_twin(router, tmp_path / "twin.log", "geometry_hz=10")
    try:
        wait_for(lambda: len(geometry) >= 2, timeout=30)
        start, n0 = time.monotonic(), len(geometry)
        wait_for(lambda: len(geometry) >= n0 + 10, timeout=30)
        rate = (len(geometry) - n0) / (time.monotonic() - start)
    finally:
        assert twin.stop() == 0, twin.output()
    got: list[RobotGeometry] = geometry.snapshot()
    stamps = [g.header.stamp_ns for g in got]
    assert {b - a for a, b in itertools.pairwise(stamps)} == {100_000_000}, "every 0.1 s of sim time"
    assert 5 < rate < 15, f"{rate:.1f} messages/s at a real-time factor of 1"
    last = got[-1]
    assert last.robot == "openarm"
    assert {b.name for b in last.bodies} == ROBOT_BODIES
    assert all(b.geoms for b in last.bodies), "every body has a shape"
    assert {g.shape for b in last.bodies for g in b.geoms} == {"box"}, "OpenArm's meshes as bounding boxes"
    states = {s.header.stamp_ns: s for s in observed.snapshot()}
    hand = next(b.pose.position for b in last.bodies if b.name == "openarm_left_ee_base_link")
    grasp = states[last.header.stamp_ns].end_effectors["left"].position
    distance = np.linalg.norm([hand.x - grasp.x, hand.y - grasp.y, hand.z - grasp.z])
    assert distance == pytest.approx(GRASP_OFFSET_M, abs=1e-6), "body poses are where the robot is"


def test_a_recorded_run_shows_the_robot_and_the_objects_in_foxglove(router, bus, tmp_path, recording):
    recorder, path = recording
    twin = start_twin(router, tmp_path / "twin.log")
    geometry = Inbox()
    bus.subscribe(GEOMETRY, geometry)
    try:
        wait_for(lambda: len(geometry) >= 5, timeout=30)
    finally:
        assert twin.stop() == 0, twin.output()
    time.sleep(0.3)
    assert recorder.stop() == 0, recorder.output()
    counts, last = {}, {}
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            last[channel.topic] = (schema, message.data)
    assert counts["/sim/robot_tf"] == counts[GEOMETRY.key("sim")] >= 5, (
        "a frame per body per geometry message"
    )
    assert counts["/sim/robot"] == 1, "the robot's shape is sent once"
    schema, data = last["/sim/robot"]
    assert schema.name == "foxglove.SceneUpdate"
    robot = Descriptors(schema.data).decode(schema.name, data)
    assert {e["frame_id"][0] for e in robot["entities"]} == {f"body/{b}" for b in ROBOT_BODIES}
    assert all(e.get("cubes") for e in robot["entities"])
    schema, data = last["/sim/scene"]
    scene = {e["id"][0]: e for e in Descriptors(schema.data).decode(schema.name, data)["entities"]}
    assert set(scene) == {"table", "bottle", "coaster", "ee/left", "ee/right"}
    assert scene["bottle"].get("cylinders") and scene["table"].get("cubes")


def _model() -> mujoco.MjModel:
    """A two-body arm (one visual capsule over a colliding box; a sphere and a mesh) and a cup."""
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=(1, 1, 0.1))
    cube = [x for corner in itertools.product((0.1, 0.3), (0.0, 0.2), (0.0, 0.4)) for x in corner]
    spec.add_mesh(name="block", uservert=cube)
    arm = spec.worldbody.add_body(name="arm", pos=(0, 0, 1))
    arm.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=(0.1, 0.1, 0.1))
    arm.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=(0.02, 0.2, 0), contype=0, conaffinity=0)
    hand = arm.add_body(name="hand", pos=(0, 0, 0.5))
    hand.add_joint(name="wrist", axis=(0, 0, 1))
    hand.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=(0.03, 0, 0), rgba=(1, 0, 0, 1))
    hand.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="block")
    spec.worldbody.add_body(name="cup", pos=(1, 0, 0)).add_geom(size=(0.05, 0, 0))
    return spec.compile()


def test_bodies_are_reduced_to_primitives_once_and_only_their_poses_are_read():
    model = _model()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    bodies = RobotBodies(model, scene_bodies={"cup"})
    geometry = bodies.geometry(data, Header(robot="sim", seq=0, stamp_ns=7), "toy")
    arm, hand = geometry.bodies
    assert (arm.name, hand.name) == ("arm", "hand"), "the world and the scene's bodies are left out"
    assert [(g.shape, g.size) for g in arm.geoms] == [("capsule", [0.02, 0.2])], "visual geoms first"
    sphere, block = hand.geoms
    assert (sphere.shape, sphere.size, sphere.rgba) == ("sphere", [0.03], Rgba(1.0, 0.0, 0.0, 1.0))
    assert block.shape == "box" and block.size == pytest.approx([0.1, 0.1, 0.2]), "a mesh: its bounding box"
    centre = block.pose.position
    assert [centre.x, centre.y, centre.z] == pytest.approx([0.2, 0.1, 0.2]), "where the mesh is in the body"
    assert hand.pose.position.z == pytest.approx(1.5)
    data.qpos[0] = 0.5
    mujoco.mj_forward(model, data)
    turned = bodies.geometry(data, geometry.header, "toy").bodies[1]
    assert turned.geoms is hand.geoms, "the primitives are cached"
    assert turned.pose.orientation.z == pytest.approx(np.sin(0.25))

"""The Pinocchio-only MJCF copy fixes exactly the limits of Pinocchio's reader."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from common.robot import RobotDescription
from common.robot.normalise import ROOT_BODY, normalised_mjcf

# Two top-level bodies, the second fixed at an offset pose, a free-floating object and a
# keyframe that stops fitting once the object is dropped: each one of Pinocchio's reader limits;
# and a mesh geom that takes part in no contact (drawn only).
TWO_ARMS = """
<mujoco>
  <asset><mesh name="drawn" vertex="0 0 0  0.01 0 0  0 0.01 0  0 0 0.01"/></asset>
  <worldbody>
    <site name="origin"/>
    <body name="a" pos="0.0123456789012345 0.1 0">
      <joint name="a1" axis="0 0 1" range="-1 1"/>
      <geom size="0.01" pos="0.1 0 0"/>
    </body>
    <body name="b" pos="0.2 -0.1 0.3" quat="0.9238795 0 0.3826834 0">
      <joint name="b1" axis="0 1 0" range="-1 1"/>
      <geom size="0.01" pos="0.1 0 0"/>
      <geom name="b_drawn" type="mesh" mesh="drawn" contype="0" conaffinity="0"/>
      <site name="b_tip" pos="0.1 0 0"/>
    </body>
    <body name="object" pos="1 0 0">
      <freejoint/>
      <geom size="0.02"/>
    </body>
  </worldbody>
  <keyframe><key name="start" qpos="0.1 0.2 1 0 0 1 0 0 0"/></keyframe>
</mujoco>
"""


def _normalised(tmp_path: Path) -> tuple[ET.Element, Path]:
    text = normalised_mjcf(mujoco.MjSpec.from_string(TWO_ARMS), tmp_path)
    path = tmp_path / "model.xml"
    path.write_text(text)
    return ET.fromstring(text), path


def test_top_level_bodies_and_sites_move_under_one_root(tmp_path: Path) -> None:
    root, _ = _normalised(tmp_path)
    worldbody = root.find("worldbody")
    assert [child.get("name") for child in worldbody] == [ROOT_BODY]
    wrapper = worldbody.find("body")
    assert wrapper.get("pos") is None and wrapper.get("quat") is None
    assert [child.get("name") for child in wrapper] == ["origin", "a", "b"]


def test_free_bodies_and_keyframes_are_dropped(tmp_path: Path) -> None:
    root, _ = _normalised(tmp_path)
    assert root.find("keyframe") is None
    assert root.find(".//body[@name='object']") is None


def test_geoms_that_touch_nothing_are_dropped_with_their_meshes(tmp_path: Path) -> None:
    root, _ = _normalised(tmp_path)
    assert root.find(".//geom[@name='b_drawn']") is None
    assert root.find(".//mesh") is None
    assert len(root.find(".//body[@name='b']").findall("geom")) == 1


def test_the_robots_collision_model_keeps_every_colliding_geom(robot: RobotDescription) -> None:
    colliding = [g.name for g in robot.spec().geoms if g.contype or g.conaffinity]
    root = ET.fromstring(normalised_mjcf(robot.spec(), robot.mjcf_path.parent))
    kept = [g.get("name") for g in root.find("worldbody").iter("geom")]
    assert kept == colliding and colliding


def test_mesh_directory_becomes_absolute(robot: RobotDescription, tmp_path: Path) -> None:
    root = ET.fromstring(normalised_mjcf(robot.spec(), robot.mjcf_path.parent))
    meshdir = Path(root.find("compiler").get("meshdir"))
    assert meshdir.is_absolute() and meshdir.is_dir()


def test_pinocchio_reads_every_body_with_its_pose(tmp_path: Path) -> None:
    _, path = _normalised(tmp_path)
    model = pin.buildModelFromMJCF(str(path))
    assert list(model.names[1:]) == ["a1", "b1"]
    data = model.createData()
    q = np.array([0.3, -0.4])
    pin.framesForwardKinematics(model, data, q)
    reference = mujoco.MjModel.from_xml_string(TWO_ARMS)
    reference_data = mujoco.MjData(reference)
    reference_data.qpos[:2] = q
    mujoco.mj_kinematics(reference, reference_data)
    tip = reference.site("b_tip").id
    np.testing.assert_allclose(
        data.oMf[model.getFrameId("b_tip")].translation, reference_data.site_xpos[tip], atol=1e-12
    )


def test_numbers_keep_full_precision(tmp_path: Path) -> None:
    """``to_xml`` rounds to six digits; the copy carries MuJoCo's compiled doubles instead."""
    _, path = _normalised(tmp_path)
    model = pin.buildModelFromMJCF(str(path))
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    assert data.oMf[model.getFrameId("a", pin.FrameType.BODY)].translation[0] == 0.0123456789012345

"""The derived Foxglove 3D views, decoded back with the protobuf descriptors the MCAP ships."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import foxglove
import pytest
from mcap.reader import make_reader

from common.messages import (
    BodyGeom,
    BodyGeometry,
    Header,
    ObjectDescription,
    ObjectPart,
    ObservedState,
    Pose,
    Quat,
    Rgba,
    RobotGeometry,
    Vec3,
    WorldDescription,
)
from common.recording import McapLog
from tests.common.recording.protobuf import Decoded, Descriptors

T0 = 1_700_000_000_000_000_000
H = Header(robot="sim", seq=0, stamp_ns=0)
TABLE_POSE = Pose(position=Vec3(0.45, 0.0, 0.0))
TURNED = Quat(0.7071067811865476, 0.7071067811865476, 0.0, 0.0)  # 90 degrees about x

WORLD = WorldDescription(
    header=H,
    scene="test",
    seed=0,
    robot="openarm",
    objects=[
        ObjectDescription(name="table", shape="box", size=[0.3, 0.6, 0.02], pose=TABLE_POSE, movable=False),
        ObjectDescription(name="bottle", shape="cylinder", size=[0.03, 0.1], pose=Pose()),
        ObjectDescription(
            name="cup",
            shape="compound",
            size=[0.05, 0.05, 0.05],
            pose=Pose(),
            parts=[
                ObjectPart(shape="box", size=[0.05, 0.05, 0.005], pose=Pose(position=Vec3(0, 0, -0.045))),
                ObjectPart(shape="sphere", size=[0.01], pose=Pose(position=Vec3(0.04, 0, 0))),
            ],
        ),
    ],
)


def geometry(z: float) -> RobotGeometry:
    upper = BodyGeom(shape="box", size=[0.05, 0.04, 0.1], pose=Pose(), rgba=Rgba(0.25, 0.25, 0.25, 1.0))
    wrist = BodyGeom(shape="capsule", size=[0.02, 0.05], pose=Pose(orientation=TURNED))
    return RobotGeometry(
        header=H,
        robot="openarm",
        bodies=[
            BodyGeometry(name="upper_arm", pose=Pose(position=Vec3(0, 0, z)), geoms=[upper]),
            BodyGeometry(name="wrist", pose=Pose(position=Vec3(0, 0, z + 0.3)), geoms=[wrist]),
        ],
    )


def observed() -> ObservedState:
    return ObservedState(header=H, objects={"bottle": Pose(), "cup": Pose()}, end_effectors={"left": Pose()})


def derived(path: Path) -> dict[str, list[Decoded]]:
    """Every derived Foxglove message by topic, decoded with the channel's own schema."""
    out: dict[str, list[Decoded]] = defaultdict(list)
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.topic.startswith("/"):
                assert schema.encoding == "protobuf"
                out[channel.topic].append(Descriptors(schema.data).decode(schema.name, message.data))
    return out


def schema_names(path: Path) -> dict[str, str]:
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    return {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}


def entities(update: Decoded) -> dict[str, Decoded]:
    return {e["id"][0]: e for e in update["entities"]}


def size(primitive: Decoded) -> list[float]:
    s = primitive["size"][0]
    return [s.get(axis, [0.0])[0] for axis in "xyz"]


def write(path: Path, *messages: tuple[str, object]) -> None:
    with McapLog(path, view_rate_hz=0) as log:
        for i, (key, msg) in enumerate(messages):
            log.write(key, msg, T0 + i * 1_000_000)


def test_robot_bodies_become_one_frame_locked_entity_each_and_a_transform_per_message(tmp_path):
    path = tmp_path / "robot.mcap"
    write(path, ("rt/sim/twin/geometry", geometry(0.0)), ("rt/sim/twin/geometry", geometry(0.1)))
    names = schema_names(path)
    assert names["/sim/robot"] == "foxglove.SceneUpdate"
    assert names["/sim/robot_tf"] == "foxglove.FrameTransforms"
    got = derived(path)
    assert len(got["/sim/robot"]) == 1, "the geoms did not change: the scene is sent once"
    moves = got["/sim/robot_tf"]
    assert len(moves) == 2
    z = {t["child_frame_id"][0]: t["translation"][0].get("z", [0.0])[0] for t in moves[1]["transforms"]}
    assert z == pytest.approx({"body/upper_arm": 0.1, "body/wrist": 0.4})
    scene = entities(got["/sim/robot"][0])
    assert set(scene) == {"body/upper_arm", "body/wrist"}
    upper, wrist = scene["body/upper_arm"], scene["body/wrist"]
    assert upper["frame_id"] == ["body/upper_arm"] and upper["frame_locked"] == [True]
    assert size(upper["cubes"][0]) == pytest.approx([0.1, 0.08, 0.2]), "MuJoCo half extents, doubled"
    assert upper["cubes"][0]["color"][0]["r"] == pytest.approx([0.25])
    assert len(wrist["cylinders"]) == 1 and len(wrist["spheres"]) == 2, "a capsule: cylinder and two caps"
    assert size(wrist["cylinders"][0]) == pytest.approx([0.04, 0.04, 0.1])
    caps_y = sorted(s["pose"][0]["position"][0].get("y", [0.0])[0] for s in wrist["spheres"])
    assert caps_y == pytest.approx([-0.05, 0.05]), "caps at the ends of the turned axis (z turned onto y)"


def test_objects_get_their_described_shapes_and_fixed_ones_a_frame(tmp_path):
    path = tmp_path / "objects.mcap"
    write(path, ("rt/sim/twin/observed", observed()), ("rt/sim/twin/world", WORLD))
    got = derived(path)
    first, described = got["/sim/scene"]
    assert entities(first)["bottle"]["cubes"], "observed before described: a marker cube"
    assert first["deletions"][0]["type"] == [1], "each scene replaces the last one whole (ALL)"
    scene = entities(described)
    assert set(scene) == {"table", "bottle", "cup", "ee/left"}
    assert size(scene["table"]["cubes"][0]) == pytest.approx([0.6, 1.2, 0.04])
    assert size(scene["bottle"]["cylinders"][0]) == pytest.approx([0.06, 0.06, 0.2])
    assert len(scene["cup"]["cubes"]) == 1 and len(scene["cup"]["spheres"]) == 1
    assert all(e["frame_locked"] == [True] for e in scene.values())
    write(path.with_name("after.mcap"), ("rt/sim/twin/world", WORLD), ("rt/sim/twin/observed", observed()))
    frames = derived(path.with_name("after.mcap"))["/sim/tf"][-1]["transforms"]
    by_frame = {t["child_frame_id"][0]: t for t in frames}
    assert set(by_frame) == {"bottle", "cup", "ee/left", "table"}
    assert by_frame["table"]["translation"][0]["x"] == pytest.approx([0.45])


def test_a_new_part_shows_the_robot_and_the_real_shapes_again(tmp_path):
    path = tmp_path / "rot.mcap"
    with McapLog(path, view_rate_hz=0) as log:
        log.write("rt/sim/twin/world", WORLD, T0)
        log.write("rt/sim/twin/geometry", geometry(0.0), T0 + 1)
        second = log.rotate()
        log.write("rt/sim/twin/observed", observed(), T0 + 2)
        log.write("rt/sim/twin/geometry", geometry(0.0), T0 + 3)
    got = derived(second)
    assert len(got["/sim/robot"]) == 1
    assert size(entities(got["/sim/scene"][0])["bottle"]["cylinders"][0]) == pytest.approx([0.06, 0.06, 0.2])


def test_a_resend_goes_to_the_live_context_only_and_only_for_the_3d_views(tmp_path):
    live = foxglove.Context()
    watcher = foxglove.open_mcap(tmp_path / "live.mcap", context=live)  # a sink like a live client
    with McapLog(tmp_path / "file.mcap", view_rate_hz=0, live=live) as log:
        log.write("rt/sim/twin/world", WORLD, T0)
        log.write("rt/sim/twin/geometry", geometry(0.0), T0 + 1)
        log.write("rt/sim/twin/observed", observed(), T0 + 2)
        for topic in ("/sim/scene", "/sim/robot", "/sim/tf", "/sim/robot_tf", "/sim/log", "/other/scene"):
            log.resend(topic)
    watcher.close()
    file, seen_live = derived(tmp_path / "file.mcap"), derived(tmp_path / "live.mcap")
    assert {topic: len(m) for topic, m in file.items()} == {
        "/sim/scene": 2, "/sim/robot": 1, "/sim/tf": 1, "/sim/robot_tf": 1,
    }  # fmt: skip
    for topic, messages in file.items():
        assert seen_live[topic] == [*messages, messages[-1]], f"{topic}: what was recorded, then its latest"

"""One robot's Foxglove channels in a recording, fed from its wire messages.

Deriving frames costs more than recording the state they come from (a
protobuf message per object), so frames are derived at most ``rate_hz`` times
a second of log time; the recorded ObservedState channel keeps every state.
Scenes are re-sent only when what they show changes (the names observed, the
shapes described, the robot's geoms), and health only makes a log line when it
changes. Every message of a channel stands alone (a scene holds every entity,
a transform message every frame of its source), so Foxglove, which on a seek
shows the last message of each channel, loses nothing. :meth:`RobotViews.restart`
forgets what was shown, so a new file of a rotated recording gets its own
scenes and health. The 3D views are latched (:mod:`.sinks`): the last scene,
robot and frames are what a live viewer that joins late is sent again, since
the scenes may not change for as long as it watches.
"""

from __future__ import annotations

import msgspec
from foxglove.messages import FrameTransforms, Log, SceneUpdate
from mcap.well_known import MessageEncoding

from common.messages import Health, ObjectDescription, ObservedState, Pose, RobotGeometry, WorldDescription
from common.recording import foxglove_scene, foxglove_view
from common.recording.channels import DERIVED, view_topic
from common.recording.sinks import Outlet, Sinks

__all__ = ["RobotViews"]

_Foxglove = FrameTransforms | Log | SceneUpdate
"""The SDK's message types the views log, each encoded here once for every sink."""
_ObjectScene = tuple[tuple[str, ...], tuple[str, ...], dict[str, ObjectDescription]]
"""What the object scene shows: observed object names, end-effector names, described shapes."""


class RobotViews:
    """``/<robot>/tf``, ``/<robot>/scene``, ``/<robot>/robot``, ``/<robot>/robot_tf``, ``/<robot>/log``.

    ``tf`` and ``scene`` show the observed objects and end effectors (shapes from
    the latest world description; fixed objects get a frame at their described
    pose); ``robot`` and ``robot_tf`` the robot's bodies from the twin's
    geometry stream. ``rate_hz`` caps ``tf`` frames (and scene checks) per
    second of log time; 0 derives them from every observed state.
    """

    def __init__(self, sinks: Sinks, robot: str, rate_hz: float) -> None:
        def view(name: str, message: type[_Foxglove], latched: bool = True) -> Outlet:
            return sinks.outlet(
                view_topic(robot, name),
                schema=message.get_schema(),
                message_encoding=MessageEncoding.Protobuf,
                metadata={DERIVED: "foxglove"},
                latched=latched,
            )

        self._tf = view("tf", FrameTransforms)
        self._scene = view("scene", SceneUpdate)
        self._robot = view("robot", SceneUpdate)
        self._robot_tf = view("robot_tf", FrameTransforms)
        self._log = view("log", Log, latched=False)
        self._period_ns = round(1e9 / rate_hz) if rate_hz > 0 else 0
        self._described: dict[str, ObjectDescription] = {}
        self._fixed: dict[str, Pose] = {}
        self._observed_names: tuple[tuple[str, ...], tuple[str, ...]] = ((), ())
        self.restart()

    def restart(self) -> None:
        """Forget what was shown: the next state or description sends a scene, the next health a line.

        What was learnt (described shapes, fixed poses) is kept, so a new part
        shows real shapes from its first scene on.
        """
        self._next_frame_ns = 0
        self._shown_scene: _ObjectScene | None = None
        self._shown_robot: list[tuple[str, list]] | None = None
        self._health: dict[str, tuple[str, str]] = {}

    def show(self, msg: msgspec.Struct, log_time_ns: int) -> None:
        """Derive whatever ``msg`` shows in Foxglove's panels, logged at ``log_time_ns``."""
        match msg:
            case ObservedState():
                if log_time_ns >= self._next_frame_ns:
                    self._next_frame_ns = log_time_ns + self._period_ns
                    self._show_state(msg, log_time_ns)
                return
            case WorldDescription():
                self._learn_world(msg)
                self._show_scene_if_changed(log_time_ns)
                return
            case RobotGeometry():
                self._show_robot(msg, log_time_ns)
                return
            case Health() if not self._health_changed(msg):
                return
        line = foxglove_view.log_line(msg)
        if line is not None:
            self._log.log(foxglove_view.log_message(line, log_time_ns).encode(), log_time_ns)

    def _health_changed(self, msg: Health) -> bool:
        """Health repeats every second; only a change of state or reason is worth a log line."""
        now = (msg.state, msg.reason)
        changed = self._health.get(msg.service) != now
        self._health[msg.service] = now
        return changed

    def _show_state(self, state: ObservedState, log_time_ns: int) -> None:
        frames = {**foxglove_view.state_frames(state), **self._fixed}
        self._tf.log(foxglove_view.transforms_of(frames, log_time_ns).encode(), log_time_ns)
        self._observed_names = (tuple(state.objects), tuple(state.end_effectors))
        self._show_scene_if_changed(log_time_ns)

    def _learn_world(self, world: WorldDescription) -> None:
        """Shapes by name (poses dropped: frames carry them) and the poses of the fixed objects."""
        self._described = {o.name: msgspec.structs.replace(o, pose=Pose()) for o in world.objects}
        self._fixed = {o.name: o.pose for o in world.objects if not o.movable}

    def _show_scene_if_changed(self, log_time_ns: int) -> None:
        now: _ObjectScene = (*self._observed_names, self._described)
        if now == self._shown_scene:
            return
        self._shown_scene = now
        objects, end_effectors = self._observed_names
        shown = {**dict.fromkeys(objects), **self._described}
        update = foxglove_scene.objects_scene(shown, end_effectors, log_time_ns)
        self._scene.log(update.encode(), log_time_ns)

    def _show_robot(self, geometry: RobotGeometry, log_time_ns: int) -> None:
        frames = foxglove_scene.body_frames(geometry)
        self._robot_tf.log(foxglove_view.transforms_of(frames, log_time_ns).encode(), log_time_ns)
        shapes = [(b.name, b.geoms) for b in geometry.bodies]
        if shapes != self._shown_robot:
            self._shown_robot = shapes
            self._robot.log(foxglove_scene.robot_scene(geometry, log_time_ns).encode(), log_time_ns)

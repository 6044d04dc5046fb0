"""One robot's Foxglove channels in a recording, fed from its wire messages.

Deriving frames costs more than recording the state they come from (a
protobuf message per object), so frames are derived at most ``rate_hz`` times
a second of log time; the recorded ObservedState channel keeps every state.
The scene is re-sent only when the set of names changes, and health only
makes a log line when it changes. :meth:`RobotViews.restart` forgets what was
shown, so a new file of a rotated recording gets its own scene and health.
"""

from __future__ import annotations

import foxglove
import msgspec
from foxglove.channels import FrameTransformsChannel, LogChannel, SceneUpdateChannel

from common.messages import Health, ObservedState
from common.recording import foxglove_view
from common.recording.channels import DERIVED, view_topic

__all__ = ["RobotViews"]


class RobotViews:
    """``/<robot>/tf``, ``/<robot>/scene`` and ``/<robot>/log`` on ``context``.

    ``rate_hz`` caps frames (and scene checks) per second of log time; 0 derives
    them from every observed state.
    """

    def __init__(self, context: foxglove.Context, robot: str, rate_hz: float) -> None:
        meta = {DERIVED: "foxglove"}
        self._tf = FrameTransformsChannel(view_topic(robot, "tf"), context=context, metadata=meta)
        self._scene = SceneUpdateChannel(view_topic(robot, "scene"), context=context, metadata=meta)
        self._log = LogChannel(view_topic(robot, "log"), context=context, metadata=meta)
        self._period_ns = round(1e9 / rate_hz) if rate_hz > 0 else 0
        self.restart()

    def restart(self) -> None:
        """Forget what was shown: the next state sends frames and a scene, the next health a line."""
        self._next_frame_ns = 0
        self._scene_names: tuple[tuple[str, ...], tuple[str, ...]] | None = None
        self._health: dict[str, tuple[str, str]] = {}

    def show(self, msg: msgspec.Struct, log_time_ns: int) -> None:
        """Derive whatever ``msg`` shows in Foxglove's panels, logged at ``log_time_ns``."""
        if isinstance(msg, ObservedState):
            if log_time_ns >= self._next_frame_ns:
                self._next_frame_ns = log_time_ns + self._period_ns
                self._show_state(msg, log_time_ns)
            return
        if isinstance(msg, Health) and not self._health_changed(msg):
            return
        line = foxglove_view.log_line(msg)
        if line is not None:
            self._log.log(foxglove_view.log_message(line, log_time_ns), log_time=log_time_ns)

    def _health_changed(self, msg: Health) -> bool:
        """Health repeats every second; only a change of state or reason is worth a log line."""
        now = (msg.state, msg.reason)
        changed = self._health.get(msg.service) != now
        self._health[msg.service] = now
        return changed

    def _show_state(self, state: ObservedState, log_time_ns: int) -> None:
        self._tf.log(foxglove_view.transforms_of(state, log_time_ns), log_time=log_time_ns)
        names = (tuple(state.objects), tuple(state.end_effectors))
        if names != self._scene_names:
            self._scene_names = names
            self._scene.log(foxglove_view.scene_of(state, log_time_ns), log_time=log_time_ns)

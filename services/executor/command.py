"""What the executor has commanded every arm joint, at any sim instant, evaluated as the twin does.

The executor keeps its own :class:`~common.trajectory.Tracker` and gives it
exactly the segments it sends the twin, so the command it joins from, the
position it holds at and the end-effector poses it publishes as expected are
the ones the twin's servos are following. Before anything is sent (and after
the twin held on its own: a refused command, a twin that came back) the belief
is synced to the observed joints.
"""

from __future__ import annotations

import numpy as np

from common.messages import JointTrajectory, ObservedState, Pose, TrajectoryPoint
from common.robot import Kinematics
from common.trajectory import Segment, Tracker
from services.executor.joins import Join, Playback, join, needs_join

__all__ = ["ArmCommands"]


class ArmCommands:
    """The arm joints' commanded positions, and the commands that keep them continuous."""

    def __init__(self, kinematics: Kinematics, period_ns: int, max_step_rad: float) -> None:
        self.kinematics = kinematics
        arms = kinematics.description.arms
        self.names: tuple[str, ...] = tuple(j for arm in arms.values() for j in arm.joints)
        self._slices: dict[str, slice] = {}
        start = 0
        for side, arm in arms.items():
            self._slices[side] = slice(start, start + len(arm.joints))
            start += len(arm.joints)
        self.period_ns, self.max_step_rad = period_ns, max_step_rad
        self._tracker: Tracker | None = None
        self._ee_for: np.ndarray | None = None
        self._ee: dict[str, Pose] = {}

    @property
    def synced(self) -> bool:
        return self._tracker is not None

    def sync(self, observed: ObservedState) -> None:
        """Believe the arms are commanded where ``observed`` has them, from its stamp on."""
        index = {name: i for i, name in enumerate(observed.joints.names)}
        missing = [n for n in self.names if n not in index]
        if missing:
            raise ValueError(f"the observed state has no reading of arm joints {missing}")
        q = [observed.joints.positions[index[n]] for n in self.names]
        self._tracker = Tracker(self.names, q, observed.header.stamp_ns)
        self._ee_for = None

    def at(self, t_ns: int) -> np.ndarray:
        """Commanded positions of all arm joints (in :attr:`names` order) at ``t_ns``."""
        return self._tracker.at(t_ns)

    def hold(self, t_ns: int) -> JointTrajectory:
        """Every arm joint stays where it is commanded at ``t_ns``: the trajectory to send from then."""
        q = self._tracker.values_at(self.names, t_ns)
        self._tracker.command(self.names, Segment.constant(t_ns, q))
        return JointTrajectory(list(self.names), [TrajectoryPoint(0, q.tolist())])

    def play(self, trajectory: JointTrajectory, tau0_ns: int, t_ns: int) -> Join:
        """``trajectory`` played from its time ``tau0_ns`` at sim time ``t_ns``, joined when it must be.

        The result's trajectory is what to send (from ``t_ns``); its ``largest_step_rad`` is 0 when
        the trajectory went as planned.
        """
        names = list(trajectory.joint_names)
        x = Segment.of(0, trajectory)
        commanded = self._tracker.values_at(names, t_ns)
        if needs_join(commanded, x, tau0_ns):
            played = join(names, commanded, x, tau0_ns, t_ns, self.period_ns, self.max_step_rad)
        else:
            played = Join(trajectory, Playback(t_ns, 0), 0.0)
        self._tracker.command(names, Segment.of(t_ns, played.trajectory))
        return played

    def end_effectors(self, t_ns: int) -> dict[str, Pose]:
        """FK of the joints commanded at ``t_ns``, per arm; an arm's is computed again only when it moved."""
        q = self._tracker.at(t_ns)
        last = self._ee_for
        if last is not None and np.array_equal(q, last):
            return self._ee
        ee = dict(self._ee)
        for side, part in self._slices.items():
            if last is None or not np.array_equal(q[part], last[part]):
                ee[side] = self.kinematics.fk(side, q[part])
        self._ee, self._ee_for = ee, q.copy()
        return ee

"""Representative messages for benchmarks: an observed state the size the twin will publish."""

from __future__ import annotations

from common.messages import Fact, Header, JointState, ObservedState, Pose, Quat, Vec3

__all__ = ["observed_state"]

ARM_JOINTS = [f"{side}_joint{i}" for side in ("left", "right") for i in range(1, 8)]
GRIPPERS = ["left_finger", "right_finger"]
OBJECTS = ["container", "target", "bottle", "coaster", "plug"]


def observed_state(seq: int) -> ObservedState:
    """Two 7-DoF arms and grippers, five objects, two end effectors, a few facts (~1 kB)."""
    names = ARM_JOINTS + GRIPPERS
    n = len(names)
    pose = Pose(position=Vec3(0.31, -0.12, 0.05), orientation=Quat(0.92, 0.0, 0.391918, 0.0))
    return ObservedState(
        header=Header(robot="sim", seq=seq, stamp_ns=seq * 2_000_000),
        joints=JointState(
            names=names,
            positions=[0.01 * i + seq * 1e-6 for i in range(n)],
            velocities=[0.002 * i for i in range(n)],
            efforts=[0.3 * i for i in range(n)],
        ),
        objects={name: pose for name in OBJECTS},
        end_effectors={"left": pose, "right": pose},
        tracking_error={"left": 0.004, "right": 0.003},
        facts=[
            Fact("on", ("container", "table")),
            Fact("connected", ("plug", "socket")),
            Fact("free", ("left",)),
        ],
    )

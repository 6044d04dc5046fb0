"""Plug: a plug in the face of a socket block, held by a weld that lets go above a release force.

As in the paper's third task (disconnecting a plug from the SPU). The socket
is bolted down (a mocap body: fixed for physics, relocatable by a fault
injection) with its face towards the robot (-x); the plug's grip sticks out of
that face, so a side grasp and a pull along -x draw it out. The weld's pull
force is measured every step (:mod:`services.twin.release`) and the weld
switched off once it exceeds the release force, which the seed draws from
:data:`RELEASE_FORCE_RANGE_N`: when the plug comes out is not known in advance.
"""

from __future__ import annotations

import mujoco
import numpy as np

from common.messages import Fact
from common.robot.description import RobotDescription
from services.twin.outcomes import PlugOutcome
from services.twin.scenes.base import (
    TABLE,
    Part,
    PlugLink,
    Scene,
    SceneObject,
    add_object,
    compile_scene,
    new_spec,
    on_table,
)

__all__ = ["GOAL", "PLUG", "RELEASE_FORCE_RANGE_N", "SOCKET", "build"]

RELEASE_FORCE_RANGE_N = (20.0, 45.0)
"""Release forces are drawn uniformly from this range; the gripper (finger kp 100) holds up to about 65 N."""
PLUG_HEIGHT_M = 0.10
"""Height of the plug's axis above the table: room for the lower jaw under it."""
WELD_SOLREF = (0.004, 1.0)
WELD_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)
_SOCKET_HALF = (0.04, 0.06, 0.07)
_GRIP_HALF = (0.025, 0.012, 0.012)
_SEAT_GAP_M = 0.0005
_SOCKET_XY = (0.42, -0.15)

SOCKET = SceneObject(
    name="socket",
    parts=(Part("box", _SOCKET_HALF),),
    pos=on_table(*_SOCKET_XY, _SOCKET_HALF[2]),
    mount="mocap",
    rgba=(0.85, 0.85, 0.8, 1.0),
)
SEAT = (-_SOCKET_HALF[0] - _GRIP_HALF[0] - _SEAT_GAP_M, 0.0, PLUG_HEIGHT_M - _SOCKET_HALF[2])
"""The seated plug's position in the socket's frame: its grip against the socket's -x face."""
PLUG = SceneObject(
    name="plug",
    parts=(Part("box", _GRIP_HALF),),
    pos=tuple(float(v) for v in np.add(SOCKET.pos, SEAT)),
    mass=0.05,
    rgba=(0.15, 0.15, 0.15, 1.0),
)
GOAL = (Fact("disconnected", (PLUG.name,)),)
"""The task: the plug pulled out of its socket."""


def _add_weld(spec: mujoco.MjSpec, name: str) -> None:
    """Weld the plug to the socket where they start (a zero relative quaternion: from qpos0)."""
    weld = spec.add_equality(name=name)
    weld.type = mujoco.mjtEq.mjEQ_WELD
    weld.objtype = mujoco.mjtObj.mjOBJ_BODY
    weld.name1, weld.name2 = PLUG.name, SOCKET.name
    weld.data = np.array([0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0], dtype=float)
    weld.solref, weld.solimp = WELD_SOLREF, WELD_SOLIMP


def build(
    seed: int,
    robot: RobotDescription | None = None,
    *,
    release_range_n: tuple[float, float] = RELEASE_FORCE_RANGE_N,
) -> Scene:
    """The plug scene for ``seed``: the release force is the seed's randomness."""
    rng = np.random.default_rng(seed)
    link = PlugLink(PLUG.name, SOCKET.name, "plug_in_socket", float(rng.uniform(*release_range_n)))
    spec = new_spec("plug")
    for obj in (SOCKET, PLUG):
        add_object(spec, obj)
    _add_weld(spec, link.equality)
    model = compile_scene(spec, robot)
    objects = {o.name: o for o in (TABLE, SOCKET, PLUG)}
    return Scene("plug", seed, model, objects, PlugOutcome(link, SEAT), GOAL, robot, plugs=(link,))

"""A plug's weld that lets go when the measured pull on it exceeds its release force.

After every physics step the weld's translational constraint force (the
first three of its constraint rows, newtons in world axes; equality rows come
first in MuJoCo's constraint list) is read from ``efc_force``, and the part
of it that holds the plug against being drawn out of its socket is the pull:
the component along the socket's face normal the plug sits on. A push into
the socket or a shove sideways (a hand that comes back with its jaws shut)
pulls no plug out. Once the pull stays above the release force for
``hold_s`` (a short window, so a single contact impulse does not pull the
plug) the weld is switched off and the plug is free. The release force can be
changed during the episode (a fault injection).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from services.twin.scenes.base import PlugLink

__all__ = ["PlugRelease"]


class PlugRelease:
    """Watches one plug-socket weld and switches it off above ``force_n``."""

    def __init__(self, model: mujoco.MjModel, link: PlugLink) -> None:
        self.link = link
        self.force_n = link.release_force_n
        self.released_ns: int | None = None
        self._eq = model.equality(link.equality).id
        self._socket = model.body(link.socket).id
        self._out = _out_axis(model, model.body(link.plug).id, self._socket)
        self._hold_steps = max(1, round(link.hold_s / model.opt.timestep))
        self._above = 0

    def connected(self, data: mujoco.MjData) -> bool:
        return bool(data.eq_active[self._eq])

    def pull_n(self, data: mujoco.MjData) -> float:
        """The force (N) the weld exerts now against the plug coming out (negative: it is pushed in)."""
        rows = np.flatnonzero(data.efc_id[: data.ne] == self._eq)
        if not rows.size:
            return 0.0
        out = data.xmat[self._socket].reshape(3, 3) @ self._out
        return -float(data.efc_force[rows[0] : rows[0] + 3] @ out)

    def update(self, data: mujoco.MjData, time_ns: int) -> None:
        """Call after each step: release the plug once the pull stayed above the force long enough."""
        if not self.connected(data):
            return
        self._above = self._above + 1 if self.pull_n(data) > self.force_n else 0
        if self._above >= self._hold_steps:
            data.eq_active[self._eq] = 0
            self.released_ns = time_ns


def _out_axis(model: mujoco.MjModel, plug: int, socket: int) -> np.ndarray:
    """The way out of the socket, in its frame: the normal of the face the seated plug sits on
    (the socket's axis nearest to the plug's offset from it, as the model places them). Both are
    bodies of the world, so their model poses are world poses."""
    for body in (plug, socket):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body)
        if model.body_parentid[body] != 0:
            raise ValueError(f"the plug link's body {name} must be a child of the world (it is nested)")
    rotation = np.empty(9)
    mujoco.mju_quat2Mat(rotation, model.body_quat[socket])
    seat = rotation.reshape(3, 3).T @ (model.body_pos[plug] - model.body_pos[socket])
    axis = np.zeros(3)
    k = int(np.argmax(np.abs(seat)))
    axis[k] = math.copysign(1.0, seat[k])
    return axis

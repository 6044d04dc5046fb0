"""A plug's weld that lets go when the measured pull on it exceeds its release force.

After every physics step the weld's translational constraint force (the
first three of its constraint rows, newtons in world axes; equality rows come
first in MuJoCo's constraint list) is read from ``efc_force``; once it stays
above the release force for ``hold_s`` (a short window, so a single contact
impulse does not pull the plug) the weld is switched off and the plug is free.
The release force can be changed during the episode (a fault injection).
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
        self._hold_steps = max(1, round(link.hold_s / model.opt.timestep))
        self._above = 0

    def connected(self, data: mujoco.MjData) -> bool:
        return bool(data.eq_active[self._eq])

    def pull_n(self, data: mujoco.MjData) -> float:
        """Magnitude (N) of the force the weld exerts now to keep the plug seated."""
        rows = np.flatnonzero(data.efc_id[: data.ne] == self._eq)
        if not rows.size:
            return 0.0
        force = data.efc_force[rows[0] : rows[0] + 3]
        return math.sqrt(float(force @ force))

    def update(self, data: mujoco.MjData, time_ns: int) -> None:
        """Call after each step: release the plug once the pull stayed above the force long enough."""
        if not self.connected(data):
            return
        self._above = self._above + 1 if self.pull_n(data) > self.force_n else 0
        if self._above >= self._hold_steps:
            data.eq_active[self._eq] = 0
            self.released_ns = time_ns

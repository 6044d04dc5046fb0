"""What physically happened in an episode: each scene's measures and its success criterion.

Measured from MuJoCo's state, never from what the plan believes: granule
centres inside the target's cavity, the bottle's tilt and its distance to the
coaster's centre with a contact between them, the plug's weld switched off and
the plug drawn out of its seat.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import mujoco
import numpy as np

from services.twin.scenes.base import PlugLink, Vec

__all__ = ["CoasterOutcome", "PlugOutcome", "PourOutcome", "Region"]


@dataclass(frozen=True)
class Region:
    """A box (or, ``round``, an upright cylinder of radius ``half[0]``) fixed in ``body``'s frame."""

    body: str
    centre: Vec
    half: Vec
    round: bool = False

    def contains(self, model: mujoco.MjModel, data: mujoco.MjData, points: np.ndarray) -> np.ndarray:
        """Mask of the world ``points`` (n, 3) inside the region as the body is posed now."""
        body = model.body(self.body).id
        local = (points - data.xpos[body]) @ data.xmat[body].reshape(3, 3) - np.asarray(self.centre)
        half = np.asarray(self.half)
        height = np.abs(local[:, 2]) <= half[2]
        if self.round:
            return height & (np.hypot(local[:, 0], local[:, 1]) <= half[0])
        return height & np.all(np.abs(local[:, :2]) <= half[:2], axis=1)


@dataclass(frozen=True)
class PourOutcome:
    """Granules whose centre lies in the target's cavity; spilled = neither there nor in the container."""

    granules: tuple[str, ...]
    target: Region
    container: Region
    min_fraction: float = 0.9
    names = ("granules_in_target", "granules_spilled", "granules_total", "fraction")

    def measure(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        ids = [model.body(g).id for g in self.granules]
        points = data.xpos[ids]
        inside = self.target.contains(model, data, points)
        kept = self.container.contains(model, data, points) & ~inside
        total = len(ids)
        return {
            "granules_in_target": float(inside.sum()),
            "granules_spilled": float(total - inside.sum() - kept.sum()),
            "granules_total": float(total),
            "fraction": float(inside.sum()) / total if total else 0.0,
        }

    def success(self, measures: Mapping[str, float]) -> bool:
        return measures["fraction"] >= self.min_fraction


@dataclass(frozen=True)
class CoasterOutcome:
    """The bottle upright (within ``max_tilt_deg``) on the coaster, centres within ``tolerance_m``."""

    bottle: str
    coaster: str
    tolerance_m: float = 0.01
    max_tilt_deg: float = 10.0
    names = ("bottle_upright", "bottle_coaster_distance_m", "bottle_on_coaster")

    def measure(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        bottle, coaster = model.body(self.bottle).id, model.body(self.coaster).id
        axis_z = data.xmat[bottle].reshape(3, 3)[2, 2]
        distance = np.linalg.norm(data.xpos[bottle, :2] - data.xpos[coaster, :2])
        return {
            "bottle_upright": float(axis_z >= np.cos(np.deg2rad(self.max_tilt_deg))),
            "bottle_coaster_distance_m": float(distance),
            "bottle_on_coaster": float(_bodies_touch(model, data, bottle, coaster)),
        }

    def success(self, measures: Mapping[str, float]) -> bool:
        return bool(
            measures["bottle_upright"]
            and measures["bottle_on_coaster"]
            and measures["bottle_coaster_distance_m"] <= self.tolerance_m
        )


@dataclass(frozen=True)
class PlugOutcome:
    """The plug out: its weld released and the plug at least ``min_travel_m`` from its seat.

    The weld is the socket's hold; once it lets go the plug is free. The travel only tells a plug that
    came away from one whose weld went while it stayed put: a pull that stops as the plug comes free
    (the disconnect RT's early end) leaves it 7 to 12 mm out, by how hard it held.
    """

    link: PlugLink
    seat: Vec
    """The plug's seated position in the socket's frame."""
    min_travel_m: float = 0.005
    names = ("plug_disconnected", "plug_travel_m")

    def measure(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        plug, socket = model.body(self.link.plug).id, model.body(self.link.socket).id
        local = (data.xpos[plug] - data.xpos[socket]) @ data.xmat[socket].reshape(3, 3)
        travel = float(np.linalg.norm(local - np.asarray(self.seat)))
        released = not data.eq_active[model.equality(self.link.equality).id]
        return {"plug_disconnected": float(released and travel >= self.min_travel_m), "plug_travel_m": travel}

    def success(self, measures: Mapping[str, float]) -> bool:
        return bool(measures["plug_disconnected"])


def _bodies_touch(model: mujoco.MjModel, data: mujoco.MjData, a: int, b: int) -> bool:
    bodies = model.geom_bodyid[data.contact.geom[: data.ncon]]
    return bool(
        (((bodies[:, 0] == a) & (bodies[:, 1] == b)) | ((bodies[:, 0] == b) & (bodies[:, 1] == a))).any()
    )

"""Observation noise: what a real robot's encoders and pose estimates add to the truth.

Gaussian, drawn from the sim's seeded generator, so two runs of one seed see
the same noise. The defaults are realistic for a tabletop setup (a millimetre
and about a third of a degree for object and hand poses from perception and
kinematic calibration, a tenth of a milliradian for joint encoders); zeros
turn a channel off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.messages import SetNoise
from services.twin.errors import InjectionError

__all__ = ["Noise"]


@dataclass(frozen=True)
class Noise:
    """Standard deviations of the observation noise."""

    position_m: float = 0.001
    orientation_rad: float = 0.005
    joint_rad: float = 0.0001

    def __post_init__(self) -> None:
        for name in ("position_m", "orientation_rad", "joint_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise InjectionError(
                    f"noise {name} must be a finite standard deviation in [0, 1], got {value}"
                )

    @classmethod
    def off(cls) -> Noise:
        return cls(0.0, 0.0, 0.0)

    @classmethod
    def from_message(cls, msg: SetNoise) -> Noise:
        return cls(msg.position_m, msg.orientation_rad, msg.joint_rad)

    def positions(self, rng: np.random.Generator, points: np.ndarray) -> np.ndarray:
        """``points`` (n, 3) with position noise."""
        return points + rng.normal(0.0, self.position_m, points.shape) if self.position_m else points

    def quaternions(self, rng: np.random.Generator, quats: np.ndarray) -> np.ndarray:
        """``quats`` (n, 4) each turned by a small random rotation (world frame)."""
        if not self.orientation_rad:
            return quats
        rotvec = rng.normal(0.0, self.orientation_rad, (len(quats), 3))
        angle = np.sqrt((rotvec * rotvec).sum(axis=1, keepdims=True))
        turn = np.hstack([np.cos(angle / 2), 0.5 * np.sinc(angle / (2 * np.pi)) * rotvec])
        return _quat_mul(turn, quats)

    def joints(self, rng: np.random.Generator, q: np.ndarray) -> np.ndarray:
        return q + rng.normal(0.0, self.joint_rad, q.shape) if self.joint_rad else q


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton product of (n, 4) quaternion arrays."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=1,
    )

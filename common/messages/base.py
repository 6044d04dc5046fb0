"""Primitives shared by every message: time, header, geometry, symbolic facts.

Conventions, stated once for the whole system:

* Time is simulation time in integer nanoseconds (``stamp_ns``); the twin's clock
  is the system's clock. Wall time never appears in a contract except where a
  field says so.
* Positions are metres, angles radians, forces newtons, torques newton-metres.
* Quaternions are ``(w, x, y, z)``, Hamilton convention, as in MuJoCo.
* Every float on the wire is finite: decoding rejects NaN and infinities.
"""

from __future__ import annotations

import math
import sys
from typing import Annotated

import msgspec

__all__ = [
    "Fact",
    "Finite",
    "Header",
    "Pose",
    "Quat",
    "Vec3",
]

FLOAT_MAX = sys.float_info.max

Finite = Annotated[
    float,
    msgspec.Meta(
        ge=-FLOAT_MAX, le=FLOAT_MAX, description="A finite number (NaN and infinities are refused)."
    ),
]
"""A float that must be finite. NaN fails both bounds, so msgspec refuses it in C."""

NonNegInt = Annotated[int, msgspec.Meta(ge=0)]


class Header(msgspec.Struct, frozen=True):
    """Who sent a message, its place in the sender's sequence, and its sim time."""

    robot: str
    seq: NonNegInt
    stamp_ns: NonNegInt


class Vec3(msgspec.Struct, frozen=True, array_like=True):
    """A point or direction in metres, encoded compactly as ``[x, y, z]``."""

    x: Finite = 0.0
    y: Finite = 0.0
    z: Finite = 0.0


UNIT_TOLERANCE = 1e-3
"""How far a quaternion's norm may be from 1 (float32 round trips, sums of noisy rotations)."""


class Quat(msgspec.Struct, frozen=True, array_like=True):
    """A rotation as a unit quaternion, encoded as ``[w, x, y, z]``; one whose norm is off 1 by more
    than :data:`UNIT_TOLERANCE` is refused (decoding it fails), since no rotation has it."""

    w: Finite = 1.0
    x: Finite = 0.0
    y: Finite = 0.0
    z: Finite = 0.0

    def __post_init__(self) -> None:
        norm = math.sqrt(self.w * self.w + self.x * self.x + self.y * self.y + self.z * self.z)
        if not abs(norm - 1.0) <= UNIT_TOLERANCE:
            raise ValueError(f"a quaternion must be of unit length, this one's norm is {norm:.6g}")


class Pose(msgspec.Struct, frozen=True):
    """A rigid transform: the pose of a child frame expressed in a parent frame."""

    position: Vec3 = Vec3()
    orientation: Quat = Quat()


class Fact(msgspec.Struct, frozen=True):
    """A ground symbolic literal such as ``bound(container, right)``.

    ``value=False`` states the negation, so preconditions and effects can say
    ``not connected(plug, socket)`` with the same type.
    """

    predicate: str
    args: tuple[str, ...] = ()
    value: bool = True

    def __str__(self) -> str:
        atom = f"{self.predicate}({', '.join(self.args)})"
        return atom if self.value else f"not {atom}"

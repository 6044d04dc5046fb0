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


class Quat(msgspec.Struct, frozen=True, array_like=True):
    """A rotation as a unit quaternion, encoded as ``[w, x, y, z]``."""

    w: Finite = 1.0
    x: Finite = 0.0
    y: Finite = 0.0
    z: Finite = 0.0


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

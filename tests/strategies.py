"""Hypothesis strategies for every wire type, derived from msgspec's type information.

Deriving from ``msgspec.inspect`` means a new message type or field is covered
by the property tests without anyone writing a strategy for it. Types whose
``__post_init__`` ties fields together get hand-written strategies.
"""

from __future__ import annotations

import math
from functools import cache
from typing import Any

import msgspec
import msgspec.inspect as mi
from hypothesis import strategies as st

from common.messages import (
    BodyGeom,
    JointState,
    JointTrajectory,
    ObjectDescription,
    ObjectPart,
    Quat,
    TrajectoryPoint,
)
from common.messages.world import SIZES

__all__ = ["message", "strategy_for"]

names = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_0123456789", min_size=1, max_size=8)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
small_lists = {"max_size": 3}


def _int(t: mi.IntType) -> st.SearchStrategy[int]:
    lo = t.ge if t.ge is not None else (t.gt + 1 if t.gt is not None else -(2**63))
    hi = t.le if t.le is not None else (t.lt - 1 if t.lt is not None else 2**63 - 1)
    return st.integers(lo, hi)


def _float(t: mi.FloatType) -> st.SearchStrategy[float]:
    return st.floats(
        min_value=t.ge if t.ge is not None else t.gt,
        max_value=t.le if t.le is not None else t.lt,
        exclude_min=t.gt is not None,
        exclude_max=t.lt is not None,
        allow_nan=False,
        allow_infinity=False,
    )


def _struct(t: mi.StructType) -> st.SearchStrategy[msgspec.Struct]:
    special = _SPECIAL.get(t.cls)
    if special is not None:
        return special()
    fields = {f.name: _from_info(f.type) for f in t.fields}
    return st.builds(t.cls, **fields)


def _from_info(t: mi.Type) -> st.SearchStrategy[Any]:
    match t:
        case mi.Metadata():
            return _from_info(t.type)
        case mi.StructType():
            return st.deferred(lambda: _struct(t))
        case mi.StrType():
            return names
        case mi.IntType():
            return _int(t)
        case mi.FloatType():
            return _float(t)
        case mi.BoolType():
            return st.booleans()
        case mi.NoneType():
            return st.none()
        case mi.LiteralType():
            return st.sampled_from(t.values)
        case mi.ListType():
            return st.lists(_from_info(t.item_type), **small_lists)
        case mi.VarTupleType():
            return st.lists(_from_info(t.item_type), **small_lists).map(tuple)
        case mi.DictType():
            return st.dictionaries(_from_info(t.key_type), _from_info(t.value_type), **small_lists)
        case mi.UnionType():
            return st.one_of([_from_info(u) for u in t.types])
    raise TypeError(f"no strategy for {t!r}; extend tests/strategies.py")


@st.composite
def _joint_state(draw: st.DrawFn) -> JointState:
    joint_names = draw(st.lists(names, **small_lists))
    n = len(joint_names)
    return JointState(
        names=joint_names,
        positions=draw(st.lists(finite, min_size=n, max_size=n)),
        velocities=draw(st.lists(finite, min_size=n, max_size=n)),
        efforts=draw(st.just([]) | st.lists(finite, min_size=n, max_size=n)),
    )


@st.composite
def _trajectory(draw: st.DrawFn) -> JointTrajectory:
    joint_names = draw(st.lists(names, min_size=1, **small_lists))
    n = len(joint_names)
    steps = draw(st.lists(st.integers(1, 10**9), min_size=1, max_size=4))
    times = [sum(steps[: i + 1]) for i in range(len(steps))]
    points = [
        TrajectoryPoint(t, draw(st.lists(finite, min_size=n, max_size=n)), draw(st.just([]))) for t in times
    ]
    return JointTrajectory(joint_names=joint_names, points=points)


def _sized(cls: type) -> st.SearchStrategy[Any]:
    """A shaped type whose ``size`` holds its shape's count of non-negative numbers."""
    info = mi.type_info(cls)
    fields = {f.name: _from_info(f.type) for f in info.fields if f.name not in ("shape", "size")}
    shapes = next(f.type for f in info.fields if f.name == "shape").values

    @st.composite
    def build(draw: st.DrawFn) -> Any:
        shape = draw(st.sampled_from(shapes))
        n = SIZES[shape]
        size = draw(st.lists(st.floats(0, 1e6), min_size=n, max_size=n))
        return cls(shape=shape, size=size, **{name: draw(f) for name, f in fields.items()})

    return build()


@st.composite
def _unit_quat(draw: st.DrawFn) -> Quat:
    """A rotation: four components of a random direction in R^4, normalised."""
    parts = draw(
        st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(lambda v: sum(x * x for x in v) > 1e-6)
    )
    norm = math.sqrt(sum(x * x for x in parts))
    return Quat(*(x / norm for x in parts))


_SPECIAL = {
    Quat: _unit_quat,
    JointState: _joint_state,
    JointTrajectory: _trajectory,
    ObjectPart: lambda: _sized(ObjectPart),
    ObjectDescription: lambda: _sized(ObjectDescription),
    BodyGeom: lambda: _sized(BodyGeom),
}


@cache
def strategy_for(type_: type) -> st.SearchStrategy[Any]:
    """A strategy producing valid instances of any wire type."""
    return _from_info(mi.type_info(type_))


def message(type_: type) -> st.SearchStrategy[Any]:
    return strategy_for(type_)

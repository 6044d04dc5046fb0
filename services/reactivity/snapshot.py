"""One observed sample with everything monitors compare it to, and the pose tables they read.

Monitoring functions evaluate all their instances at once, so poses are read
into arrays: a :class:`PoseTable` holds one row ``[x, y, z, qw, qx, qy, qz]``
per name. Tables are cached between samples and rebuilt only when their
mapping changed; ``version`` changes only when the *names* changed, so a
function can keep its row indices across samples.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import NamedTuple

import numpy as np
from msgspec.structs import astuple

from common.messages import DetectorVerdict, ExpectedState, ObservedState, Pose
from services.reactivity.conditions import FactIndex

__all__ = ["PoseTable", "Snapshot", "TableCache", "pose_table"]


class PoseTable(NamedTuple):
    """Poses by name: ``rows[name]`` indexes ``poses`` (M, 7); ``version`` identifies the names."""

    rows: dict[str, int]
    poses: np.ndarray
    version: int

    def take(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        present = idx >= 0
        if len(self.poses) == 0:
            return np.full((len(idx), 7), np.nan), present
        out = self.poses[np.where(present, idx, 0)]
        out[~present] = np.nan
        return out, present


def pose_table(mapping: Mapping[str, Pose], version: int = 0) -> PoseTable:
    flat: list[float] = []
    extend = flat.extend
    for pose in mapping.values():
        extend(astuple(pose.position))
        extend(astuple(pose.orientation))
    poses = np.array(flat, dtype=float).reshape(-1, 7)
    return PoseTable({name: i for i, name in enumerate(mapping)}, poses, version)


class TableCache:
    """The table of the latest mapping seen under one name (``observed.objects``, ...).

    A table is reused while it comes from the same message, or from an equal mapping.
    """

    def __init__(self) -> None:
        self._last: dict[str, tuple[Mapping[str, Pose], PoseTable]] = {}
        self._sources: dict[str, object] = {}
        self._versions = 0

    def get(self, name: str, source: object, mapping: Callable[[], Mapping[str, Pose]]) -> PoseTable:
        last = self._last.get(name)
        if last is not None and self._sources.get(name) is source:
            return last[1]
        self._sources[name] = source
        return self._table(name, mapping())

    def _table(self, name: str, mapping: Mapping[str, Pose]) -> PoseTable:
        last = self._last.get(name)
        if last is not None and (last[0] is mapping or last[0] == mapping):
            return last[1]
        if last is not None and list(last[1].rows) == list(mapping):
            version = last[1].version
        else:
            self._versions += 1
            version = self._versions
        table = pose_table(mapping, version)
        self._last[name] = (mapping, table)
        return table


class Snapshot:
    """The sample at sim time ``now_ns``: observed and expected state, views, latest verdicts."""

    def __init__(
        self,
        observed: ObservedState,
        expected: ExpectedState,
        views: dict[str, FactIndex],
        verdicts: Mapping[str, DetectorVerdict],
        tables: TableCache,
    ) -> None:
        self.now_ns = observed.header.stamp_ns
        self.observed = observed
        self.expected = expected
        self.views = views
        self.verdicts = verdicts
        self._tables = tables

    def table(self, name: str) -> PoseTable:
        """``observed.objects``, ``observed.end_effectors``, ``expected.objects``,
        ``expected.commanded_ee`` or ``expected.in_hand`` (the in-hand transforms)."""
        source, field = name.split(".")
        message = self.observed if source == "observed" else self.expected
        if name == "expected.in_hand":
            return self._tables.get(
                name, message, lambda: {k: v.transform for k, v in message.in_hand.items()}
            )
        return self._tables.get(name, message, lambda: getattr(message, field))

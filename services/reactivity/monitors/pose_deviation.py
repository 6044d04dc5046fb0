"""``pose_deviation``: an object (or hand) is where the plan expects it, within a tolerance.

States: ``object_pose(o)`` (world pose of ``o`` vs the plan's), ``in_hand(o, h)``
(``o`` vs where the planned grasp puts it in hand ``h`` as observed now: the
hand's pose composed with the grasp transform, so the error is the object's
slip in the hand) and ``ee_pose(h)`` (end effector vs its commanded pose).
Every pose in a trigger is in the world frame. It triggers when the
position or orientation error is above its tolerance for ``debounce_s``; it
counts as clear again only below ``release_ratio`` times the tolerances, so
noise around the threshold neither fires it nor resets its timer.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from services.reactivity.conditions import Condition, Literal
from services.reactivity.geometry import angle_between, columns, compose, distance, distances, offset, to_pose
from services.reactivity.monitors.base import Context, Measure, MonitorFunction, Param, single_atom
from services.reactivity.snapshot import PoseTable, Snapshot

__all__ = ["PoseDeviation"]

STATES = {"object_pose": ("object",), "in_hand": ("object", "hand"), "ee_pose": ("hand",)}
_SOURCES = {
    "object_pose": ("observed.objects", "expected.objects"),
    "ee_pose": ("observed.end_effectors", "expected.commanded_ee"),
    "in_hand": ("observed.objects", "expected.in_hand"),
}


class _Rows:
    """Row indices of one name list in one table, kept while the table's names stay the same."""

    def __init__(self, names: list[str]) -> None:
        self.names = names
        self._version = -1
        self._idx = np.empty(0, dtype=np.intp)
        self._complete = False

    def gather(self, table: PoseTable) -> np.ndarray:
        """``(k, 7)`` rows for the names, NaN where a name is missing from the table."""
        if table.version != self._version:
            self._idx = np.array([table.rows.get(n, -1) for n in self.names], dtype=np.intp)
            self._complete = bool(np.all(self._idx >= 0))
            self._version = table.version
        return table.poses[self._idx] if self._complete else table.take(self._idx)[0]


class _Group:
    """The instances reading one kind of state: the names they read."""

    def __init__(self, kind: str, args: list[tuple[str, ...]]) -> None:
        self.kind = kind
        self.subjects = [a[0] for a in args]
        self.observed = _Rows(self.subjects)
        self.expected = _Rows(self.subjects)
        self.hands = _Rows([a[1] for a in args]) if kind == "in_hand" else None

    def poses(self, snap: Snapshot) -> tuple[np.ndarray, np.ndarray]:
        """Observed and expected world poses; an object in hand is expected at hand · grasp."""
        observed_name, expected_name = _SOURCES[self.kind]
        seen = self.observed.gather(snap.table(observed_name))
        want = self.expected.gather(snap.table(expected_name))
        if self.hands is not None:
            want = compose(self.hands.gather(snap.table("observed.end_effectors")), want)
        return seen, want


class _Prepared:
    """Instances grouped by state kind; groups are evaluated in one batch, in group order.

    ``order[row]`` is where instance ``row`` sits in that batch.
    """

    def __init__(self, states: list[tuple[Literal, ...]]) -> None:
        by_kind: dict[str, tuple[list[int], list[tuple[str, ...]]]] = {}
        for row, (lit,) in enumerate(states):
            rows, args = by_kind.setdefault(lit.atom.predicate, ([], []))
            rows.append(row)
            args.append(tuple(str(a) for a in lit.atom.args))
        self.groups = [_Group(kind, args) for kind, (_rows, args) in by_kind.items()]
        batch = [row for rows, _args in by_kind.values() for row in rows]
        self.order = np.argsort(np.array(batch, dtype=np.intp)) if batch else np.empty(0, dtype=np.intp)
        self.in_order = batch == sorted(batch)
        self.subjects = [name for g in self.groups for name in g.subjects]
        self.kinds = [g.kind for g in self.groups for _ in g.subjects]
        self.seen = np.empty((0, 7))
        self.want = np.empty((0, 7))
        self._tolerances: tuple[np.ndarray, ...] = ()
        self._cosines: tuple[np.ndarray, np.ndarray] = (np.empty(0), np.empty(0))

    def cosines(self, tol: np.ndarray, ratio: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``cos(tol / 2)`` and ``cos(ratio * tol / 2)``, recomputed only when the parameters change."""
        if len(self._tolerances) != 2 or self._tolerances[0] is not tol or self._tolerances[1] is not ratio:
            self._tolerances = (tol, ratio)
            self._cosines = (np.cos(tol / 2), np.cos(ratio * tol / 2))
        return self._cosines


class PoseDeviation(MonitorFunction):
    name = "pose_deviation"
    summary = "position/orientation of an object, an object in hand, or a hand against the plan"
    params: ClassVar[dict[str, Param]] = {
        "position_m": Param(None, "position tolerance (m)", 0, 10),
        "orientation_rad": Param(np.pi, "orientation tolerance (rad); π ignores orientation", 0, np.pi),
        "release_ratio": Param(0.8, "clear again below this fraction of the tolerances (hysteresis)", 0, 1),
    }

    @classmethod
    def check_state(cls, state: Condition) -> None:
        single_atom(state, STATES, cls.name)

    def prepare(self, states: list[tuple[Literal, ...]]) -> _Prepared:
        return _Prepared(states)

    def measure(
        self, prepared: _Prepared, snap: Snapshot, params: dict[str, np.ndarray], memory: np.ndarray
    ) -> Measure:
        parts = [g.poses(snap) for g in prepared.groups]
        if len(parts) == 1:
            prepared.seen, prepared.want = parts[0]
        else:
            prepared.seen = np.concatenate([seen for seen, _ in parts])
            prepared.want = np.concatenate([want for _, want in parts])
        position, cosine = distances(prepared.seen, prepared.want)
        if not prepared.in_order:
            position, cosine = position[prepared.order], cosine[prepared.order]
        tol_p, ratio = params["position_m"], params["release_ratio"]
        cos_tol, cos_release = prepared.cosines(params["orientation_rad"], ratio)
        violated = (position > tol_p) | (cosine < cos_tol)  # NaN (no data) compares False
        clear = (position <= tol_p * ratio) & (cosine >= cos_release)
        return Measure(position, tol_p, violated, clear)

    def context(self, prepared: _Prepared, snap: Snapshot, row: int) -> Context:
        at = int(prepared.order[row])
        seen, want = prepared.seen[at : at + 1], prepared.want[at : at + 1]
        metres = float(distance(columns(seen), columns(want))[0])
        radians = float(angle_between(columns(seen), columns(want))[0])
        name = prepared.subjects[at]
        where = {"object_pose": "", "in_hand": " in its hand", "ee_pose": " (end effector)"}[
            prepared.kinds[at]
        ]
        observed, expected = to_pose(columns(seen), 0), to_pose(columns(want), 0)
        return Context(
            detail=f"{name}{where} is {metres:.4f} m and {radians:.3f} rad from where the plan expects it",
            observed={name: observed},
            expected={name: expected},
            offsets={name: offset(observed, expected)},
        )

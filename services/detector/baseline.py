"""The rule-based baseline the learned detector is compared with: symbolic effect checks on chosen features.

After the second seed's comparison (in the spirit of Konidaris et al. 2018, symbols grounded in the
observed state): each basic action has a few effect checks, each a number computed from the feature
vector at the execution's first and last sample (names from :mod:`.features`), which an action that
did what it should keeps below (or above) a threshold:

==========  ===========================================================================================
label       checks
==========  ===========================================================================================
move        ``tracking``: the largest hand tracking error at the end; ``pushed``: how far the object moved
            (the less of in the world and in the hand nearest it at the start)
pick        ``near_hand``: the object ends near a hand; ``rose``: it rose
transport   ``in_hand``: near a hand at the end; ``slid``/``turned``: how far it moved and turned in the hand
            that held it at the start
place       ``released``: far from both hands; ``on_target``: horizontal distance to the target;
            ``upright``: its tilt from vertical
pour        ``rolled``: how far the holding hand turned; ``held``: still near a hand; ``over_target``:
            horizontal distance to the target
pull        ``drawn``: how much farther the object (the plug) is from its target (the socket) at the end
handover    ``taker_holds``: near the other hand at the end; ``giver_free``: far from the giver's
==========  ===========================================================================================

Every label but ``move`` also needs the object observed at both ends (``object.present``): an execution
that lost sight of it failed, whatever its checks say.

The thresholds are not hand-set: :meth:`Baseline.fit` takes, per label and object, the ``quantile`` of
each check's values over the TRAINING data's successful executions (the upper quantile for a "below"
check, the lower for an "above" one): learned symbols. An object with fewer than ``min_group``
successes uses the label's thresholds over every object. The failure probability is a logistic of the
worst margin, each margin normalised by the spread of its check over the successes, so it ranks
executions for an AUROC; the execution is flagged when some check is past its threshold.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

from services.detector.errors import DatasetError, DetectorError

__all__ = ["CHECKS", "Baseline", "Check", "check_values"]

_XYZ = ("x", "y", "z")
_QUAT = ("qw", "qx", "qy", "qz")
_SCALE_FLOOR = 1e-3
"""The least spread a check's margin is divided by (m or rad): a check constant over the successes
(``seen``) must not divide by zero."""


class _Ends:
    """The features at an execution's first (``s``) and last (``e``) sample, read by name, (N,) each."""

    def __init__(self, names: Sequence[str], start: np.ndarray, end: np.ndarray) -> None:
        self.index = {name: i for i, name in enumerate(names)}
        self.start, self.end = start, end
        self.hands = tuple(n.removeprefix("object_in_")[:-2] for n in names if _is_hand_x(n))

    def get(self, name: str, at: str) -> np.ndarray:
        if name not in self.index:
            raise DatasetError(f"the baseline needs feature {name!r}, which the data does not have")
        return (self.start if at == "s" else self.end)[:, self.index[name]].astype(float)

    def vec(self, prefix: str, parts: Sequence[str], at: str) -> np.ndarray:
        return np.stack([self.get(f"{prefix}.{p}", at) for p in parts], axis=1)

    def in_hand(self, hand: str, at: str) -> np.ndarray:
        """The object's distance from ``hand``'s grasp site."""
        return np.linalg.norm(self.vec(f"object_in_{hand}", _XYZ, at), axis=1)

    def nearest(self, at: str) -> np.ndarray:
        """(N, hands) the object's distance from each hand."""
        return np.stack([self.in_hand(h, at) for h in self.hands], axis=1)

    def holder(self) -> np.ndarray:
        """The hand (index into :attr:`hands`) the object was nearest at the start: the one holding it."""
        return self.nearest("s").argmin(axis=1)

    def of_hand(self, values: Callable[[str], np.ndarray], hand: np.ndarray) -> np.ndarray:
        table = np.stack([values(h) for h in self.hands], axis=1)
        return table[np.arange(len(hand)), hand]


def _is_hand_x(name: str) -> bool:
    return name.startswith("object_in_") and name.endswith(".x")


def _angle(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """The rotation angle between unit quaternions (rows), in rad."""
    dot = np.abs((q1 * q2).sum(axis=1)) / (np.linalg.norm(q1, axis=1) * np.linalg.norm(q2, axis=1) + 1e-12)
    return 2 * np.arccos(np.clip(dot, 0.0, 1.0))


def _tilt(q: np.ndarray) -> np.ndarray:
    """The angle between the body's z axis and the world's, in rad."""
    unit = q / (np.linalg.norm(q, axis=1, keepdims=True) + 1e-12)
    x, y = unit[:, 1], unit[:, 2]
    return np.arccos(np.clip(1 - 2 * (x * x + y * y), -1.0, 1.0))


def _horizontal(f: _Ends, name: str) -> np.ndarray:
    return np.linalg.norm(f.vec(name, ("x", "y"), "e"), axis=1)


def _slid(f: _Ends) -> np.ndarray:
    def moved(hand: str) -> np.ndarray:
        name = f"object_in_{hand}"
        return np.linalg.norm(f.vec(name, _XYZ, "e") - f.vec(name, _XYZ, "s"), axis=1)

    return f.of_hand(moved, f.holder())


def _turned(f: _Ends) -> np.ndarray:
    def turned(hand: str) -> np.ndarray:
        name = f"object_in_{hand}"
        return _angle(f.vec(name, _QUAT, "s"), f.vec(name, _QUAT, "e"))

    return f.of_hand(turned, f.holder())


def _rolled(f: _Ends) -> np.ndarray:
    return f.of_hand(lambda h: _angle(f.vec(h, _QUAT, "s"), f.vec(h, _QUAT, "e")), f.holder())


def _taker(f: _Ends) -> np.ndarray:
    """The distance from the hand that did not hold it at the start (two hands: the other one)."""
    d = f.nearest("e")
    d[np.arange(len(d)), f.holder()] = np.inf
    return d.min(axis=1)


def _giver(f: _Ends) -> np.ndarray:
    return f.nearest("e")[np.arange(len(f.start)), f.holder()]


def _drawn(f: _Ends) -> np.ndarray:
    start, end = (np.linalg.norm(f.vec("target_from_object", _XYZ, at), axis=1) for at in "se")
    return end - start


def _pushed(f: _Ends) -> np.ndarray:
    """How far the object moved, in the world and in the hand nearest it at the start, whichever is less:
    a free object left alone stays put in the world, a held one in its hand; a pushed one moves in both."""
    world = np.linalg.norm(f.vec("object", _XYZ, "e") - f.vec("object", _XYZ, "s"), axis=1)
    return np.minimum(world, _slid(f))


def _tracking(f: _Ends) -> np.ndarray:
    return np.max([f.get(f"{hand}.tracking", "e") for hand in f.hands], axis=0)


class Check(NamedTuple):
    """One effect check: its name, whether success keeps it ``below`` (else above) its threshold, and
    how its value is computed from an execution's first and last feature vectors."""

    name: str
    below: bool
    value: Callable[[_Ends], np.ndarray]


CHECKS: dict[str, tuple[Check, ...]] = {
    "move": (Check("tracking", True, _tracking), Check("pushed", True, _pushed)),
    "pick": (
        Check("near_hand", True, lambda f: f.nearest("e").min(axis=1)),
        Check("rose", False, lambda f: f.get("object.z", "e") - f.get("object.z", "s")),
    ),
    "transport": (
        Check("in_hand", True, lambda f: f.nearest("e").min(axis=1)),
        Check("slid", True, _slid),
        Check("turned", True, _turned),
    ),
    "place": (
        Check("released", False, lambda f: f.nearest("e").min(axis=1)),
        Check("on_target", True, lambda f: _horizontal(f, "target_from_object")),
        Check("upright", True, lambda f: _tilt(f.vec("object", _QUAT, "e"))),
    ),
    "pour": (
        Check("rolled", False, _rolled),
        Check("held", True, lambda f: f.nearest("e").min(axis=1)),
        Check("over_target", True, lambda f: _horizontal(f, "target_from_object")),
    ),
    "pull": (Check("drawn", False, _drawn),),
    "handover": (Check("taker_holds", True, _taker), Check("giver_free", False, _giver)),
}
_NEEDS_OBJECT = frozenset(CHECKS) - {"move"}


def check_values(label: str, names: Sequence[str], start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """(N, checks) values of ``label``'s checks for N executions' first and last vectors (N, F)."""
    if label not in CHECKS:
        raise DetectorError(f"the baseline has no checks for label {label!r}; it checks {', '.join(CHECKS)}")
    start, end = np.atleast_2d(start), np.atleast_2d(end)
    if start.shape != end.shape or start.shape[1] != len(names):
        raise DatasetError(
            f"start and end must be (N, {len(names)}) feature vectors; got {start.shape} and {end.shape}"
        )
    ends = _Ends(names, start, end)
    return np.stack([check.value(ends) for check in CHECKS[label]], axis=1)


class _Fitted(NamedTuple):
    threshold: np.ndarray
    scale: np.ndarray
    n: int


class Baseline:
    """Effect-check thresholds per (label, object), fitted from successful executions (module docstring)."""

    def __init__(self, names: Sequence[str], *, quantile: float = 0.98, min_group: int = 5) -> None:
        if not 0.5 <= quantile < 1.0 or min_group < 1:
            raise DetectorError(
                f"quantile must lie in [0.5, 1) and min_group be >= 1; got {quantile}, {min_group}"
            )
        self.names = tuple(names)
        self.quantile, self.min_group = quantile, min_group
        self.fitted: dict[tuple[str, str], _Fitted] = {}

    def _fit_one(self, label: str, values: np.ndarray) -> _Fitted:
        below = np.array([c.below for c in CHECKS[label]])
        threshold = np.where(
            below, np.quantile(values, self.quantile, axis=0), np.quantile(values, 1 - self.quantile, axis=0)
        )
        return _Fitted(threshold, np.maximum(values.std(axis=0), _SCALE_FLOOR), len(values))

    def fit(
        self,
        start: np.ndarray,
        end: np.ndarray,
        labels: Sequence[str],
        objects: Sequence[str],
        success: np.ndarray,
    ) -> Baseline:
        """Fit from N training executions: first and last vectors (N, F), label, object and success each."""
        labels, objects, success = np.asarray(labels), np.asarray(objects), np.asarray(success, dtype=bool)
        for label in sorted(set(labels.tolist()) & set(CHECKS)):
            mine = (labels == label) & success
            if not mine.any():
                continue
            values = check_values(label, self.names, start[mine], end[mine])
            self.fitted[(label, "")] = self._fit_one(label, values)
            for obj in sorted(set(objects[mine].tolist())):
                group = objects[mine] == obj
                if obj and group.sum() >= self.min_group:
                    self.fitted[(label, obj)] = self._fit_one(label, values[group])
        return self

    def margins(self, label: str, obj: str, start: np.ndarray, end: np.ndarray) -> np.ndarray:
        """(N, checks) normalised margins: positive inside the threshold, negative past it."""
        fitted = self.fitted.get((label, obj)) or self.fitted.get((label, ""))
        if fitted is None:
            raise DetectorError(f"the baseline was fitted on no successful {label!r} execution")
        values = check_values(label, self.names, start, end)
        below = np.array([c.below for c in CHECKS[label]])
        return np.where(below, fitted.threshold - values, values - fitted.threshold) / fitted.scale

    def p_failure(self, label: str, obj: str, start: np.ndarray, end: np.ndarray) -> np.ndarray:
        """(N,) a failure probability from the worst margin: above 0.5 when a check is past its threshold."""
        worst = self.margins(label, obj, start, end).min(axis=1)
        if label in _NEEDS_OBJECT:
            ends = _Ends(self.names, np.atleast_2d(start), np.atleast_2d(end))
            seen = (ends.get("object.present", "s") > 0.5) & (ends.get("object.present", "e") > 0.5)
            worst = np.where(seen, worst, -np.inf)
        return 1.0 / (1.0 + np.exp(np.clip(worst, -50.0, 50.0)))

    def describe(self) -> dict[str, Any]:
        """The fitted thresholds, JSON-able: ``{label: {object or "*": {check: threshold}}}``."""
        out: dict[str, Any] = {}
        for (label, obj), fitted in sorted(self.fitted.items()):
            checks = {
                c.name: round(float(t), 4) for c, t in zip(CHECKS[label], fitted.threshold, strict=True)
            }
            out.setdefault(label, {})[obj or "*"] = {**checks, "successes": fitted.n}
        return out

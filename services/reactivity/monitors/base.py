"""What a monitoring function is: parameters it takes, states it reads, a batched measurement.

A function evaluates *all* its instances on a sample at once: it gets the
instances' grounded states once (``prepare``, when the set of instances
changes) and, per sample, parameter columns (one array per parameter) and a
per-instance ``memory`` array it may update (the peak of a signal, say). It
answers with a :class:`Measure`; debouncing in sim time, arming and
re-arming are the bank's job, the same for every function.

A function that reads one atom may let a state add conditions after it
(``ee_lag(?hand) and observed: not connected(?p, ?s)``): it then counts a
violation only on samples where they hold (:class:`Conditions`), which tells
apart two causes of the same signal with the facts the state already has.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any, ClassVar, NamedTuple

import numpy as np

from common.messages import Pose
from services.reactivity.conditions import Condition, Literal, match
from services.reactivity.snapshot import Snapshot

__all__ = ["Conditions", "Context", "Measure", "MonitorFunction", "Param", "StateError"]


class StateError(ValueError):
    """The ``monitoring.state`` of an RT is not one this function can read; says what it can."""


class Param(NamedTuple):
    """A parameter: its default (None: the RT must set it), bounds, and what it means."""

    default: float | None
    doc: str
    ge: float = -math.inf
    le: float = math.inf


class Measure(NamedTuple):
    """One sample's verdict for every instance (arrays of length N).

    ``violated``: the assumption is broken now. ``clear``: it holds again,
    which may ask for more than "not violated" (hysteresis); between the two
    the debounce timer keeps running. ``value``/``threshold`` are what the
    monitor status shows; NaN where the state is missing.
    """

    value: np.ndarray
    threshold: np.ndarray
    violated: np.ndarray
    clear: np.ndarray


class Context(NamedTuple):
    """What a trigger tells the planner: in words, and the poses involved."""

    detail: str
    observed: dict[str, Pose] = {}
    expected: dict[str, Pose] = {}
    offsets: dict[str, Pose] = {}


DEBOUNCE = Param(0.0, "seconds (sim time) the assumption must stay broken before the monitor triggers", 0, 60)


class MonitorFunction(ABC):
    """Base of every monitoring function; subclasses are registered by ``name``.

    Subclasses set ``params`` (``debounce_s`` is added for all), check the
    state in :meth:`check_state`, and implement :meth:`prepare`,
    :meth:`measure` and :meth:`context`. ``memory_start`` is each instance's
    memory when it is (re-)armed: a number, or a tuple for a row of several.
    """

    name: ClassVar[str]
    summary: ClassVar[str] = ""
    params: ClassVar[dict[str, Param]] = {}
    memory_start: ClassVar[float | tuple[float, ...]] = 0.0

    @classmethod
    def parameters(cls) -> dict[str, Param]:
        return {"debounce_s": DEBOUNCE, **cls.params}

    @classmethod
    def check_state(cls, state: Condition) -> None:
        """Raise :class:`StateError` if this function cannot read ``state``."""
        return None  # a function reads any state unless it says otherwise

    def prepare(self, states: list[tuple[Literal, ...]]) -> Any:
        """Precompute what ``measure`` needs for these instances' grounded states (in order)."""
        return states

    @abstractmethod
    def measure(
        self, prepared: Any, snap: Snapshot, params: dict[str, np.ndarray], memory: np.ndarray
    ) -> Measure:
        """Evaluate every instance on ``snap`` at once (one row per instance, in ``prepare``'s order)."""

    def context(self, prepared: Any, snap: Snapshot, row: int) -> Context:
        """Why instance ``row`` triggered, for the reaction request."""
        return Context(detail="")


class Conditions:
    """Whether each instance's conditions (grounded literals; none: always) hold on a sample.

    Matching is redone only when a fact view changed (an unchanged view is the
    same object), so most samples reuse the last answer.
    """

    def __init__(self, literals: list[tuple[Literal, ...]]) -> None:
        self.conditions = [Condition(" and ".join(map(str, ls)), ls) if ls else None for ls in literals]
        self._views: tuple[Any, ...] | None = None
        self._holds = np.ones(len(literals), dtype=bool)

    def holds(self, snap: Snapshot) -> np.ndarray:
        """``(N,)`` bool: the conditions of each instance hold on ``snap``."""
        views = tuple(snap.views.values())
        if self._views is None or any(a is not b for a, b in zip(views, self._views, strict=True)):
            self._views = views
            self._holds = np.array(
                [c is None or bool(match(c, snap.views)) for c in self.conditions], dtype=bool
            )
        return self._holds

    def text(self, row: int) -> str:
        """Instance ``row``'s conditions as written, grounded ("" when it has none)."""
        condition = self.conditions[row]
        return condition.text if condition else ""


def single_atom(
    state: Condition, accepted: dict[str, tuple[str, ...]], function: str, *, conditions: bool = False
) -> None:
    """Check that ``state`` is one positive atom among ``accepted`` (name -> argument names;
    a name in brackets, ``[axis]``, is optional), followed, if the function takes ``conditions``,
    by any literals (see :class:`Conditions`)."""
    shown = ", ".join(f"{n}({', '.join(args)})" for n, args in accepted.items())
    lits = state.literals
    if lits[0].negated or (len(lits) > 1 and not conditions):
        after = "; conditions may follow it (and observed: ...)" if conditions else ""
        raise StateError(f"{function} reads one state, one of {shown}{after}; got {state.text!r}")
    atom = lits[0].atom
    if atom.predicate not in accepted:
        raise StateError(f"{function} cannot read {atom.predicate!r}; expected one of {shown}")
    names = accepted[atom.predicate]
    least = sum(1 for n in names if not n.startswith("["))
    if not least <= len(atom.args) <= len(names):
        raise StateError(f"expected {atom.predicate}({', '.join(names)}), got {state.text!r}")

"""The detector's action labels and the mapping from the plan's steps onto them (``labels.toml``).

A sample is labelled with the basic action the executor runs at that instant: the label of its
(action name, step name) in ``labels.toml``. The data says which labels exist and which step is which,
so a new template step is one line there; a step the file does not list is a :class:`LabelError`
naming it, never a guess.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from functools import cache
from pathlib import Path
from typing import NamedTuple

from services.detector.errors import DetectorError

__all__ = ["IDLE", "LABELS_FILE", "LabelError", "LabelMap", "Roles", "label_map", "load_labels", "step_name"]

LABELS_FILE = Path(__file__).with_name("labels.toml")
IDLE = "idle"
"""The label of a sample where no step runs; always index 0."""


class LabelError(DetectorError):
    """The label file is malformed, or a step has no label; the message names it and what is known."""


class Roles(NamedTuple):
    """PDDL parameter names by what they stand for (``[roles]`` of the label file)."""

    object: tuple[str, ...]
    hand: tuple[str, ...]
    giver: tuple[str, ...]
    taker: tuple[str, ...]
    target: tuple[str, ...]

    def first(self, role: str, args: Mapping[str, str]) -> str:
        """The value of the first parameter of ``args`` (an action's) that plays ``role``, or ``""``."""
        return next((args[name] for name in getattr(self, role) if name in args), "")


class LabelMap(NamedTuple):
    """The labels in index order, each action's steps mapped to a label, and the parameter roles."""

    labels: tuple[str, ...]
    steps: Mapping[str, Mapping[str, str]]
    roles: Roles

    def index(self, label: str) -> int:
        try:
            return self.labels.index(label)
        except ValueError:
            raise LabelError(f"unknown label {label!r}; labels: {', '.join(self.labels)}") from None

    def label_of(self, action: str, step: str) -> str:
        """The label of step ``step`` (its name, not its id) of action ``action``; ``idle`` for no step."""
        if not action and not step:
            return IDLE
        steps = self.steps.get(action)
        if steps is None:
            known = ", ".join(self.steps)
            raise LabelError(f"action {action!r} has no labels in {LABELS_FILE.name}; actions: {known}")
        if step not in steps:
            known = ", ".join(steps)
            raise LabelError(f"step {step!r} of action {action!r} has no label; its steps: {known}")
        return steps[step]


def step_name(action_id: str, step_id: str) -> str:
    """A step's name from its id: the planner numbers steps ``<action id>.<name>``."""
    return step_id.removeprefix(f"{action_id}.")


def load_labels(path: Path = LABELS_FILE) -> LabelMap:
    """Read and check a label file: ``idle`` first, every mapped label known, every role a list."""
    try:
        raw = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as error:
        raise LabelError(f"{path}: cannot be read: {error}") from None
    labels = tuple(raw.get("labels", ()))
    if not labels or labels[0] != IDLE or len(set(labels)) != len(labels):
        raise LabelError(f"{path}: labels must be distinct and start with {IDLE!r}; got {list(labels)}")
    steps = {action: dict(mapping) for action, mapping in raw.get("steps", {}).items()}
    for action, mapping in steps.items():
        for step, label in mapping.items():
            if label not in labels[1:]:
                known = ", ".join(labels[1:])
                raise LabelError(f"{path}: steps.{action}.{step} = {label!r} is not a label; labels: {known}")
    try:
        roles = Roles(**{role: tuple(names) for role, names in raw.get("roles", {}).items()})
    except TypeError as error:
        raise LabelError(f"{path}: [roles] must list exactly {', '.join(Roles._fields)}: {error}") from None
    return LabelMap(labels, steps, roles)


@cache
def label_map() -> LabelMap:
    """The shipped label map (read once)."""
    return load_labels()

"""The monitoring-function library: built-ins, plus whatever users register.

Users add a function without touching this package, three ways: name it in an
RT as ``package.module:ClassName``; publish it under the entry-point group
``reactive_tamp.monitors`` (``name = "package.module:ClassName"``); or call
:func:`register` from a module the service imports (``monitor_modules`` in its
config).
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points

from services.reactivity.monitors.base import (
    Conditions,
    Context,
    Measure,
    MonitorFunction,
    Param,
    StateError,
)
from services.reactivity.monitors.fact import FactMonitor
from services.reactivity.monitors.learned_failure import LearnedFailure
from services.reactivity.monitors.pose_deviation import PoseDeviation
from services.reactivity.monitors.signal_drop import SignalDrop

__all__ = [
    "ENTRY_POINT_GROUP",
    "Conditions",
    "Context",
    "Measure",
    "MonitorFunction",
    "Param",
    "StateError",
    "lookup",
    "names",
    "register",
]

ENTRY_POINT_GROUP = "reactive_tamp.monitors"

_REGISTRY: dict[str, type[MonitorFunction]] = {}
_entry_points_loaded = False


def register(cls: type[MonitorFunction]) -> type[MonitorFunction]:
    """Add a function under ``cls.name`` (usable as a class decorator)."""
    if not (isinstance(cls, type) and issubclass(cls, MonitorFunction)):
        raise TypeError(f"{cls!r} is not a MonitorFunction subclass")
    _REGISTRY[cls.name] = cls
    return cls


for _builtin in (PoseDeviation, FactMonitor, SignalDrop, LearnedFailure):
    register(_builtin)


def _import(path: str) -> type[MonitorFunction]:
    module_name, _, attr = path.partition(":")
    try:
        obj = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as err:
        raise LookupError(f"cannot import monitoring function {path!r}: {err}") from None
    if not (isinstance(obj, type) and issubclass(obj, MonitorFunction)):
        raise LookupError(f"{path!r} is not a MonitorFunction subclass")
    return obj


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        _REGISTRY.setdefault(ep.name, _import(ep.value))


def lookup(name: str) -> type[MonitorFunction]:
    """The function registered as ``name``, or imported from ``module:Class``."""
    if ":" in name:
        return _import(name)
    if name not in _REGISTRY:
        _load_entry_points()
    if name not in _REGISTRY:
        raise LookupError(f"no monitoring function {name!r}; registered: {', '.join(names())}")
    return _REGISTRY[name]


def names() -> list[str]:
    _load_entry_points()
    return sorted(_REGISTRY)

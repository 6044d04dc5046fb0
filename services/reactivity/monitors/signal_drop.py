"""``signal_drop``: a signal that rose falls back, e.g. the hand catching up with its command
when a plug leaves its socket.

States: ``ee_lag(hand[, axis])``, the distance between the commanded and the
measured end-effector position (along ``x``, ``y`` or ``z``, or in norm), and
``tracking_error(arm)``, the joint-space tracking error the twin reports. The
monitor keeps the peak since it was armed; once the peak has reached
``min_peak`` it triggers when the signal is below ``(1 - drop_fraction)``
times the peak (for ``debounce_s``). With ``smooth_s`` the signal is first
smoothed (exponentially, that time constant in sim time): a peak and a drop of
sensor noise then do not count as the plug's. Conditions may follow the signal
(``ee_lag(?hand) and observed: not connected(?p, ?s)``): a drop counts only
while they hold, so a hand that loses its grip on a plug still seated (its lag
drops too) is not taken for the plug coming free.
"""

from __future__ import annotations

from typing import ClassVar, NamedTuple

import numpy as np

from services.reactivity.conditions import Condition, Literal
from services.reactivity.monitors.base import (
    Conditions,
    Context,
    Measure,
    MonitorFunction,
    Param,
    StateError,
    single_atom,
)
from services.reactivity.snapshot import Snapshot

__all__ = ["SignalDrop"]

STATES = {"ee_lag": ("hand", "[axis]"), "tracking_error": ("arm",)}
AXES = {"x": 0, "y": 1, "z": 2, "norm": None}


class _Prepared(NamedTuple):
    """Per instance: the signal's kind and arguments; the conditions a drop needs."""

    signals: list[tuple[str, tuple[str, ...]]]
    conditions: Conditions


def _signal(snap: Snapshot, kind: str, args: tuple[str, ...]) -> float:
    if kind == "tracking_error":
        return snap.observed.tracking_error.get(args[0], np.nan)
    commanded = snap.expected.commanded_ee.get(args[0])
    measured = snap.observed.end_effectors.get(args[0])
    if commanded is None or measured is None:
        return np.nan
    c, m = commanded.position, measured.position
    delta = np.array([c.x - m.x, c.y - m.y, c.z - m.z])
    axis = AXES[args[1] if len(args) > 1 else "norm"]
    return float(np.linalg.norm(delta) if axis is None else abs(delta[axis]))


class SignalDrop(MonitorFunction):
    name = "signal_drop"
    summary = "a signal that rose above min_peak drops by drop_fraction of its peak"
    params: ClassVar[dict[str, Param]] = {
        "min_peak": Param(None, "the signal must first reach this (units of the signal)", 0),
        "drop_fraction": Param(0.5, "trigger below (1 - drop_fraction) times the peak", 0, 1),
        "smooth_s": Param(0.0, "time constant (sim s) the signal is smoothed with first; 0 for none", 0, 10),
    }
    memory_start = (0.0, np.nan, np.nan)
    """Per instance: the peak of the (smoothed) signal, the smoothed signal, and its sim time (ns)."""

    @classmethod
    def check_state(cls, state: Condition) -> None:
        single_atom(state, STATES, cls.name, conditions=True)
        atom = state.literals[0].atom
        if atom.predicate == "ee_lag" and len(atom.args) == 2 and atom.args[1] not in AXES:
            raise StateError(f"the axis of ee_lag is one of {', '.join(AXES)}; got {atom.args[1]!r}")

    def prepare(self, states: list[tuple[Literal, ...]]) -> _Prepared:
        signals = [(lits[0].atom.predicate, tuple(str(a) for a in lits[0].atom.args)) for lits in states]
        return _Prepared(signals, Conditions([lits[1:] for lits in states]))

    def measure(
        self, prepared: _Prepared, snap: Snapshot, params: dict[str, np.ndarray], memory: np.ndarray
    ) -> Measure:
        raw = np.array([_signal(snap, kind, args) for kind, args in prepared.signals], dtype=float)
        value = _smoothed(raw, memory, params["smooth_s"], snap.now_ns)
        peak = memory[:, 0]
        np.fmax(peak, value, out=peak)
        armed = peak >= params["min_peak"]
        threshold = np.where(armed, peak * (1.0 - params["drop_fraction"]), params["min_peak"])
        violated = armed & (value < threshold) & prepared.conditions.holds(snap)  # NaN compares False
        clear = ~violated & ~np.isnan(value)
        return Measure(value, threshold, violated, clear)

    def context(self, prepared: _Prepared, snap: Snapshot, row: int) -> Context:
        kind, args = prepared.signals[row]
        detail = f"{kind}({', '.join(args)}) dropped from its peak"
        conditions = prepared.conditions.text(row)
        return Context(detail=f"{detail} with {conditions}" if conditions else detail)


def _smoothed(raw: np.ndarray, memory: np.ndarray, tau_s: np.ndarray, now_ns: int) -> np.ndarray:
    """``raw`` through a first-order low-pass of time constant ``tau_s``, kept in ``memory[:, 1:]``."""
    last, stamp = memory[:, 1], memory[:, 2]
    dt_s = np.where(np.isnan(stamp), 0.0, (now_ns - stamp) * 1e-9)
    with np.errstate(divide="ignore", invalid="ignore"):
        keep = np.where(tau_s > 0, np.exp(-dt_s / tau_s), 0.0)
    value = np.where(np.isnan(last) | np.isnan(raw), raw, keep * last + (1.0 - keep) * raw)
    memory[:, 1] = np.where(np.isnan(raw), last, value)
    memory[:, 2] = now_ns
    return value

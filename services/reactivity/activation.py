"""Which monitors run: one instance per RT and binding, created and removed as the state changes.

* ``always`` RTs have one instance from the first sample on;
* condition RTs have one instance per binding of their activation, matched
  against the fact views whenever a view they read changed, and removed as
  soon as the binding no longer holds;
* ``explicit`` RTs are started by a :class:`MonitorCommand` (with the
  binding) and stop with their step: a ``stop`` command, the step's end
  event, or their ``timeout_s`` in sim time.

When the running action (name or arguments) changes, every instance's
parameters are resolved again: the same in_hand monitor gets the pour
tolerance when the pick is over and the pour begins.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import NamedTuple

from common.messages import MonitorCommand
from services.reactivity.conditions import FactIndex, match
from services.reactivity.instances import ExplicitKey, Instance, monitor_id
from services.reactivity.library import Rt
from services.reactivity.snapshot import Snapshot

__all__ = ["Activation", "Change"]

log = logging.getLogger(__name__)

ActionContext = tuple[str, Mapping[str, str]]


class Change(NamedTuple):
    """What one update did: instances added and removed, and whether parameters were re-resolved."""

    added: list[Instance]
    removed: list[Instance]
    reparametrised: bool = False

    def __bool__(self) -> bool:
        return bool(self.added or self.removed or self.reparametrised)


class Activation:
    """The live instances, by id."""

    def __init__(self, rts: Mapping[str, Rt]) -> None:
        self.rts = dict(rts)
        self.instances: dict[str, Instance] = {}
        self._explicit: dict[str, Instance] = {}
        self._conditions = [rt for rt in self.rts.values() if rt.mode == "condition"]
        self._views: dict[str, FactIndex] = {}
        self._action: ActionContext = ("", {})
        self._started = False

    def update(self, snap: Snapshot) -> Change:
        """Bring the instances in line with ``snap``: always, condition, and parameter changes."""
        exp = snap.expected
        action = (exp.action_name, exp.action_args)
        added: list[Instance] = []
        if not self._started:
            self._started = True
            added += [
                self._add(rt, {}, action, snap.now_ns) for rt in self.rts.values() if rt.mode == "always"
            ]
        removed: list[Instance] = []
        if self._views_changed(snap.views):
            self._views = snap.views
            for rt in self._conditions:
                a, r = self._match(rt, snap, action)
                added += a
                removed += r
        reparametrised = action != self._action
        if reparametrised:
            self._action = action
            for inst in self.instances.values():
                inst.params = Instance.resolve(inst.rt, action, inst.binding)
        return Change(added, removed, reparametrised)

    def _views_changed(self, views: Mapping[str, FactIndex]) -> bool:
        return any(views[s] is not self._views.get(s) for s in views)

    def _match(self, rt: Rt, snap: Snapshot, action: ActionContext) -> tuple[list[Instance], list[Instance]]:
        assert rt.activation is not None
        wanted = {monitor_id(rt.name, b): b for b in match(rt.activation, snap.views)}
        current = [i for i in self.instances.values() if i.rt is rt]
        removed = [self.instances.pop(i.id) for i in current if i.id not in wanted]
        added = [
            self._add(rt, b, action, snap.now_ns) for mid, b in wanted.items() if mid not in self.instances
        ]
        return added, removed

    def _add(
        self,
        rt: Rt,
        binding: Mapping[str, str],
        action: ActionContext,
        now_ns: int,
        step: ExplicitKey | None = None,
    ) -> Instance:
        inst = Instance.create(rt, binding, action, now_ns, step)
        self.instances[inst.id] = inst
        return inst

    def start(self, cmd: MonitorCommand, now_ns: int) -> Instance | None:
        """Start an explicit monitor for the step ``cmd`` names; None (and a warning) if it cannot be."""
        rt = self.rts.get(cmd.rt)
        if rt is None or rt.mode != "explicit":
            why = (
                "is not in the library"
                if rt is None
                else f"is not explicit (activation: {rt.template.activation})"
            )
            log.warning("step %s asked to start RT %r, which %s", cmd.step_id, cmd.rt, why)
            return None
        missing = rt.state.named_variables() - cmd.bindings.keys()
        if missing:
            log.warning(
                "RT %s started by step %s without bindings for %s", cmd.rt, cmd.step_id, sorted(missing)
            )
            return None
        step = ExplicitKey(cmd.plan_id, cmd.action_id, cmd.step_id)
        inst = Instance.create(rt, cmd.bindings, self._action, now_ns, step)
        if inst.id in self.instances:
            return None
        self.instances[inst.id] = self._explicit[inst.id] = inst
        return inst

    def stop_step(self, plan_id: str, step_id: str, rt: str | None = None) -> list[Instance]:
        """Remove the explicit instances of a step (of one RT, if named)."""
        gone = [
            i
            for i in self._explicit.values()
            if i.step and i.step.step_id == step_id and i.step.plan_id == plan_id and rt in (None, i.rt.name)
        ]
        return self._remove(gone)

    def expired(self, now_ns: int) -> list[Instance]:
        """Remove and return the explicit instances whose ``timeout_s`` has passed."""
        due = [i for i in self._explicit.values() if i.deadline_ns is not None and now_ns >= i.deadline_ns]
        return self._remove(due)

    def _remove(self, gone: list[Instance]) -> list[Instance]:
        for inst in gone:
            del self.instances[inst.id]
            del self._explicit[inst.id]
        return gone

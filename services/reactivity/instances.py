"""Monitor instances: one per RT and binding, with the parameters in effect for it."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from services.reactivity.conditions import Atom, Literal, Var
from services.reactivity.library import Rt
from services.reactivity.parameters import Resolved, resolve

__all__ = ["ExplicitKey", "Instance", "ground", "monitor_id", "rt_of"]


@dataclass(frozen=True)
class ExplicitKey:
    """Which step started an explicit monitor: it stops with that step."""

    plan_id: str
    action_id: str
    step_id: str


def monitor_id(rt: str, binding: Mapping[str, str], step: ExplicitKey | None = None) -> str:
    """``in_hand(hand=right, object=container)``; explicit ones add ``@<step id>``."""
    inner = ", ".join(f"{k}={v}" for k, v in sorted(binding.items()))
    return f"{rt}({inner})" + (f"@{step.step_id}" if step else "")


def rt_of(monitor: str) -> str:
    """``in_hand(hand=right, object=bottle)`` -> ``in_hand``: the RT a :func:`monitor_id` is of."""
    return monitor.partition("(")[0]


def ground(literals: tuple[Literal, ...], binding: Mapping[str, str]) -> tuple[Literal, ...]:
    """Replace bound variables by their values (anonymous ones stay variables)."""

    def term(t: str | Var) -> str | Var:
        return binding.get(t.name, t) if isinstance(t, Var) else t

    return tuple(
        Literal(lit.source, lit.negated, Atom(lit.atom.predicate, tuple(term(a) for a in lit.atom.args)))
        for lit in literals
    )


@dataclass
class Instance:
    """A live monitor: its RT, binding, grounded state, parameters, and lifecycle facts."""

    id: str
    rt: Rt
    binding: dict[str, str]
    state: tuple[Literal, ...]
    params: Resolved
    started_ns: int
    step: ExplicitKey | None = None
    fired: bool = False

    @classmethod
    def create(
        cls,
        rt: Rt,
        binding: Mapping[str, str],
        action: tuple[str, Mapping[str, str]],
        now_ns: int,
        step: ExplicitKey | None = None,
    ) -> Instance:
        binding = dict(binding)
        return cls(
            id=monitor_id(rt.name, binding, step),
            rt=rt,
            binding=binding,
            state=ground(rt.state.literals, binding),
            params=cls.resolve(rt, action, binding),
            started_ns=now_ns,
            step=step,
        )

    @staticmethod
    def resolve(rt: Rt, action: tuple[str, Mapping[str, str]], binding: Mapping[str, str]) -> Resolved:
        name, args = action
        return resolve(rt.function.parameters(), rt.template.parameters, name, args, binding)

    @property
    def deadline_ns(self) -> int | None:
        """When an explicit monitor times out (sim time), if its RT sets ``timeout_s``."""
        timeout_s = self.rt.template.reaction.timeout_s
        if self.step is None or timeout_s is None:
            return None
        return self.started_ns + round(timeout_s * 1e9)

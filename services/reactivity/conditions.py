"""The condition grammar of RT activations and monitored states, and matching against facts.

Grammar (whitespace is free; ``and``/``not``/``observed``/``expected`` are keywords)::

    activation := "always" | "explicit" | condition
    condition  := literal { "and" literal }
    literal    := [ source ":" ] [ "not" ] atom
    source     := "observed" | "expected"            (default: observed)
    atom       := name [ "(" [ term { "," term } ] ")" ]
    term       := "?" name | name                    (a variable, or a constant)

Each match of the positive literals binds the variables once; a negated
literal holds when no fact matches it, and its variables that no positive
literal binds are read "for some value" (``not bound(?object, ?_hand)``: no
hand holds the object). Variables starting with ``_`` are not part of a
binding. ``action``, ``arg`` and ``step`` are always read from the expected
state (the running action), whatever the prefix says.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from typing import NamedTuple

__all__ = [
    "EXPECTED_ONLY",
    "SOURCES",
    "Atom",
    "Condition",
    "ConditionError",
    "FactIndex",
    "Literal",
    "Var",
    "anonymous",
    "match",
    "parse",
]

SOURCES = ("observed", "expected")
EXPECTED_ONLY = frozenset({"action", "arg", "step"})
"""Atoms about the running action: they come from the expected state only."""

FactIndex = Mapping[str, frozenset[tuple[str, ...]]]
"""Predicate -> the argument tuples of every fact that holds."""

Binding = dict[str, str]


class ConditionError(ValueError):
    """A condition does not parse; the message names the column and what was expected."""


class Var(NamedTuple):
    """A variable ``?name``; bound by the positive literals of a condition."""

    name: str

    def __str__(self) -> str:
        return f"?{self.name}"


def anonymous(name: str) -> bool:
    """``?_hand`` is read "for some value" and is not part of a binding."""
    return name.startswith("_")


Term = str | Var


class Atom(NamedTuple):
    predicate: str
    args: tuple[Term, ...] = ()

    def __str__(self) -> str:
        return f"{self.predicate}({', '.join(map(str, self.args))})"

    def variables(self) -> set[str]:
        return {a.name for a in self.args if isinstance(a, Var)}


class Literal(NamedTuple):
    source: str
    negated: bool
    atom: Atom

    def __str__(self) -> str:
        return f"{self.source}: {'not ' if self.negated else ''}{self.atom}"


class Condition(NamedTuple):
    """A conjunction of literals, as parsed from ``text``."""

    text: str
    literals: tuple[Literal, ...]

    def variables(self) -> set[str]:
        """The named variables a match binds (those of the positive literals)."""
        return {
            v for lit in self.literals if not lit.negated for v in lit.atom.variables() if not anonymous(v)
        }

    def named_variables(self) -> set[str]:
        """Every named variable the condition mentions, negated literals included."""
        return {v for lit in self.literals for v in lit.atom.variables() if not anonymous(v)}


_TOKEN = re.compile(
    r"\s*(?:(?P<name>[A-Za-z_][A-Za-z0-9_.\-]*)|(?P<var>\?[A-Za-z_][A-Za-z0-9_]*)|(?P<op>[(),:]))"
)


def _tokens(text: str) -> list[tuple[str, str, int]]:
    """``(kind, value, column)`` tokens; kind is ``name``, ``var`` or the operator itself."""
    out, pos = [], 0
    while text[pos:].strip():
        m = _TOKEN.match(text, pos)
        if m is None:
            col = len(text) - len(text[pos:].lstrip()) + 1
            raise ConditionError(
                f"column {col}: unexpected {text[col - 1]!r}; expected a name, ?variable, ( ) , or :"
            )
        kind = m.lastgroup or ""
        value = m.group(kind)
        out.append((value if kind == "op" else kind, value, m.start(kind) + 1))
        pos = m.end()
    return out


class _Parser:
    def __init__(self, text: str) -> None:
        self.text = text
        self.toks = _tokens(text)
        self.i = 0

    def peek(self, ahead: int = 0) -> tuple[str, str, int]:
        j = self.i + ahead
        return self.toks[j] if j < len(self.toks) else ("end", "", len(self.text) + 1)

    def take(self, kind: str, what: str) -> str:
        tok = self.peek()
        if tok[0] != kind:
            shown = repr(tok[1]) if tok[0] != "end" else "the end"
            raise ConditionError(f"column {tok[2]}: expected {what}, found {shown}")
        self.i += 1
        return tok[1]

    def condition(self) -> tuple[Literal, ...]:
        literals = [self.literal()]
        while self.peek()[:2] == ("name", "and"):
            self.i += 1
            literals.append(self.literal())
        if self.peek()[0] != "end":
            tok = self.peek()
            raise ConditionError(f"column {tok[2]}: expected 'and' or the end, found {tok[1]!r}")
        return tuple(literals)

    def literal(self) -> Literal:
        source = "observed"
        if self.peek()[0] == "name" and self.peek()[1] in SOURCES and self.peek(1)[0] == ":":
            source = self.peek()[1]
            self.i += 2
        negated = self.peek()[:2] == ("name", "not")
        if negated:
            self.i += 1
        atom = self.atom()
        if atom.predicate in EXPECTED_ONLY:
            source = "expected"
        return Literal(source, negated, atom)

    def atom(self) -> Atom:
        col = self.peek()[2]
        predicate = self.take("name", "a predicate name such as bound or action")
        if predicate in ("and", "not", *SOURCES):
            raise ConditionError(f"column {col}: {predicate!r} is a keyword; expected a predicate name")
        if self.peek()[0] != "(":
            return Atom(predicate)
        self.i += 1
        args: list[Term] = []
        while self.peek()[0] != ")":
            if args:
                self.take(",", f"',' or ')' in the arguments of {predicate}")
            kind, value, _ = self.peek()
            if kind not in ("name", "var"):
                self.take("name", f"an argument of {predicate} (a name or ?variable)")
            self.i += 1
            args.append(Var(value[1:]) if kind == "var" else value)
        self.i += 1
        return Atom(predicate, tuple(args))


def parse(text: str) -> Condition:
    """Parse a condition; raise :class:`ConditionError` naming the column on a mistake."""
    if not text.strip():
        raise ConditionError(
            "the condition is empty; write always, explicit or literals such as bound(?o, ?h)"
        )
    return Condition(text, _Parser(text).condition())


def _candidates(atom: Atom, facts: FactIndex, binding: Binding) -> Iterator[Binding]:
    """Every extension of ``binding`` that makes ``atom`` one of ``facts``."""
    for values in facts.get(atom.predicate, ()):
        if len(values) != len(atom.args):
            continue
        extended = dict(binding)
        for term, value in zip(atom.args, values, strict=True):
            if isinstance(term, Var):
                if extended.setdefault(term.name, value) != value:
                    break
            elif term != value:
                break
        else:
            yield extended


def _holds_negated(atom: Atom, facts: FactIndex, binding: Binding) -> bool:
    return next(_candidates(atom, facts, binding), None) is None


def match(
    condition: Condition, views: Mapping[str, FactIndex], seed: Mapping[str, str] | None = None
) -> list[Binding]:
    """Every binding of the condition's named variables under which it holds, deduplicated."""
    positives = [lit for lit in condition.literals if not lit.negated]
    negatives = [lit for lit in condition.literals if lit.negated]
    partial: list[Binding] = [dict(seed or {})]
    for lit in positives:
        facts = views.get(lit.source, {})
        partial = [b for start in partial for b in _candidates(lit.atom, facts, start)]
        if not partial:
            return []
    for lit in negatives:
        facts = views.get(lit.source, {})
        partial = [b for b in partial if _holds_negated(lit.atom, facts, b)]
    seen: dict[tuple[tuple[str, str], ...], Binding] = {}
    for b in partial:
        named = {k: v for k, v in b.items() if not anonymous(k)}
        seen.setdefault(tuple(sorted(named.items())), named)
    return list(seen.values())

"""The task layer: a PDDL problem from observed and derived facts, solved by Fast Downward through UP.

The domain (:file:`domain/manipulation.pddl`) is data: it is read once with
Unified Planning's ``PDDLReader``, and every solve clones it, adds the objects
of the observed world (typed by :file:`domain/objects.toml` or their
description), the arms and the zones, sets the true facts (closed world: what
is not stated is false) and the goal, and asks ``OneshotPlanner``. Facts and
goals are checked against the domain first, so a typo is answered with the
predicate or object it names and what would be valid, not with a planner
trace. A plan comes back as :class:`GroundAction`\\ s whose preconditions and
effects are ground :class:`~common.messages.Fact`\\ s, ready to become
:class:`~common.messages.Action`\\ s.

:class:`TaskPlanner` is the whole layer for one robot: it derives the
geometric facts (``reachable``, ``at_home``) from the observed world, adds
``free`` for each empty hand, and solves.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Collection, Iterable, Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import msgspec
import unified_planning.model as up_model
from pyparsing import ParseBaseException
from unified_planning.engines import PlanGenerationResultStatus as Status
from unified_planning.environment import Environment
from unified_planning.exceptions import UPException
from unified_planning.io import PDDLReader

from common.messages import Action, Fact, ObservedState, WorldDescription
from common.robot import Kinematics
from services.planner.errors import (
    DomainError,
    MalformedFactError,
    MalformedGoalError,
    NoSymbolicPlanError,
    UnknownObjectError,
    UnknownPredicateError,
)
from services.planner.fast_downward import ENGINE_NAME
from services.planner.reachability import Reach, Reachability, at_home_facts, reachable_facts

__all__ = [
    "DEFAULT_DOMAIN",
    "DEFAULT_OBJECT_TYPES",
    "DEFAULT_PLANNER",
    "GroundAction",
    "SymbolicPlan",
    "SymbolicPlanner",
    "TaskPlanner",
    "free_facts",
]

DEFAULT_DOMAIN = Path(__file__).parent / "domain" / "manipulation.pddl"
DEFAULT_OBJECT_TYPES = Path(__file__).parent / "domain" / "objects.toml"
DEFAULT_PLANNER = ENGINE_NAME
ARM_TYPE, ZONE_TYPE = "arm", "zone"
"""Types the planner fills itself: the robot's arms, and the reach table's zones."""

_SOLVED = (Status.SOLVED_SATISFICING, Status.SOLVED_OPTIMALLY)


class GroundAction(NamedTuple):
    """One step of a symbolic plan: ``pick(right, bottle, table)`` with its ground literals.

    ``args`` maps the domain's parameter names to objects, in parameter order.
    """

    name: str
    args: dict[str, str]
    preconditions: list[Fact]
    effects: list[Fact]

    def __str__(self) -> str:
        return f"{self.name}({', '.join(self.args.values())})"

    def to_action(self, action_id: str) -> Action:
        """The wire :class:`Action` (without geometric steps: the motion layer adds them)."""
        return Action(action_id, self.name, self.args, self.preconditions, self.effects)


class SymbolicPlan(NamedTuple):
    """A solved task: the actions in order, the facts it started from, and how long the solve took (s)."""

    actions: list[GroundAction]
    goal: list[Fact]
    facts: list[Fact]
    solve_s: float
    engine: str


class _ObjectTypes(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    types: dict[str, str] = {}


def free_facts(facts: Iterable[Fact], arms: Iterable[str]) -> list[Fact]:
    """``free(arm)`` for every arm no true ``bound(_, arm)`` fact names."""
    holding = {f.args[1] for f in facts if f.predicate == "bound" and f.value and len(f.args) == 2}
    return [Fact("free", (arm,)) for arm in arms if arm not in holding]


class SymbolicPlanner:
    """Solves goals in one PDDL domain; one instance serves any number of solves, one at a time."""

    def __init__(
        self,
        domain: Path = DEFAULT_DOMAIN,
        object_types: Path = DEFAULT_OBJECT_TYPES,
        engine: str = DEFAULT_PLANNER,
    ) -> None:
        self.env = Environment()
        self.env.credits_stream = None
        self.env.error_used_name = False  # the twin names objects after their kinds: object plug, type plug
        self.env.factory.add_engine(ENGINE_NAME, "services.planner.fast_downward", "IsolatedFastDownward")
        self.engine = engine
        self.domain = _read_domain(self.env, Path(domain))
        self.type_table = _read_types(Path(object_types))
        self._types = {t.name: t for t in self.domain.user_types}
        unknown = sorted({*self.type_table.values(), ARM_TYPE, ZONE_TYPE} - set(self._types))
        if unknown:
            raise DomainError(
                f"types {unknown} are not declared in {domain}; it declares {sorted(self._types)}"
            )

    def lineage(self, type_name: str) -> tuple[str, ...]:
        """``type_name`` and its parents, nearest first: receptacle, surface, item, location."""
        chain, kind = [], self._types.get(type_name)
        while kind is not None:
            chain.append(kind.name)
            kind = kind.father
        return tuple(chain)

    def object_types(
        self, world: WorldDescription, arms: Iterable[str], zones: Iterable[str]
    ) -> dict[str, str]:
        """Name -> PDDL type for the arms, the zones and every object of ``world``."""
        typed = {arm: ARM_TYPE for arm in arms} | {zone: ZONE_TYPE for zone in zones}
        for obj in world.objects:
            default = "surface" if obj.surface else "movable" if obj.movable else "item"
            typed[obj.name] = self.type_table.get(obj.name, default)
        return typed

    def solve(self, objects: Mapping[str, str], facts: Sequence[Fact], goal: Sequence[Fact]) -> SymbolicPlan:
        """A plan reaching every ``goal`` literal from the true ``facts``, over ``objects`` (name -> type).

        Raises :class:`MalformedGoalError` for an empty goal, a
        :class:`MalformedFactError` (or its subclasses) for a literal the domain
        cannot state, :class:`NoSymbolicPlanError` when no plan exists.
        """
        if not goal:
            raise MalformedGoalError("the goal is empty: give at least one fact, such as on(bottle, coaster)")
        problem = self.domain.clone()
        problem.name = "observed"
        items = {name: self._object(problem, name, kind) for name, kind in objects.items()}
        for fact in facts:
            atom = self._atom(problem, items, fact, "observed fact")
            if fact.value:
                problem.set_initial_value(atom, True)
        for fact in goal:
            atom = self._atom(problem, items, fact, "goal")
            problem.add_goal(atom if fact.value else self.env.expression_manager.Not(atom))
        started = time.perf_counter()
        with self.env.factory.OneshotPlanner(name=self.engine) as planner:
            result = planner.solve(problem)
        elapsed = time.perf_counter() - started
        true_facts = [f for f in facts if f.value]
        if result.status not in _SOLVED:
            raise _no_plan(goal, true_facts, objects, result.status)
        actions = [_ground(step) for step in result.plan.actions]
        return SymbolicPlan(actions, list(goal), true_facts, elapsed, self.engine)

    def _object(self, problem: up_model.Problem, name: str, kind: str) -> up_model.Object:
        if kind not in self._types:
            raise DomainError(f"object {name!r} has type {kind!r}, not in the domain's {sorted(self._types)}")
        obj = up_model.Object(name, self._types[kind], self.env)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "Name .* already defined", UserWarning)
            problem.add_object(obj)
        return obj

    def _atom(
        self, problem: up_model.Problem, items: Mapping[str, up_model.Object], fact: Fact, role: str
    ) -> up_model.FNode:
        """The fluent expression for ``fact``, checked against the domain's predicates and the objects."""
        if not problem.has_fluent(fact.predicate):
            known = ", ".join(f.name for f in problem.fluents)
            raise UnknownPredicateError(
                f"{role} {fact} names unknown predicate {fact.predicate!r}; known: {known}"
            )
        fluent = problem.fluent(fact.predicate)
        params = fluent.signature
        if len(fact.args) != len(params):
            shape = f"{fluent.name}({', '.join(p.type.name for p in params)})"
            raise MalformedFactError(
                f"{role} {fact} has {len(fact.args)} arguments; {shape} takes {len(params)}"
            )
        for arg, param in zip(fact.args, params, strict=True):
            if arg not in items:
                raise UnknownObjectError(
                    f"{role} {fact} names unknown object {arg!r}; known: {', '.join(items)}"
                )
            if not param.type.is_compatible(items[arg].type):
                raise MalformedFactError(
                    f"{role} {fact}: {arg!r} is a {items[arg].type.name}, "
                    f"{fact.predicate}'s {param.name} must be a {param.type.name}"
                )
        return fluent(*(items[a] for a in fact.args))


class TaskPlanner:
    """The symbolic layer for one robot: derives the geometric facts from the observed world, then solves."""

    def __init__(self, kinematics: Kinematics, symbolic: SymbolicPlanner | None = None) -> None:
        self.symbolic = symbolic or SymbolicPlanner()
        self.reachability = Reachability(kinematics)
        self.robot = kinematics.description

    def derived_facts(
        self, observed: ObservedState, world: WorldDescription
    ) -> tuple[list[Fact], list[Reach]]:
        """``free``, ``at_home`` and ``reachable`` facts for ``observed``, and every reach tried."""
        types = self._types(world)
        lineage = {name: self.symbolic.lineage(kind) for name, kind in types.items()}
        poses = dict(observed.objects)
        reaches = self.reachability.assess(self.reachability.targets(world, lineage, poses))
        facts = free_facts(observed.facts, self.robot.arms) + at_home_facts(observed.joints, self.robot)
        return facts + reachable_facts(reaches), reaches

    def plan(
        self,
        observed: ObservedState,
        world: WorldDescription,
        goal: Sequence[Fact],
        *,
        unreachable: Collection[Fact] = (),
    ) -> SymbolicPlan:
        """Solve ``goal`` from what the twin observes; a failure names the things no arm reaches.

        ``unreachable`` are ``reachable`` facts the reach table derives but the motion layer found no
        valid motion for (an arm reaches the place, and the other arm is in the way): the plan must do
        without them."""
        derived, reaches = self.derived_facts(observed, world)
        facts = [*observed.facts, *(f for f in derived if f not in unreachable)]
        try:
            return self.symbolic.solve(self._types(world), facts, goal)
        except NoSymbolicPlanError as error:
            raise _with_reach(error, goal, reaches) from None

    def _types(self, world: WorldDescription) -> dict[str, str]:
        return self.symbolic.object_types(world, self.robot.arms, self.reachability.table.zones)


def _read_domain(env: Environment, path: Path) -> up_model.Problem:
    try:
        return PDDLReader(env, force_up_pddl_reader=True).parse_problem(str(path))
    except (OSError, UPException, SyntaxError, ParseBaseException) as error:
        raise DomainError(f"cannot read PDDL domain {path}: {error}") from None


def _read_types(path: Path) -> dict[str, str]:
    try:
        return msgspec.toml.decode(path.read_bytes(), type=_ObjectTypes).types
    except (OSError, msgspec.DecodeError) as error:
        raise DomainError(f"cannot read object types {path}: {error}") from None


def _ground(step: up_model.plans.ActionInstance) -> GroundAction:
    """A plan step's action with its parameters replaced by the step's objects."""
    action = step.action
    binding = {p.name: str(v) for p, v in zip(action.parameters, step.actual_parameters, strict=True)}
    preconditions = [fact for condition in action.preconditions for fact in _literals(condition, binding)]
    effects = [
        Fact(e.fluent.fluent().name, _args(e.fluent, binding), e.value.bool_constant_value())
        for e in action.effects
    ]
    return GroundAction(action.name, binding, preconditions, effects)


def _literals(node: up_model.FNode, binding: Mapping[str, str]) -> list[Fact]:
    """The ground literals of a conjunction of (possibly negated) atoms."""
    if node.is_and():
        return [fact for arg in node.args for fact in _literals(arg, binding)]
    if node.is_not():
        (atom,) = _literals(node.arg(0), binding)
        return [Fact(atom.predicate, atom.args, not atom.value)]
    if node.is_fluent_exp():
        return [Fact(node.fluent().name, _args(node, binding))]
    raise DomainError(
        f"precondition {node} is not a conjunction of literals, which plans must carry as facts"
    )


def _args(node: up_model.FNode, binding: Mapping[str, str]) -> tuple[str, ...]:
    return tuple(binding[a.parameter().name] if a.is_parameter_exp() else str(a) for a in node.args)


def _no_plan(
    goal: Sequence[Fact], facts: Sequence[Fact], objects: Mapping[str, str], status: Status
) -> NoSymbolicPlanError:
    """Why no plan: the planner's status, and what stands out in the facts (an e-stop, unreached objects)."""
    hints = []
    if any(f.predicate == "estop" for f in facts):
        hints.append("the e-stop is pressed: every action requires not estop")
    reached = {f.args[1] for f in facts if f.predicate == "reachable"}
    for thing in dict.fromkeys(a for f in goal for a in f.args if objects.get(a) != ARM_TYPE):
        if thing not in reached:
            hints.append(f"no arm reaches {thing}")
    message = (
        f"no symbolic plan for goal [{', '.join(map(str, goal))}] "
        f"({status.name.lower()}) from facts [{', '.join(map(str, facts))}]"
    )
    if hints:
        message += "; " + "; ".join(hints)
    return NoSymbolicPlanError(message, [str(g) for g in goal], [str(f) for f in facts], hints)


def _with_reach(
    error: NoSymbolicPlanError, goal: Sequence[Fact], reaches: Sequence[Reach]
) -> NoSymbolicPlanError:
    """``error`` with, for every goal object no arm reaches, by how much each arm's IK misses it."""
    things = {a for f in goal for a in f.args}
    misses = [r for r in reaches if r.thing in things and not r.reachable]
    by_thing: dict[str, list[str]] = {}
    for r in misses:
        by_thing.setdefault(r.thing, []).append(f"{r.arm} misses by {r.miss_m:.3f} m")
    reached = {r.thing for r in reaches if r.reachable}
    notes = [f"IK for {t}: {', '.join(m)}" for t, m in by_thing.items() if t not in reached]
    if not notes:
        return error
    message = f"{error}; {'; '.join(notes)}"
    return NoSymbolicPlanError(message, error.goal, error.facts, [*error.hints, *notes])

"""The task layer on the real scenes: one PDDL domain, plans from observed facts, clear refusals.

Every state comes from the twin's own Sim (noise off): its observed facts and
object poses, plus the facts the planner derives by IK. Plans are checked by
replaying their ground effects from the start facts: each action's
preconditions hold when it starts and the goal holds at the end.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import msgspec
import pytest

from common.codec import decode, encode
from common.messages import Action, Fact, Header, MoveObject, Plan, Pose, SetEStop, Vec3
from services.planner.errors import (
    DomainError,
    MalformedFactError,
    MalformedGoalError,
    NoSymbolicPlanError,
    PlannerError,
    UnknownObjectError,
    UnknownPredicateError,
)
from services.planner.fast_downward import ENGINE_NAME
from services.planner.symbolic import SymbolicPlan, SymbolicPlanner
from tests.services.planner.conftest import observe
from tests.services.twin.scripted import grasp

POURED = Fact("poured", ("container", "target"))
ON_COASTER = Fact("on", ("bottle", "coaster"))
DISCONNECTED = Fact("disconnected", ("plug",))

EXPECTED = {
    "pour": (
        [POURED],
        ["pick(right, container, table)", "pour(right, container, target)"],
    ),
    "coaster": (
        [ON_COASTER],
        ["pick(right, bottle, table)", "place(right, bottle, coaster)"],
    ),
    "coaster_handover": (
        [ON_COASTER],
        [
            "pick(right, bottle, table)",
            "handover(right, left, bottle, handover_zone)",
            "place(left, bottle, coaster)",
        ],
    ),
    "plug": (
        [DISCONNECTED],
        ["grasp(right, plug, socket)", "pull(right, plug, socket)"],
    ),
}


def steps(plan: SymbolicPlan) -> list[str]:
    return [str(a) for a in plan.actions]


def assert_valid(plan: SymbolicPlan) -> None:
    """Replay the plan's ground literals from its start: preconditions hold, the goal holds at the end."""
    state = {(f.predicate, f.args) for f in plan.facts}
    for action in plan.actions:
        for pre in action.preconditions:
            assert ((pre.predicate, pre.args) in state) == pre.value, (
                f"{action}: {pre} fails in {sorted(state)}"
            )
        for effect in action.effects:
            (state.add if effect.value else state.discard)((effect.predicate, effect.args))
    for goal in plan.goal:
        assert ((goal.predicate, goal.args) in state) == goal.value, f"goal {goal} not reached"


@pytest.mark.parametrize("scene", list(EXPECTED))
def test_each_scene_start_gets_its_expected_plan(scene, scene_start, task_planner, record_property):
    goal, expected = EXPECTED[scene]
    plan = task_planner.plan(*observe(scene_start(scene)), goal)
    assert steps(plan) == expected
    assert_valid(plan)
    assert plan.engine == ENGINE_NAME
    assert plan.solve_s > 0, "the solve is timed (`rtamp bench planner` holds it to its budget)"
    record_property("solve_s", plan.solve_s)


def test_the_same_domain_gives_a_handover_only_when_the_coaster_is_out_of_the_right_arms_reach(
    scene_start, task_planner
):
    near = task_planner.plan(*observe(scene_start("coaster")), [ON_COASTER])
    far = task_planner.plan(*observe(scene_start("coaster_handover")), [ON_COASTER])
    assert [a.name for a in near.actions] == ["pick", "place"]
    assert [a.name for a in far.actions] == ["pick", "handover", "place"]
    assert far.actions[-1].args["a"] == "left"


def test_ground_actions_carry_their_preconditions_and_effects_as_facts(scene_start, task_planner):
    pick = task_planner.plan(*observe(scene_start("coaster")), [ON_COASTER]).actions[0]
    assert pick.args == {"a": "right", "o": "bottle", "s": "table"}
    assert set(map(str, pick.preconditions)) == {
        "not estop()",
        "free(right)",
        "on(bottle, table)",
        "reachable(right, bottle)",
    }
    assert set(map(str, pick.effects)) == {
        "bound(bottle, right)",
        "not free(right)",
        "not on(bottle, table)",
        "not at_home(right)",
    }
    action = pick.to_action("a0")
    assert isinstance(action, Action) and action.name == "pick" and action.steps == []
    assert msgspec.structs.asdict(action)["preconditions"] == pick.preconditions


def test_an_action_survives_the_wire_inside_a_plan(scene_start, task_planner):
    plan = task_planner.plan(*observe(scene_start("plug")), [DISCONNECTED])
    actions = [a.to_action(f"a{i}") for i, a in enumerate(plan.actions)]
    message = Plan(Header("sim", 0, 0), "p0", 0, plan.goal, actions)
    assert decode(encode(message), Plan) == message


def test_a_symbolic_replan_from_a_held_bottle_hands_it_over(scene_start, task_planner):
    sim = scene_start("coaster_handover")
    grasp(sim, "bottle", "right")
    observed, world = observe(sim)
    assert Fact("bound", ("bottle", "right")) in observed.facts
    plan = task_planner.plan(observed, world, [ON_COASTER])
    assert steps(plan) == ["handover(right, left, bottle, handover_zone)", "place(left, bottle, coaster)"]
    assert_valid(plan)


def test_a_negated_goal_and_a_home_goal_are_planned(scene_start, task_planner):
    plan = task_planner.plan(
        *observe(scene_start("plug")),
        [Fact("connected", ("plug", "socket"), False), Fact("at_home", ("right",))],
    )
    assert [a.name for a in plan.actions] == ["grasp", "pull", "home"]
    assert_valid(plan)


def test_a_goal_that_already_holds_needs_no_action(scene_start, task_planner):
    plan = task_planner.plan(*observe(scene_start("coaster")), [Fact("on", ("bottle", "table"))])
    assert plan.actions == []


def test_a_coaster_no_arm_reaches_is_no_plan_naming_it_and_the_ik_misses(scene_start, task_planner):
    sim = scene_start("coaster")
    sim.inject(MoveObject("coaster", pose=Pose(position=Vec3(0.70, 0.55, -0.332))))
    sim.step(100)
    with pytest.raises(NoSymbolicPlanError) as caught:
        task_planner.plan(*observe(sim), [ON_COASTER])
    message = str(caught.value)
    assert "no symbolic plan for goal [on(bottle, coaster)]" in message
    assert "no arm reaches coaster" in message
    assert "IK for coaster: left misses by" in message and "right misses by" in message
    assert "on(coaster, table)" in caught.value.facts


def test_a_pressed_estop_is_no_plan_saying_so(scene_start, task_planner):
    sim = scene_start("pour")
    sim.inject(SetEStop(True))
    with pytest.raises(NoSymbolicPlanError, match="e-stop is pressed"):
        task_planner.plan(*observe(sim), [POURED])


def test_a_goal_naming_an_unknown_object_is_refused_with_the_known_ones(scene_start, task_planner):
    with pytest.raises(
        UnknownObjectError, match=r"goal on\(bottle, ceiling\) names unknown object 'ceiling'.*coaster"
    ):
        task_planner.plan(*observe(scene_start("coaster")), [Fact("on", ("bottle", "ceiling"))])


@pytest.mark.parametrize(
    ("goal", "error", "match"),
    [
        ([], MalformedGoalError, "the goal is empty"),
        (
            [Fact("on_top", ("bottle", "coaster"))],
            UnknownPredicateError,
            "unknown predicate 'on_top'; known: bound",
        ),
        ([Fact("on", ("bottle",))], MalformedFactError, r"has 1 arguments; on\(item, surface\) takes 2"),
        ([Fact("on", ("bottle", "right"))], MalformedFactError, "'right' is a arm, on's s must be a surface"),
        ([Fact("poured", ("bottle", "coaster"))], MalformedFactError, "'bottle' is a movable"),
    ],
)
def test_malformed_goals_get_specific_errors(goal, error, match, scene_start, task_planner):
    with pytest.raises(error, match=match) as caught:
        task_planner.plan(*observe(scene_start("coaster")), goal)
    assert isinstance(caught.value, PlannerError)


def test_a_malformed_observed_fact_is_refused_as_an_observation(symbolic):
    objects = {"right": "arm", "bottle": "movable", "table": "surface"}
    with pytest.raises(MalformedFactError, match=r"observed fact bound\(bottle\) has 1 arguments"):
        symbolic.solve(objects, [Fact("bound", ("bottle",))], [Fact("on", ("bottle", "table"))])
    with pytest.raises(
        UnknownObjectError, match=r"observed fact on\(bottle, shelf\) names unknown object 'shelf'"
    ):
        symbolic.solve(objects, [Fact("on", ("bottle", "shelf"))], [Fact("on", ("bottle", "table"))])


def test_solving_prints_nothing(scene_start, task_planner, capfd):
    observed, world = observe(scene_start("coaster_handover"))
    capfd.readouterr()
    task_planner.plan(observed, world, [ON_COASTER])
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_object_types_come_from_the_table_then_the_world_description(scene_start, symbolic):
    _, world = observe(scene_start("pour"))
    types = symbolic.object_types(world, ["left", "right"], ["handover_zone"])
    assert types == {
        "left": "arm",
        "right": "arm",
        "handover_zone": "zone",
        "table": "surface",
        "container": "container",
        "target": "receptacle",
    }
    assert symbolic.lineage("receptacle") == ("receptacle", "surface", "item", "location")


def test_an_unreadable_domain_or_type_table_is_a_domain_error(tmp_path):
    broken = tmp_path / "broken.pddl"
    broken.write_text("(define (domain broken) (:predicates (on ?x")
    with pytest.raises(DomainError, match="cannot read PDDL domain"):
        SymbolicPlanner(domain=broken)
    types = tmp_path / "objects.toml"
    types.write_text('[types]\nbottle = "bottel"\n')
    with pytest.raises(DomainError, match=r"types \['bottel'\] are not declared"):
        SymbolicPlanner(object_types=types)


def test_solves_at_the_same_time_in_one_directory_each_get_their_own_plan():
    """Fast Downward writes its translated task to a file: each solve keeps its own (campaign workers)."""

    def solve(name: str) -> list[set[str]]:
        planner = SymbolicPlanner()
        objects = {"right": "arm", "left": "arm", name: "movable", "table": "surface", "coaster": "surface"}
        facts = [
            Fact("free", ("right",)),
            Fact("free", ("left",)),
            Fact("on", (name, "table")),
            Fact("reachable", ("right", name)),
            Fact("reachable", ("right", "coaster")),
        ]
        goal = [Fact("on", (name, "coaster"))]
        return [
            {v for a in planner.solve(objects, facts, goal).actions for v in a.args.values()}
            for _ in range(4)
        ]

    names = [f"bottle{i}" for i in range(3)]
    with ThreadPoolExecutor(len(names)) as pool:
        plans = dict(zip(names, pool.map(solve, names), strict=True))
    for name, named in plans.items():
        assert all(name in args and not (args & (set(names) - {name})) for args in named), (name, named)

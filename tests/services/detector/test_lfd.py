"""Learning the pick-and-place from five recorded demonstrations (true segments) and running it.

The demonstrations are recorded once for the module (about 10 s): the twin plays the planner's
pick-and-place five times, the bottle and the coaster placed anew each time. What is learned is checked
as data (the sequence, the DMPs' fit, the gripper events), the plan as the executor and the labels see
it, and the physical outcome of running it in the twin for placements the demonstrations never showed.
"""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from cli.detector.collect.config import DemoConfig
from cli.detector.collect.demos import record_demos
from cli.detector.collect.store import load_demos
from cli.detector.collect.tasks import staged
from cli.lfd.trials import lfd_success_rate, new_task, run_trial
from common.messages import Header
from services.detector.labels import label_map, step_name
from services.detector.lfd import LfdError, Segment, learn, learn_demos, plan_for

SEQUENCE = ["move", "pick", "transport", "place"]


@pytest.fixture(scope="module")
def demos(tmp_path_factory, hybrid):
    out = tmp_path_factory.mktemp("demos")
    record_demos(DemoConfig(n=5, seed=0), out, planner=hybrid)
    return load_demos(out)


@pytest.fixture(scope="module")
def learned(demos):
    return learn_demos(demos)  # the true segments


def _observed(task):
    sim = staged(task)
    return sim.observe(Header(robot="sim", seq=0, stamp_ns=sim.time_ns))


def test_five_demonstrations_give_move_pick_transport_place_with_one_dmp_each(learned):
    assert learned.sequence == SEQUENCE
    assert (learned.demos, learned.used) == (5, 5)
    assert [a.label for a in learned.actions] == SEQUENCE
    assert {a.arm for a in learned.actions} == {"right"}
    for action in learned.actions:
        assert action.fit_rad < 0.05, (
            f"{action.label} DMP fits its demonstrations to {action.fit_rad:.3f} rad"
        )


def test_the_grasp_and_the_release_cut_pick_and_place_at_the_gripper_events(learned):
    grippers = {a.label: [p.gripper for p in a.phases] for a in learned.actions}
    assert grippers == {"move": [None], "pick": [0.0, None], "transport": [None], "place": [1.0, None]}
    reach, lift = learned.actions[1].phases
    assert np.linalg.norm(reach.offset) < 0.02  # the jaws close around the bottle's centre
    assert lift.offset[2] - reach.offset[2] > 0.05  # then the hand rises


def test_the_plan_labels_its_steps_as_learned_and_binds_and_releases_the_bottle(learned, kinematics):
    plan = plan_for(learned, _observed(new_task(0, 0)), kinematics)
    labels = label_map()
    per_step = [labels.label_of(a.name, step_name(a.id, s.id)) for a in plan.actions for s in a.steps]
    assert [x for i, x in enumerate(per_step) if i == 0 or per_step[i - 1] != x] == SEQUENCE
    steps = {s.id.split(".")[1]: s for a in plan.actions for s in a.steps}
    assert steps["close"].binds == {"bottle": "right"} and steps["close"].gripper.opening == 0.0
    assert steps["open"].releases == ["bottle"] and steps["open"].gripper.opening == 1.0
    assert "bottle" in steps["carry"].expected_in_hand


def test_the_plan_for_a_new_placement_puts_the_bottle_on_the_coaster(learned, demos, kinematics):
    """Upright on the coaster with its whole base on it (centres within 17 mm: the coaster's radius less
    the bottle's). Not the scene's own 10 mm (``trial.success``): this placement's bottle lands 8.0 to 9.5
    mm from the coaster's centre over 12 perturbed starts (``RTAMP_TWIN_PERTURB`` 0-11), so whether it
    is within 10 mm is a CPU's luck."""
    task = new_task(0, 0)
    bottle = next(m.delta for m in task.moves if m.object == "bottle")
    shown = [m["delta"] for d in demos.manifest["demos"] for m in d["moves"] if m["object"] == "bottle"]
    assert all(np.hypot(bottle.x - d[0], bottle.y - d[1]) > 0.005 for d in shown)  # a new placement
    trial = run_trial(learned, task, kinematics)
    assert trial.plan_end == "finished", trial
    assert trial.measures["bottle_on_coaster"] == trial.measures["bottle_upright"] == 1.0, trial
    assert trial.measures["bottle_coaster_distance_m"] <= 0.017, trial


def test_the_success_rate_counts_the_trials_that_put_the_bottle_on_the_coaster(learned, kinematics):
    rate = lfd_success_rate(learned, 2, seed=1, kinematics=kinematics)
    assert rate.n == len(rate.trials) == 2
    assert rate.successes == sum(t.success for t in rate.trials) and rate.rate == rate.successes / 2
    assert all(t.plan_end == "finished" for t in rate.trials)


def test_a_sequence_with_an_action_no_step_is_learned_for_is_refused(demos):
    segmentations = [
        [Segment("pour" if s[0] == "transport" else s[0], s[1], s[2]) for s in demo]
        for demo in demos.segments
    ]
    context = demos.manifest["demos"][0]["context"]
    with pytest.raises(LfdError, match="pour"):
        learn(
            demos.trajectories,
            segmentations,
            demos.manifest["features"],
            object=context["object"],
            target=context["target"],
        )


def test_a_state_without_the_target_is_refused_naming_it(learned, kinematics):
    observed = _observed(new_task(0, 0))
    objects = {k: v for k, v in observed.objects.items() if k != "coaster"}
    with pytest.raises(LfdError, match="coaster"):
        plan_for(learned, msgspec.structs.replace(observed, objects=objects), kinematics)

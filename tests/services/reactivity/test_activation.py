"""Monitor instances appear and disappear with their bindings; explicit ones follow their step."""

from __future__ import annotations

import msgspec

from common.messages import Fact
from services.reactivity.activation import Activation
from services.reactivity.library import BUILTIN_DIR, load_library
from tests.services.reactivity.builders import MS, expected, monitor_command, observed
from tests.services.reactivity.test_monitors import snapshot

RTS = load_library([BUILTIN_DIR]).rts
IN_HAND = "in_hand(hand=right, object=container)"
PULL = {"a": "right", "p": "plug", "s": "socket", "hand": "right"}
"""What the executor binds for the pull step: the action's arguments and the step's hand."""
DISCONNECT = "disconnect(a=right, hand=right, p=plug, s=socket)@pull"


def _ids(act: Activation) -> set[str]:
    return set(act.instances)


def test_always_rts_run_from_the_first_sample_and_in_hand_exactly_while_bound_holds():
    act = Activation(RTS)
    change = act.update(snapshot(observed(0), expected(bound=False)))
    assert {i.id for i in change.added} == {
        "estop()",
        "object_localization(object=container)",
        "object_localization(object=target)",
    }
    change = act.update(snapshot(observed(MS), expected(bound=True)))
    assert [i.id for i in change.added] == [IN_HAND]
    assert [i.id for i in change.removed] == ["object_localization(object=container)"]
    assert not act.update(snapshot(observed(2 * MS), expected(bound=True)))
    change = act.update(snapshot(observed(3 * MS), expected(bound=False)))
    assert [i.id for i in change.removed] == [IN_HAND]


def test_a_new_action_re_resolves_the_parameters_of_a_running_instance():
    act = Activation(RTS)
    act.update(snapshot(observed(0), expected("pick")))
    held = act.instances[IN_HAND]
    assert held.params.values["position_m"] == 0.03
    change = act.update(snapshot(observed(MS), expected("pour", {"r": "narrow_bottle"})))
    assert change.reparametrised and act.instances[IN_HAND] is held
    assert held.params.values["position_m"] == 0.006
    assert held.params.sources["position_m"] == "actions.pour.args[0]"


def test_in_hand_leaves_a_held_plug_alone_while_it_is_seen_in_its_socket():
    act = Activation(RTS)
    holding = expected("pull", PULL, facts=[Fact("bound", ("plug", "right"))])
    seated = msgspec.structs.replace(observed(0), facts=[Fact("connected", ("plug", "socket"))])
    act.update(snapshot(seated, holding))
    assert IN_HAND in act.instances and "in_hand(hand=right, object=plug)" not in act.instances
    change = act.update(snapshot(observed(MS), holding))
    assert [i.id for i in change.added] == ["in_hand(hand=right, object=plug)"], "out: in_hand watches it"


def test_an_explicit_monitor_runs_from_its_start_command_until_its_step_stops_or_times_out():
    act = Activation(RTS)
    act.update(snapshot(observed(0), expected()))
    inst = act.start(monitor_command("start", "disconnect", "pull", PULL), 0)
    assert inst is not None and inst.id == DISCONNECT
    assert act.expired(1_499 * MS) == []
    assert [i.id for i in act.expired(1_500 * MS)] == [inst.id]
    act.start(monitor_command("start", "disconnect", "pull", PULL), 0)
    assert [i.id for i in act.stop_step("p1", "pull")] == [inst.id]


def test_an_explicit_start_without_the_needed_binding_or_of_an_implicit_rt_is_refused(caplog):
    act = Activation(RTS)
    assert act.start(monitor_command("start", "disconnect", "pull", {"hand": "right"}), 0) is None
    assert act.start(monitor_command("start", "in_hand", "pull", {}), 0) is None
    assert act.start(monitor_command("start", "nope", "pull", {}), 0) is None
    assert "without bindings for ['p', 's']" in caplog.text and "is not in the library" in caplog.text

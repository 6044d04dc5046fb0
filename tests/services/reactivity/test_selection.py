"""Selection in a sim-time window: the highest severity wins; exec.halt does not wait."""

from __future__ import annotations

from common.messages import Pose, Trigger
from services.reactivity.selection import Rung, Selector, highest
from tests.services.reactivity.builders import MS

LADDER = ("geom.adapt", "geom.replan", "symb.replan")


def rung(mid: str, *ladder: str, index: int = 0) -> Rung:
    return Rung(mid, ladder or LADDER, index, Trigger(rt="t", monitor_id=mid))


def test_triggers_within_the_window_go_out_together_when_it_closes():
    sel = Selector(0.01)
    assert sel.offer([rung("a")], 0) == []
    assert sel.offer([rung("b", "symb.replan")], 5 * MS) == []
    batch = sel.offer([], 10 * MS)
    assert [r.monitor_id for r in batch] == ["a", "b"] and highest(batch) == "symb.replan"
    assert sel.offer([], 20 * MS) == []


def test_exec_halt_closes_the_window_on_the_sample_that_shows_it():
    sel = Selector(0.01)
    sel.offer([rung("a")], 0)
    batch = sel.offer([rung("estop", "exec.halt")], MS)
    assert highest(batch) == "exec.halt" and len(batch) == 2


def test_a_zero_window_selects_on_the_same_sample():
    assert len(Selector(0.0).offer([rung("a")], 0)) == 1


def test_monitors_that_go_away_before_the_window_closes_are_dropped():
    sel = Selector(0.01)
    sel.offer([rung("a"), rung("b")], 0)
    sel.drop({"a"})
    assert [r.monitor_id for r in sel.offer([], 10 * MS)] == ["b"]


def test_a_rung_climbs_its_own_ladder_then_falls_back_on_teleop():
    r = rung("a")
    assert r.next("geom.adapt").policy == "geom.replan"
    assert r.next("geom.replan").policy == "symb.replan"
    assert r.next("symb.replan").policy == "teleop.error"
    assert r.next("teleop.error") is None
    assert rung("b", "geom.adapt").next("symb.replan").policy == "teleop.error"


def _about(mid: str, obj: str) -> Rung:
    return Rung(mid, LADDER, 0, Trigger(rt="t", monitor_id=mid, offsets={obj: Pose()}))


def test_a_window_naming_an_object_still_moving_fast_waits_until_it_stops_or_settle_s_ran_out():
    sel = Selector(0.01, settle_s=0.1)
    assert sel.offer([_about("a", "coaster")], 0, frozenset({"coaster"})) == []
    assert sel.offer([], 30 * MS, frozenset({"coaster"})) == [], "still on its way"
    assert [r.monitor_id for r in sel.offer([], 40 * MS, frozenset())] == ["a"]
    sel.offer([_about("b", "coaster")], 100 * MS, frozenset({"coaster"}))
    assert sel.offer([], 190 * MS, frozenset({"coaster"})) == []
    assert [r.monitor_id for r in sel.offer([], 200 * MS, frozenset({"coaster"}))] == ["b"]
    sel.offer([_about("c", "bottle")], 300 * MS, frozenset({"coaster"}))
    assert len(sel.offer([], 310 * MS, frozenset({"coaster"}))) == 1, "another object moving: no wait"

"""Lockstep waits for every clocked service; the pacer holds sim time to the wall clock."""

from __future__ import annotations

import threading
import time

from services.twin.clock import Lockstep, Pacer


def test_lockstep_waits_until_every_clocked_service_acked_the_tick():
    lock = Lockstep(["executor", "reactivity"])
    lock.expect(0)
    assert lock.wait(0, 0.01) == ["executor", "reactivity"]
    lock.ack("executor", 0)
    assert lock.wait(0, 0.01) == ["reactivity"]
    threading.Timer(0.05, lock.ack, ("reactivity", 0)).start()
    started = time.monotonic()
    assert lock.wait(0, 2.0) == []
    assert time.monotonic() - started < 1.0


def test_lockstep_ignores_old_and_unknown_acks_and_forgets_on_restart():
    lock = Lockstep(["executor"])
    lock.expect(30)
    lock.ack("executor", 20)
    lock.ack("executor", 10)
    lock.ack("stranger", 30)
    assert lock.missing(20) == [] and lock.missing(30) == ["executor"]
    lock.restart()
    assert lock.missing(0) == ["executor"]


def test_an_ack_left_over_from_before_a_restart_does_not_count_for_the_new_episode():
    lock = Lockstep(["executor", "gate"])
    lock.expect(5_000)
    lock.ack("executor", 5_000)
    lock.restart()
    lock.ack("gate", 5_000)  # the old episode's last tick, re-sent and acked twice: late
    lock.expect(0)
    assert lock.missing(0) == ["executor", "gate"]
    lock.ack("executor", 0)
    lock.ack("gate", 0)
    assert lock.wait(0, 0.01) == []


def test_pacer_holds_sim_time_to_the_real_time_factor():
    pacer = Pacer(rtf=2.0)
    stop = threading.Event()
    started = time.monotonic()
    pacer.wait_until(200_000_000, stop)
    assert 0.09 <= time.monotonic() - started < 0.3


def test_pacer_re_anchors_instead_of_bursting_when_far_behind():
    pacer = Pacer(rtf=1.0)
    stop = threading.Event()
    time.sleep(0.3)
    pacer.wait_until(0, stop)
    assert pacer.slips == 1
    started = time.monotonic()
    pacer.wait_until(50_000_000, stop)
    assert time.monotonic() - started >= 0.04

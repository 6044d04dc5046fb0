"""A bank debounces in sim time, disarms on firing, and keeps instance state across rebuilds."""

from __future__ import annotations

from services.reactivity.bank import Bank
from services.reactivity.instances import Instance
from services.reactivity.library import BUILTIN_DIR, load_library
from tests.services.reactivity.builders import MS, expected, observed
from tests.services.reactivity.test_monitors import snapshot

IN_HAND = load_library([BUILTIN_DIR]).rts["in_hand"]
PICK = ("pick", {})  # position_m 0.03, debounce_s 0.04


def _bank(*bindings: dict[str, str]) -> Bank:
    bank = Bank(IN_HAND.function)
    bank.sync([Instance.create(IN_HAND, b, PICK, 0) for b in bindings])
    return bank


HELD = {"object": "container", "hand": "right"}


def _fires(bank: Bank, t_ms: int, dx: float) -> bool:
    return bank.evaluate(snapshot(observed(t_ms * MS, container_dx=dx), expected("pick"))) == [0]


def test_a_deviation_fires_once_it_has_lasted_the_debounce_in_sim_time():
    bank = _bank(HELD)
    assert [_fires(bank, t, 0.05) for t in (0, 20, 39)] == [False] * 3
    assert _fires(bank, 40, 0.05)


def test_noise_that_clears_within_the_debounce_never_fires():
    bank = _bank(HELD)
    pattern = [0.05, 0.05, 0.0, 0.05, 0.05, 0.0, 0.05, 0.0] * 5
    assert not any(_fires(bank, 20 * i, dx) for i, dx in enumerate(pattern))


def test_hysteresis_keeps_the_timer_running_between_release_and_threshold():
    bank = _bank(HELD)
    assert not _fires(bank, 0, 0.05)
    assert not _fires(bank, 20, 0.026)  # under the 0.03 tolerance, above 0.8 of it: not clear
    assert _fires(bank, 40, 0.05)


def test_a_fired_instance_stays_disarmed_until_rearmed():
    bank = _bank(HELD)
    for t in range(0, 70, 10):
        _fires(bank, t, 0.05)
    assert not any(_fires(bank, t, 0.05) for t in range(70, 300, 10))
    bank.rearm(bank.instances[0].id)
    assert not _fires(bank, 300, 0.05)
    assert _fires(bank, 340, 0.05)


def test_rebuilding_keeps_the_state_of_instances_that_stay():
    bank = _bank(HELD)
    _fires(bank, 0, 0.05)
    other = Instance.create(IN_HAND, {"object": "cup", "hand": "left"}, PICK, 0)
    bank.sync([other, *bank.instances])
    assert bank.row(bank.instances[1].id) == 1 and bank.since_ns.tolist() == [-1, 0]

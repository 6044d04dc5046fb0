"""The stack's access control, probed as an outsider would: plain zenoh puts, subscriptions, queries and
liveliness tokens on a router started with the access file ``rtamp up`` writes for the shipped graph.

For every identity and every key of the graph: what it puts is delivered only on the keys it publishes,
it receives only the keys it subscribes to (everything, for the reading identities), only the reading
identities get answers to queries, and a liveliness token is seen only on a process's own key. A
session with no credential, or a wrong one, is not admitted at all.
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

import pytest

from cli import access
from cli.graph import load
from cli.supervise import StackDir
from common.bus import Bus, BusConfig
from common.errors import BusError
from common.procs import private_router, wait_for
from common.topics import TOPICS, alive_key, alive_pattern, health_pattern, robot_pattern

ROBOT = "sim"
SETTLE_S = 0.5
"""How long a denied sample is given to arrive anyway, after every allowed one has (a leak would show
as a failure; a clean router cannot fail by waiting longer)."""


class Granted:
    """The shipped graph's identities, their credentials and a router enforcing them."""

    def __init__(self, root: Path, router: str) -> None:
        self.root = root
        self.router = router
        self.grants = {g.identity: g for g in access.grants(load(), ROBOT, replay=False)}

    def bus(self, identity: str) -> Bus:
        credential = str(StackDir(self.root).credentials / identity)
        return Bus(
            BusConfig(router=self.router, credential=credential, connect_timeout_ms=5000), ROBOT, identity
        )

    def keys(self) -> list[str]:
        """Every concrete key a graph process or source publishes, and every catalogued topic's key."""
        keys = {key for g in self.grants.values() for key in g.puts if "*" not in key}
        return sorted(keys | {topic.key(ROBOT) for topic in TOPICS.values()})

    def may_receive(self, identity: str, key: str) -> bool:
        grant = self.grants[identity]
        return grant.reads or key in grant.subscribes or robot_pattern(ROBOT) in grant.subscribes


@pytest.fixture(scope="module")
def granted(tmp_path_factory) -> Iterator[Granted]:
    root = tmp_path_factory.mktemp("access")
    stack = StackDir(root)
    stack.root.mkdir(parents=True)
    grants = access.grants(load(), ROBOT, replay=False)
    access.write(stack, grants, ROBOT)
    with private_router(root, access=stack.access) as router:
        yield Granted(root, router)


@pytest.fixture
def witness(granted) -> Iterator[Bus]:
    """A session of the observer's that sends nothing: a session hears its own puts and tokens
    without the router, so what the probing sessions see of their own proves nothing."""
    with granted.bus(access.OBSERVER) as bus:
        yield bus


@pytest.fixture(scope="module")
def sessions(granted) -> Iterator[dict[str, Bus]]:
    opened = {name: granted.bus(name) for name in granted.grants}
    try:
        yield opened
    finally:
        for bus in opened.values():
            bus.close()


def test_the_credentials_are_readable_by_their_owner_only(granted):
    stack = StackDir(granted.root)
    assert stack.credentials.stat().st_mode & 0o777 == 0o700
    for path in (*stack.credentials.iterdir(), stack.access, stack.root / "users"):
        assert path.stat().st_mode & 0o777 == 0o600, path
    assert {p.name for p in stack.credentials.iterdir()} == set(granted.grants)


def test_a_session_without_a_credential_or_with_a_wrong_one_is_not_admitted(granted, tmp_path):
    with pytest.raises(BusError, match="admits only sessions with a credential"):
        Bus(BusConfig(router=granted.router, connect_timeout_ms=1500), ROBOT, "outsider")
    forged = tmp_path / "forged"
    forged.write_text("executor:not-its-password\n")
    with pytest.raises(BusError, match="does not accept the credential of executor"):
        Bus(BusConfig(router=granted.router, credential=str(forged), connect_timeout_ms=1500), ROBOT, "x")


def test_each_identity_puts_only_on_the_keys_the_graph_lets_it_publish(granted, sessions, witness):
    """Every identity puts on every key; a witness that may read everything gets exactly
    the (identity, key) pairs of the graph. Each identity's last put is on a key of its own, so once the
    witness has that one, everything the identity sent before it has been judged by the router."""
    heard: set[tuple[str, str]] = set()
    lock = threading.Lock()

    def on_sample(sample) -> None:
        with lock:
            heard.add((sample.payload.to_bytes().decode(), str(sample.key_expr)))

    witness.session.declare_subscriber(robot_pattern(ROBOT), on_sample)
    time.sleep(SETTLE_S)
    keys = granted.keys()
    for identity, bus in sessions.items():
        for key in keys:
            bus.session.put(key, identity.encode())
        own = [k for k in granted.grants[identity].puts if "*" not in k]
        if own:
            bus.session.put(own[0], identity.encode())
    expected = {(name, key) for name, g in granted.grants.items() for key in keys if key in g.puts}
    wait_for(lambda: expected <= heard, timeout=30)
    time.sleep(SETTLE_S)
    assert heard == expected, f"delivered though not granted: {sorted(heard - expected)}"


def test_each_identity_receives_only_the_keys_the_graph_lets_it_subscribe_to(granted, sessions):
    """Every identity subscribes to every key, one subscription each, and to the robot's every key at
    once in a session of its own; the key's publisher (the graph's) puts on each: an identity hears a key
    only if granted (or its own put, which never leaves its session), and a wide subscription is refused
    whole unless it may read everything."""
    heard: dict[str, set[str]] = defaultdict(set)
    wide: dict[str, set[str]] = defaultdict(set)
    lock = threading.Lock()
    keys = granted.keys()

    def collect(into: dict[str, set[str]], identity: str):
        def on_sample(sample) -> None:
            with lock:
                into[identity].add(str(sample.key_expr))

        return on_sample

    for identity, bus in sessions.items():
        for key in keys:
            bus.session.declare_subscriber(key, collect(heard, identity))
    wide_only = {name: granted.bus(name) for name in granted.grants}
    for identity, bus in wide_only.items():
        bus.session.declare_subscriber(robot_pattern(ROBOT), collect(wide, identity))
    time.sleep(SETTLE_S)
    owner = {key: name for name, g in granted.grants.items() for key in g.puts if "*" not in key}
    published = [key for key in keys if key in owner]
    for key in published:
        sessions[owner[key]].session.put(key, b"x")
    expected = {
        name: {k for k in published if granted.may_receive(name, k) or owner[k] == name}
        for name in granted.grants
    }
    wait_for(lambda: all(expected[n] <= heard[n] for n in expected), timeout=30)
    time.sleep(SETTLE_S)
    for bus in wide_only.values():
        bus.close()
    for name in granted.grants:
        assert heard[name] == expected[name], f"{name} received {sorted(heard[name] - expected[name])}"
        wide_ok = granted.grants[name].reads or robot_pattern(ROBOT) in granted.grants[name].subscribes
        assert wide[name] == (set(published) if wide_ok else set()), name


def test_only_the_reading_identities_get_answers_and_only_from_the_keys_owner(granted, sessions, witness):
    """Each process answers on its health key (a process's own query is answered in its session); a
    process also declares a queryable on another's key (the executor's operator request): no query
    reaches it there."""
    processes = [name for name, g in granted.grants.items() if g.token]
    for name in processes:
        key = f"rt/{ROBOT}/{name}/health"
        sessions[name].session.declare_queryable(key, lambda q, key=key: q.reply(key, b"ok"))
    forged = f"rt/{ROBOT}/executor/operator_request"
    sessions["twin"].session.declare_queryable(forged, lambda q: q.reply(forged, b"forged"))
    time.sleep(SETTLE_S)
    for identity, bus in sessions.items():
        replies = [r.ok for r in bus.session.get(health_pattern(ROBOT), timeout=2.0) if r.ok is not None]
        count = len(processes) if granted.grants[identity].reads else int(identity in processes)
        assert len(replies) == count, (identity, [str(r.key_expr) for r in replies])
    assert [r for r in witness.session.get(forged, timeout=1.0) if r.ok is not None] == []


def test_a_liveliness_token_is_seen_only_on_the_processs_own_key(granted, sessions, witness):
    """The executor's resync trusts the twin's token: every identity declares every other process's
    token and none is seen beside the router's (whose process runs); then each process declares its
    own, and the observer sees those."""
    processes = [name for name, g in granted.grants.items() if g.token and name != "router"]

    def seen() -> set[str]:
        replies = witness.session.liveliness().get(alive_pattern(ROBOT), timeout=2.0)
        return {str(r.ok.key_expr) for r in replies if r.ok is not None}

    liveliness = {name: bus.session.liveliness() for name, bus in sessions.items()}
    forged = [
        liveliness[name].declare_token(alive_key(ROBOT, process))
        for name in sessions
        for process in processes
        if process != name
    ]
    own = []
    router = {alive_key(ROBOT, "router")}
    try:
        time.sleep(SETTLE_S)
        assert seen() == router
        own += [liveliness[name].declare_token(alive_key(ROBOT, name)) for name in processes]
        wait_for(lambda: seen() == router | {alive_key(ROBOT, p) for p in processes}, timeout=30)
    finally:
        for token in forged + own:
            token.undeclare()

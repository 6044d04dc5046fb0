"""Waiting for a stack's processes to be ready, and showing which are still starting.

``rtamp up`` starts every process at once. Each reports ``starting`` on its health while it imports and
warms what must be warm, then declares its liveliness token and reports ``ready`` (or ``degraded``,
with why: the detector without a model) with how long it took from its own start. The wait follows each
process through supervisord (one that exits ends the wait at once, naming it), its health (pushed on
``<robot>/<service>/health``, and asked for every second for what was said before the wait
subscribed), and its token. A process counts as up once it is past ``starting`` and its token is seen.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from rich.console import Console
from rich.live import Live
from rich.text import Text

from cli.supervise import StackDir, StackState
from common.bus import Bus
from common.errors import RtampError
from common.messages import Health
from common.topics import health_pattern

__all__ = [
    "EXITED_STATES",
    "QUERY_TIMEOUT_S",
    "NotUp",
    "Startup",
    "alive_services",
    "raise_if_exited",
    "wait_ready",
]

EXITED_STATES = frozenset({"BACKOFF", "FATAL", "EXITED", "STOPPED", "UNKNOWN"})
"""supervisord states in which a starting process has exited: services wait for the router, so a
process that exits while the stack starts is a fault, not a race."""
_POLL_S = 0.2
_ASK_EVERY_S = 1.0
QUERY_TIMEOUT_S = 0.5
"""How long a query for health or tokens waits for its answers."""


class NotUp(RtampError):
    """A process did not come up; ``service`` names it (its log is what the user reads next)."""

    def __init__(self, service: str, why: str) -> None:
        super().__init__(f"{service} did not come up: {why}")
        self.service, self.why = service, why


class Startup:
    """What is known of each process of one start: its latest health, and when it came up (monotonic
    seconds since the start)."""

    def __init__(self, processes: list[str], began: float) -> None:
        self.processes = list(processes)
        self.began = began
        self.health: dict[str, Health] = {}
        self.up_at: dict[str, float] = {}
        self._lock = threading.Lock()

    def heard(self, _key: str, msg: Any) -> None:
        """A health message (the subscription's and the query's callback)."""
        if isinstance(msg, Health) and msg.service in self.processes:
            with self._lock:
                self.health[msg.service] = msg

    def update(self, alive: set[str], now: float) -> list[str]:
        """Take the tokens seen now; the processes that came up with this call, in graph order."""
        came_up = []
        with self._lock:
            for name in self.waiting():
                health = self.health.get(name)
                if health is not None and health.state != "starting" and name in alive:
                    self.up_at[name] = now - self.began
                    came_up.append(name)
        return came_up

    def waiting(self) -> list[str]:
        return [name for name in self.processes if name not in self.up_at]

    def ready_s(self, name: str) -> float | None:
        """The process's own time from its start to ready (None if it did not say: not our runtime)."""
        health = self.health.get(name)
        return health.ready_s if health is not None and health.ready_s > 0 else None

    def describe(self, name: str) -> str:
        """``starting for 2.1 s``, ``not on the bus yet``: where one waiting process is."""
        health = self.health.get(name)
        if health is None:
            return "not on the bus yet"
        if health.state == "starting":
            return f"starting for {health.uptime_s:.1f} s"
        return f"{health.state}, its liveliness token not seen yet"

    def still_starting(self, now: float) -> Text:
        """``4.2 s, 5/7 up; twin starting for 3.4 s, planner not on the bus yet``: the live line, cut
        with an ellipsis at the terminal's width (a line the terminal wrapped could not be redrawn)."""
        waiting = self.waiting()
        done = len(self.processes) - len(waiting)
        shown = ", ".join(f"{name} {self.describe(name)}" for name in waiting)
        line = f"{now - self.began:4.1f} s, {done}/{len(self.processes)} up; {shown}"
        return Text(line, no_wrap=True, overflow="ellipsis")

    def came_up_line(self, name: str) -> str:
        own = self.ready_s(name)
        state = self.health[name].state
        took = f"ready in {own:.2f} s" if own is not None else f"up after {self.up_at[name]:.2f} s"
        return f"  {name:<11} {took}" + ("" if state == "ready" else f" ({state})")


def wait_ready(
    stack: StackDir, state: StackState, bus: Bus, *, began: float, timeout: float, console: Console
) -> Startup:
    """Return once every process is up; raise :class:`NotUp` naming the first that exited or is still
    starting ``timeout`` seconds after ``began`` (monotonic: when the start was asked for). One line per
    process as it comes up goes to ``console``, and on a terminal a live line of those still starting."""
    startup = Startup(state.processes, began)
    deadline = began + timeout
    bus.subscribe_any(health_pattern(state.robot), startup.heard)
    asked = 0.0
    with _live(console) as show:
        while True:
            now = time.monotonic()
            raise_if_exited(stack, startup.waiting())
            if now - asked >= _ASK_EVERY_S:
                for key, msg in bus.query(health_pattern(state.robot), timeout=QUERY_TIMEOUT_S):
                    startup.heard(key, msg)
                asked = now
            for name in startup.update(alive_services(bus, state.robot), time.monotonic()):
                console.print(startup.came_up_line(name), markup=False, highlight=False)
            if not startup.waiting():
                return startup
            if now > deadline:
                raise _timed_out(startup, timeout)
            show(startup.still_starting(now))
            time.sleep(_POLL_S)


def _timed_out(startup: Startup, timeout: float) -> NotUp:
    """Named first: a process that never got on the bus, before one that is still starting (slow, not
    stuck); the others still waiting are listed after it."""
    name, *others = sorted(startup.waiting(), key=lambda n: n in startup.health)
    why = f"{startup.describe(name)} after {timeout:g} s (--timeout)"
    if others:
        why += "; still waiting too: " + ", ".join(f"{n} {startup.describe(n)}" for n in others)
    return NotUp(name, why)


def raise_if_exited(stack: StackDir, names: list[str]) -> None:
    """Raise :class:`NotUp` for the first of ``names`` that supervisord says has exited."""
    for info in stack.processes():
        if info["name"] in names and info["statename"] in EXITED_STATES:
            raise NotUp(info["name"], f"it exited (supervisor says {info['statename']})")


def alive_services(bus: Bus, robot: str) -> set[str]:
    """The services of ``robot`` whose liveliness tokens are on the bus now."""
    return {service for _, service in bus.alive(robot, timeout=QUERY_TIMEOUT_S)}


@contextmanager
def _live(console: Console) -> Iterator[Callable[[Text], None]]:
    """A function showing one transient line on a terminal (rich's Live), and nothing elsewhere."""
    if not console.is_terminal:
        yield lambda _line: None
        return
    with Live(console=console, transient=True, auto_refresh=False) as live:
        yield lambda line: live.update(line, refresh=True)

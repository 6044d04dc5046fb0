"""The reactivity service loop: the bus in front of :class:`~services.reactivity.engine.Engine`.

Zenoh callbacks only queue the decoded messages; one thread (the one that
calls :meth:`ReactivityService.run`) feeds them to the engine in arrival
order and publishes what it returns, so the domain needs no locks. After each
observed state it publishes the reactions that sample caused and *then* its
tick-ack (stamped with that state's sim time), so in lockstep the twin never
advances past a sample whose reaction is not out yet. The monitor status goes
out on every change, every ``status_period_s`` of sim time, and on the wall
clock while no samples come, so tools see it when the twin is paused.
"""

from __future__ import annotations

import importlib
import logging
import queue
import threading
import time
from collections import Counter
from typing import Annotated, Literal

import msgspec

from common.bus import Bus, Publisher
from common.config import ServiceConfig
from common.errors import ConfigError
from common.messages import MonitorStatus, ObservedState, TickAck
from common.runtime import Service, State
from common.topics import (
    EXPECTED,
    MONITOR_COMMAND,
    MONITOR_STATUS,
    OBSERVED,
    POLICY_RESULT,
    REACTION,
    REACTION_EVENT,
    STEP_EVENT,
    UPDATE_RESULT,
    VERDICT,
    tick_ack_topic,
)
from services.reactivity.engine import Engine, EngineConfig
from services.reactivity.library import BUILTIN_DIR, Library, load_library

__all__ = ["ReactivityConfig", "ReactivityService"]

log = logging.getLogger(__name__)

Seconds = Annotated[float, msgspec.Meta(ge=0, le=3600)]
INPUTS = (OBSERVED, EXPECTED, STEP_EVENT, MONITOR_COMMAND, UPDATE_RESULT, POLICY_RESULT, VERDICT)


class ReactivityConfig(ServiceConfig, kw_only=True, forbid_unknown_fields=True):
    """Where the RTs come from, what to do with a bad one, and the sim-time windows.

    ``library`` lists extra RT directories, loaded after the shipped one
    (unless ``builtin_library`` is false). ``on_invalid_rt``: ``refuse`` stops
    the service at start (no liveliness token, so an executor in reactive mode
    holds the robot); ``skip`` starts with the valid RTs, logs every refused
    file as an error and reports ``degraded`` with them. ``monitor_modules``
    are imported first, so the monitoring functions they register can be named.
    """

    library: list[str] = []
    builtin_library: bool = True
    on_invalid_rt: Literal["refuse", "skip"] = "refuse"
    monitor_modules: list[str] = []
    selection_window_s: Annotated[float, msgspec.Meta(ge=0, le=10)] = 0.01
    reply_timeout_s: Annotated[float, msgspec.Meta(gt=0, le=3600)] = 10.0
    status_period_s: Annotated[float, msgspec.Meta(gt=0, le=60)] = 0.25
    settle_speed_m_s: Annotated[float, msgspec.Meta(gt=0, le=100)] = 1.0
    settle_s: Annotated[float, msgspec.Meta(ge=0, le=10)] = 0.5


def load(config: ReactivityConfig) -> Library:
    """The configured RT library; raises :class:`RtError` listing every bad file under ``refuse``."""
    for module in config.monitor_modules:
        importlib.import_module(module)
    dirs = ([str(BUILTIN_DIR)] if config.builtin_library else []) + list(config.library)
    library = load_library(dirs)
    if library.errors and config.on_invalid_rt == "refuse":
        shown = "\n  ".join(str(e) for e in library.errors)
        raise ConfigError(f"{len(library.errors)} RT file(s) refused (on_invalid_rt: refuse):\n  {shown}")
    for err in library.errors:
        log.error("RT file refused, its monitors will not run: %s", err)
    return library


class ReactivityService(Service[ReactivityConfig]):
    """Runs the RT library's monitors beside execution; degraded while RTs are refused or a sample failed."""

    name = "reactivity"
    Config = ReactivityConfig

    def __init__(self, config: ReactivityConfig, bus: Bus) -> None:
        super().__init__(config, bus)
        self._inbox: queue.SimpleQueue[msgspec.Struct] = queue.SimpleQueue()
        self._last_tick = -1
        self._failure = ""
        self._status: MonitorStatus | None = None
        self._handled: Counter[str] = Counter()

    def setup(self) -> None:
        cfg = self.config
        self.library = load(cfg)
        self.engine = Engine(
            self.library,
            EngineConfig(
                cfg.robot,
                cfg.selection_window_s,
                cfg.reply_timeout_s,
                cfg.status_period_s,
                cfg.settle_speed_m_s,
                cfg.settle_s,
            ),
        )
        pubs = [self.bus.publisher(t) for t in (REACTION, REACTION_EVENT, MONITOR_STATUS)]
        self._publishers: dict[type, Publisher] = {p.topic.type: p for p in pubs}
        self._acks = self.bus.publisher(tick_ack_topic(self.name))
        for topic in INPUTS:
            self.bus.subscribe(topic, self._inbox.put)
        self.bus.serve(MONITOR_STATUS.key(cfg.robot), self._last_status)
        log.info("RTs loaded: %s", ", ".join(sorted(self.library.rts)) or "none")

    def run(self, stop: threading.Event) -> None:
        idle_since = time.monotonic()
        while not stop.is_set():
            try:
                msg = self._inbox.get(timeout=0.05)
            except queue.Empty:
                if time.monotonic() - idle_since >= self.config.status_period_s:
                    self._publish_status()
                    idle_since = time.monotonic()
                continue
            self._process(msg)
            idle_since = time.monotonic()

    def condition(self) -> tuple[State, str]:
        if self._failure:
            return "degraded", self._failure
        if self.library.errors:
            return "degraded", f"{len(self.library.errors)} RT file(s) refused: " + "; ".join(
                str(e) for e in self.library.errors
            )
        return "ready", ""

    def _process(self, msg: msgspec.Struct) -> None:
        if isinstance(msg, ObservedState) and msg.header.stamp_ns == self._last_tick:
            self._ack(msg.header.stamp_ns)  # re-sent by a waiting lockstep twin: handled once
            return
        try:
            for out in self.engine.handle(msg):
                pub = self._publishers[type(out)]
                pub.publish(msgspec.structs.replace(out, header=pub.header(out.header.stamp_ns)))
        except Exception as err:  # one bad sample must not stop the monitors or the lockstep
            log.exception("handling %s failed", type(msg).__name__)
            self._failure = f"handling a {type(msg).__name__} failed: {err!r}"
        self._handled[type(msg).__name__] += 1
        if isinstance(msg, ObservedState):
            self._last_tick = msg.header.stamp_ns
            self._ack(self._last_tick)
            if self.engine.status_due():
                self._publish_status()

    def _ack(self, stamp: int) -> None:
        self._acks.publish(TickAck(header=self._acks.header(stamp), service=self.name, stamp_ns=stamp))

    def _publish_status(self) -> None:
        status = self.engine.status()
        pub = self._publishers[MonitorStatus]
        self._status = msgspec.structs.replace(status, header=pub.header(status.header.stamp_ns))
        pub.publish(self._status)

    def _last_status(self) -> MonitorStatus:
        """The last status published, with the live ``handled`` counts (answered on a zenoh thread)."""
        status = self._status or MonitorStatus(header=self._acks.header(0), library=sorted(self.library.rts))
        return msgspec.structs.replace(status, handled=dict(self._handled))

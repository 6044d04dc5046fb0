"""The twin on the bus: the physics loop, its clock, and the traffic around it.

Commands, injections and episode requests arrive on zenoh's threads; they are
queued and applied by the physics loop between control periods, so MuJoCo's
data is only ever touched by one thread and every change lands on a period
boundary (which keeps lockstep runs repeatable). Each period the loop applies
what arrived, publishes the observed state stamped with sim time, waits (for the
clocked services' tick-acks in lockstep, for the wall clock when free-running)
and steps the physics.

Sensor latency is a delay line of whole control periods: each period's
observation goes in, and the one published is the observation made
``latency_s`` earlier, stamped with the sim time it was made at (until the line
has filled, the oldest there is: the episode's first). In lockstep the twin
then waits for the tick-acks of that stamp, the one the services saw.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections import deque
from collections.abc import Callable
from typing import Annotated, Literal

import msgspec

from common.config import ServiceConfig
from common.errors import ConfigError, RtampError
from common.messages import (
    CommandLease,
    CommandResult,
    CommandStatus,
    EpisodeRequest,
    GripperCommand,
    Injection,
    InjectionResult,
    JointTrajectorySegment,
    MoveObject,
    ObservedState,
    SetNoise,
    TickAck,
)
from common.runtime import Service, State
from common.topics import (
    COMMAND_LEASE,
    COMMAND_RESULT,
    EPISODE,
    GEOMETRY,
    GRIPPER_COMMAND,
    INJECTION,
    INJECTION_RESULT,
    JOINT_COMMAND,
    OBSERVED,
    OUTCOME,
    WORLD,
    Topic,
    tick_ack_topic,
)
from services.twin.clock import Lockstep, Pacer
from services.twin.sim import Sim

__all__ = ["TwinConfig", "TwinService"]

log = logging.getLogger(__name__)

_REPUBLISH_S = 0.5
"""While waiting in lockstep, the current tick is re-sent this often, so a late-starting service sees it."""


class TwinConfig(ServiceConfig, kw_only=True, forbid_unknown_fields=True):
    """What world to simulate and how to clock it.

    ``observe_hz`` is the control period's rate; it must divide the physics
    rate. In ``lockstep`` the services in ``clocked`` must ack every tick.
    ``latency_s`` delays the observed state by that much sim time (rounded to
    whole control periods); ``geometry_hz`` is how often (sim time) the robot's
    geometry goes out for viewers, 0 for never.
    """

    scene: str = "pour"
    seed: int = 0
    model: str = "openarm"
    observe_hz: Annotated[float, msgspec.Meta(gt=0, le=500)] = 100.0
    clock: Literal["free", "lockstep"] = "free"
    real_time_factor: Annotated[float, msgspec.Meta(gt=0, le=1000)] = 1.0
    clocked: list[str] = msgspec.field(default_factory=lambda: ["executor", "reactivity"])
    world_period_s: Annotated[float, msgspec.Meta(gt=0)] = 1.0
    geometry_hz: Annotated[float, msgspec.Meta(ge=0, le=500)] = 5.0
    latency_s: Annotated[float, msgspec.Meta(ge=0, le=10)] = 0.0
    noise: bool = True
    wait_warn_s: Annotated[float, msgspec.Meta(gt=0)] = 5.0


class TwinService(Service[TwinConfig]):
    """Publishes observed state, world description, outcomes; applies commands and faults."""

    name = "twin"
    Config = TwinConfig

    def setup(self) -> None:
        cfg = self.config
        self.sim = Sim(cfg.scene, cfg.seed, robot=cfg.model)
        if not cfg.noise:
            self.sim.inject(SetNoise())
        self._steps = self._steps_per_period(cfg.observe_hz)
        self._inbox: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._waiting_on: list[str] = []
        self._next_world_ns = self._next_geometry_ns = 0
        self._geometry_period_ns = round(1e9 / cfg.geometry_hz) if cfg.geometry_hz > 0 else 0
        delay = round(cfg.latency_s * cfg.observe_hz)
        self._delay: deque[ObservedState] = deque(maxlen=delay + 1)
        if delay:
            log.info("observed state delayed by %d control periods (%g s)", delay, delay / cfg.observe_hz)
        self.lockstep = Lockstep(cfg.clocked) if cfg.clock == "lockstep" else None
        self._pacer = Pacer(cfg.real_time_factor)
        pub = self.bus.publisher
        self._observed = pub(OBSERVED)
        self._world, self._outcome, self._geometry = pub(WORLD), pub(OUTCOME), pub(GEOMETRY)
        self._injection_result, self._command_result = pub(INJECTION_RESULT), pub(COMMAND_RESULT)
        queued = self._queued
        self.bus.subscribe(JOINT_COMMAND, queued(self._on_command))
        self.bus.subscribe(GRIPPER_COMMAND, queued(self._on_command))
        self.bus.subscribe(COMMAND_LEASE, queued(self._on_lease))
        self.bus.subscribe(INJECTION, queued(self._on_injection))
        self.bus.subscribe(EPISODE, queued(self._on_episode))
        if self.lockstep is not None:
            for service in cfg.clocked:
                self.bus.subscribe(tick_ack_topic(service), self._on_tick_ack)

    def _steps_per_period(self, hz: float) -> int:
        period_ns = 1e9 / hz
        steps = round(period_ns / self.sim.dt_ns)
        if steps < 1 or abs(steps * self.sim.dt_ns - period_ns) > 1:
            physics_hz = 1e9 / self.sim.dt_ns
            raise ConfigError(f"observe_hz={hz:g} must divide the physics rate of {physics_hz:g} Hz")
        return steps

    def run(self, stop: threading.Event) -> None:
        self._pacer.restart(self.sim.time_ns)
        while not stop.is_set():
            self._drain()
            observed = self._delayed_observation()
            if self.lockstep is not None:
                self.lockstep.expect(observed.header.stamp_ns)
            self._observed.publish(observed)
            self._publish_world_if_due()
            self._publish_geometry_if_due()
            if self.lockstep is not None and not self._wait_for_acks(observed, stop):
                return
            self._drain()
            self.sim.step(self._steps)
            expired = self.sim.take_expired()
            if expired is not None:
                self._answer(expired[0], "held", expired[1], JOINT_COMMAND)
            if self.lockstep is None:
                self._pacer.wait_until(self.sim.time_ns, stop)

    def condition(self) -> tuple[State, str]:
        if self._waiting_on:
            return "degraded", f"lockstep: waiting for tick-acks from {', '.join(self._waiting_on)}"
        return "ready", ""

    def _wait_for_acks(self, observed: ObservedState, stop: threading.Event) -> bool:
        """Block until every clocked service acked this tick; False when asked to stop."""
        waited = 0.0
        while missing := self.lockstep.wait(observed.header.stamp_ns, _REPUBLISH_S):
            if stop.is_set():
                return False
            waited += _REPUBLISH_S
            if waited >= self.config.wait_warn_s and self._waiting_on != missing:
                log.warning("lockstep tick %d ns: no ack yet from %s", observed.header.stamp_ns, missing)
                self._waiting_on = missing
            self._observed.publish(observed)
        self._waiting_on = []
        return True

    def _delayed_observation(self) -> ObservedState:
        """Observe now into the delay line; what it gives back (``latency_s`` old) is what is published."""
        self._delay.append(self.sim.observe(self._observed.header(self.sim.time_ns)))
        return self._delay[0]

    def _publish_geometry_if_due(self) -> None:
        if self._geometry_period_ns and self.sim.time_ns >= self._next_geometry_ns:
            self._geometry.publish(self.sim.robot_geometry(self._geometry.header(self.sim.time_ns)))
            self._next_geometry_ns = self.sim.time_ns + self._geometry_period_ns

    def _publish_world_if_due(self, force: bool = False) -> None:
        if force or self.sim.time_ns >= self._next_world_ns:
            self._world.publish(self.sim.world(self._world.header(self.sim.time_ns)))
            self._next_world_ns = self.sim.time_ns + round(self.config.world_period_s * 1e9)

    def _queued(self, handler: Callable[[msgspec.Struct], None]) -> Callable[[msgspec.Struct], None]:
        """Defer a handler to the physics loop's next period boundary."""
        return lambda msg: self._inbox.put(lambda: handler(msg))

    def _drain(self) -> None:
        while True:
            try:
                apply = self._inbox.get_nowait()
            except queue.Empty:
                return
            apply()

    def _on_tick_ack(self, ack: TickAck) -> None:
        self.lockstep.ack(ack.service, ack.stamp_ns)

    def _on_command(self, cmd: JointTrajectorySegment | GripperCommand) -> None:
        not_followed = self.sim.follow(cmd)
        if not_followed is not None:
            topic = JOINT_COMMAND if isinstance(cmd, JointTrajectorySegment) else GRIPPER_COMMAND
            self._answer(cmd.command_id, *not_followed, topic)

    def _on_lease(self, lease: CommandLease) -> None:
        self.sim.renew(lease.for_ns)

    def _refuse(self, request_id: str, err: RtampError) -> None:
        """Answer an episode request that could not be carried out."""
        self._answer(request_id, "refused", str(err), EPISODE)

    def _answer(self, command_id: str, status: CommandStatus, reason: str, topic: Topic) -> None:
        """Say why a command or episode request was not carried out (the robot holds), and count it in
        health's ``rejected`` under the key it came on."""
        log.warning("%s %s: %s", status, command_id, reason)
        self.bus.stats.reject(topic.key(self.config.robot), status)
        header = self._command_result.header(self.sim.time_ns)
        self._command_result.publish(
            CommandResult(header=header, command_id=command_id, status=status, reason=reason)
        )

    def _on_injection(self, msg: Injection) -> None:
        status, reason = "applied", ""
        try:
            self.sim.inject(msg.fault)
        except RtampError as err:
            log.warning("refused injection %s: %s", msg.request_id, err)
            status, reason = "refused", str(err)
        header = self._injection_result.header(self.sim.time_ns)
        self._injection_result.publish(
            InjectionResult(header=header, request_id=msg.request_id, status=status, reason=reason)
        )
        if isinstance(msg.fault, MoveObject) and status == "applied":
            self._publish_world_if_due(force=True)

    def _on_episode(self, msg: EpisodeRequest) -> None:
        if msg.action == "outcome":
            self._publish_outcome(msg.request_id, final=False)
            return
        ended = self.sim.outcome(self._outcome.header(self.sim.time_ns), final=True)
        try:
            self.sim.reset(msg.scene or None, msg.seed)
        except RtampError as err:
            self._refuse(msg.request_id, err)
            return
        self._outcome.publish(msgspec.structs.replace(ended, request_id=msg.request_id))
        if self.lockstep is not None:
            self.lockstep.restart()
        self._pacer.restart(self.sim.time_ns)
        self._delay.clear()
        self._next_world_ns = self._next_geometry_ns = 0
        self._publish_world_if_due(force=True)

    def _publish_outcome(self, request_id: str, *, final: bool) -> None:
        outcome = self.sim.outcome(self._outcome.header(self.sim.time_ns), final=final)
        self._outcome.publish(msgspec.structs.replace(outcome, request_id=request_id))

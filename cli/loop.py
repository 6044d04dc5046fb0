"""The services connected in one process: the twin's Sim, the executor's Runner, and optionally the
reactivity Engine and the planner, wired the way the bus wires them in lockstep.

What runs an episode without a bus: the executor's tests drive it, and the detector's data collector
(cli/detector/collect/) runs its random executions in it. Each control period (10 ms of sim time)
the Sim is observed; the Runner handles the observed state first (its commands reach the Sim at once,
its expected state the Engine), then the Engine; then whatever was due (planner answers, a caller's own
messages) is delivered, every message produced is routed on until none is left, and the physics runs to
the next period. What the planner computes is computed from the state at the request and arrives
``planner_delay_s`` of sim time later, as if the planner were busy that long while the twin ran on.
Every message is logged with its sim time, the arm commands the Sim follows are recorded at every
physics step, and the largest observed joint speed at every period.
"""

from __future__ import annotations

import heapq
import itertools
from collections import deque
from collections.abc import Callable
from typing import NamedTuple

import msgspec
import numpy as np

from common.messages import (
    PLAN_ENDS,
    PLANNER_POLICIES,
    CommandLease,
    CommandResult,
    CommandStatus,
    ExpectedState,
    GripperCommand,
    Header,
    InjectionKind,
    JointTrajectorySegment,
    MonitorCommand,
    ObservedState,
    Outcome,
    Plan,
    PlanEvent,
    PlanFailure,
    PlanRequest,
    PlanUpdate,
    PlanUpdateResult,
    PolicyResult,
    ReactionRequest,
    StepEvent,
)
from common.messages.reactivity import ReactionEvent
from common.plans import spliced
from services.executor.runner import Runner
from services.planner.errors import NotApplicableError, PlannerError
from services.planner.hybrid import HybridPlanner
from services.planner.policies import Policies
from services.planner.service import failure_of
from services.reactivity.engine import Engine
from services.twin.sim import Sim

__all__ = ["PERIOD_NS", "ROBOT", "Logged", "Loop"]

ROBOT = "sim"
PERIOD_NS = 10_000_000
ENGINE_INPUTS = (ExpectedState, StepEvent, MonitorCommand, PlanUpdateResult, PolicyResult)


class Logged(NamedTuple):
    t_ns: int
    msg: msgspec.Struct


class Loop:
    """Sim + Runner (+ Engine + planner): see the module docstring.

    ``reactivity_alive`` False cuts the Engine off (it neither hears nor says anything), as when its
    process is gone; tell the Runner with :meth:`peer`.
    """

    def __init__(
        self,
        sim: Sim,
        runner: Runner,
        *,
        engine: Engine | None = None,
        planner: HybridPlanner | None = None,
        planner_delay_s: float = 0.0,
    ) -> None:
        self.sim, self.runner, self.engine, self.planner = sim, runner, engine, planner
        self.policies = Policies(planner) if planner is not None else None
        self.planner_delay_ns = round(planner_delay_s * 1e9)
        self.reactivity_alive = True
        self.log: list[Logged] = []
        self.plan_events: list[PlanEvent] = []
        self.ctrl_times: list[int] = []
        self.ctrl: list[np.ndarray] = []
        self.joint_speeds: list[tuple[int, float]] = []
        self.planner_plan: Plan | None = None
        self._updates: dict[str, PlanUpdate] = {}
        self._steps = round(PERIOD_NS / sim.dt_ns)
        self._actuators = np.array(
            [sim.model.actuator(a).id for arm in sim.robot.arms.values() for a in arm.actuators]
        )
        self._due: list[tuple[int, int, str, msgspec.Struct]] = []
        self._order = itertools.count()
        self._fifo: deque[tuple[str, msgspec.Struct]] = deque()
        self.observed: ObservedState | None = None
        self.send(sim.world(self.header()))

    # -- driving it -------------------------------------------------------------------------------

    @property
    def now_ns(self) -> int:
        return self.sim.time_ns

    def header(self) -> Header:
        return Header(robot=ROBOT, seq=0, stamp_ns=self.sim.time_ns)

    def send(self, msg: msgspec.Struct, to: str = "runner", *, after_s: float = 0.0) -> None:
        """Deliver ``msg`` to ``to`` ("runner" or "engine") in the period ``after_s`` from now."""
        due = self.sim.time_ns + round(after_s * 1e9)
        heapq.heappush(self._due, (due, next(self._order), to, msg))

    def start(self, plan: Plan) -> None:
        """Give the Runner ``plan`` (the planner holds it too, for the reactions)."""
        self.planner_plan = plan
        self.send(plan)

    def peer(self, service: str, alive: bool) -> None:
        """A liveliness change reaches the Runner now."""
        if service == "reactivity":
            self.reactivity_alive = alive
        for out in self.runner.on_peer(service, alive):
            self._record(out)
            self._fifo.append(("runner-out", out))
        self._route_all([])

    def inject(self, fault: InjectionKind) -> None:
        self.sim.inject(fault)

    def tick(self) -> None:
        """One control period: observe, handle everything it causes, step the physics."""
        obs = self.observed = self.sim.observe(self.header())
        self.joint_speeds.append((obs.header.stamp_ns, float(np.abs(obs.joints.velocities).max())))
        self._route_all([("runner", obs)])
        if self.engine is not None and self.reactivity_alive:
            self._route_all([("engine", obs)])
        while self._due and self._due[0][0] <= self.sim.time_ns:
            _, _, to, msg = heapq.heappop(self._due)
            self._route_all([(to, msg)])
        for _ in range(self._steps):
            self.ctrl_times.append(self.sim.time_ns)
            self.sim.step(1)
            self.ctrl.append(self.sim.data.ctrl[self._actuators].copy())
        expired = self.sim.take_expired()
        if expired is not None:
            self._route_all([("runner", self._not_followed(expired[0], "held", expired[1]))])

    def run_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        """Tick until ``done()`` (checked after each period) or ``timeout_s`` of sim time passed."""
        end = self.sim.time_ns + round(timeout_s * 1e9)
        while self.sim.time_ns < end:
            self.tick()
            if done():
                return True
        return False

    def run_plan(self, plan: Plan, timeout_s: float = 60.0, settle_s: float = 0.5) -> PlanEvent | None:
        """Start ``plan``, run until it finishes (or ends otherwise), let the world settle; its last event."""
        self.start(plan)
        self.run_until(lambda: self.ended(plan.plan_id) is not None, timeout_s)
        self.run_for(settle_s)
        return self.ended(plan.plan_id)

    def run_for(self, seconds: float) -> None:
        for _ in range(round(seconds * 1e9 / PERIOD_NS)):
            self.tick()

    def outcome(self) -> Outcome:
        return self.sim.outcome(self.header(), final=True)

    # -- what happened ----------------------------------------------------------------------------

    def of(self, kind: type, since_ns: int = 0) -> list:
        return [m.msg for m in self.log if isinstance(m.msg, kind) and m.t_ns >= since_ns]

    def logged(self, kind: type, since_ns: int = 0) -> list[Logged]:
        return [m for m in self.log if isinstance(m.msg, kind) and m.t_ns >= since_ns]

    def ended(self, plan_id: str) -> PlanEvent | None:
        """The event that ended ``plan_id`` (any of its revisions), if one did."""
        for event in reversed(self.plan_events):
            if event.plan_id == plan_id and event.event in PLAN_ENDS:
                return event
        return None

    def step_events(self, event: str | None = None) -> list[StepEvent]:
        return [e for e in self.of(StepEvent) if event in (None, e.event)]

    def logged_steps(self, event: str) -> list[Logged]:
        return [m for m in self.logged(StepEvent) if m.msg.event == event]

    def commanded(self, every_ns: int = PERIOD_NS) -> tuple[np.ndarray, np.ndarray]:
        """Times (k,) and the arm commands the Sim followed (k, joints), sampled every ``every_ns``."""
        times, ctrl = np.array(self.ctrl_times), np.array(self.ctrl)
        keep = (times - times[0]) % every_ns == 0
        return times[keep], ctrl[keep]

    def last_change_ns(self, start_ns: int, end_ns: int) -> int:
        """The last physics step in ``[start_ns, end_ns)`` whose arm command differs from the step before
        (``start_ns`` when none does)."""
        times, ctrl = np.array(self.ctrl_times), np.array(self.ctrl)
        changed = np.abs(np.diff(ctrl, axis=0)).max(axis=1) > 0
        inside = (times[1:] >= start_ns) & (times[1:] < end_ns)
        when = times[1:][changed & inside]
        return int(when.max()) if when.size else start_ns

    def max_joint_speed(self, start_ns: int, end_ns: int) -> float:
        """The largest observed joint speed (rad/s) in the periods of ``[start_ns, end_ns)``."""
        return max(speed for t, speed in self.joint_speeds if start_ns <= t < end_ns)

    # -- routing ----------------------------------------------------------------------------------

    def _route_all(self, messages) -> None:
        self._fifo.extend(messages)
        while self._fifo:
            to, msg = self._fifo.popleft()
            self._handle(to, msg)

    def _handle(self, to: str, msg: msgspec.Struct) -> None:
        if to == "runner-out":
            self._from_runner(msg)
        elif to == "runner":
            for out in self.runner.handle(msg):
                self._record(out)
                self._from_runner(out)
        elif to == "engine" and self.engine is not None and self.reactivity_alive:
            for out in self.engine.handle(msg):
                self._record(out)
                self._from_engine(out)

    def _record(self, msg: msgspec.Struct) -> None:
        self.log.append(Logged(self.sim.time_ns, msg))
        if isinstance(msg, PlanEvent):
            self.plan_events.append(msg)

    def _from_runner(self, msg: msgspec.Struct) -> None:
        if isinstance(msg, (JointTrajectorySegment, GripperCommand)):
            self._command(msg)
        elif isinstance(msg, CommandLease):
            self.sim.renew(msg.for_ns)
        elif isinstance(msg, ENGINE_INPUTS):
            self._fifo.append(("engine", msg))
            if isinstance(msg, PlanUpdateResult) and msg.status == "applied":
                self._applied(msg)
        elif isinstance(msg, PlanRequest):
            self._plan_for(msg)

    def _command(self, command: JointTrajectorySegment | GripperCommand) -> None:
        """As the twin service does: a command not followed is answered (the robot holds)."""
        not_followed = self.sim.follow(command)
        if not_followed is not None:
            self._fifo.append(("runner", self._not_followed(command.command_id, *not_followed)))

    def _not_followed(self, command_id: str, status: CommandStatus, reason: str) -> CommandResult:
        """The twin's answer to a command it did not follow, recorded as the service would publish it."""
        result = CommandResult(self.header(), command_id, status, reason)
        self._record(result)
        return result

    def _from_engine(self, msg: msgspec.Struct) -> None:
        if isinstance(msg, (ReactionRequest, ReactionEvent)):
            self._fifo.append(("runner", msg))
        if isinstance(msg, ReactionRequest) and msg.policy in PLANNER_POLICIES and self.policies is not None:
            self._react(msg)

    # -- the planner ------------------------------------------------------------------------------

    def _react(self, request: ReactionRequest) -> None:
        """The planner service's answer to a reaction, computed now and delivered after the delay."""
        after = self.planner_delay_ns / 1e9
        try:
            plan = self.planner_plan
            if plan is None or (plan.plan_id, plan.revision) != (request.plan_id, request.revision):
                raise NotApplicableError(f"the planner does not hold {request.plan_id} r{request.revision}")
            update = self.policies.answer(request, plan, self.observed, self.sim.world(self.header()))
        except PlannerError as error:
            result = PolicyResult(
                self.header(), request.request_id, request.policy, "not_applicable", str(error)
            )
            self.send(result, "engine", after_s=after)
            self.send(result, after_s=after)
            return
        self._updates[update.request_id] = update
        self.send(update, after_s=after)
        self.send(
            PolicyResult(self.header(), request.request_id, request.policy, "applied"),
            "engine",
            after_s=after,
        )

    def _applied(self, result: PlanUpdateResult) -> None:
        """The planner keeps the plan as the update left it, once the executor applied it."""
        update = self._updates.get(result.request_id)
        if update is not None and self.planner_plan is not None:
            self.planner_plan = spliced(self.planner_plan, update)

    def _plan_for(self, request: PlanRequest) -> None:
        if self.planner is None:
            return
        world = self.sim.world(self.header())
        try:
            plan = self.planner.plan(
                self.observed,
                world,
                list(request.goal),
                header=self.header(),
                plan_id=f"replan-{request.request_id}",
                request_id=request.request_id,
            )
        except PlannerError as error:
            failure = PlanFailure(self.header(), request.request_id, failure_of(error).layer, str(error))
            self.send(failure, after_s=self.planner_delay_ns / 1e9)
            return
        self.planner_plan = plan
        self.send(plan, after_s=self.planner_delay_ns / 1e9)

"""The plan executor's domain: messages in, messages out, no bus.

:class:`Runner` is fed every input of the executor service in arrival order
through :meth:`Runner.handle` (and liveliness changes through
:meth:`Runner.on_peer`) and returns what to publish, in order. Time is sim
time: the stamp of the latest observed state is "now", and one observed state
is one control period, in which the running step advances, ends, and the
next one starts; the expected state for the period goes out last.

The arms are either *playing* the running step or *held*: a hold is a
constant segment at the position commanded at that instant, and it lasts while
any hold reason stands (a pending ``geom.replan``/``symb.replan``, a latched
``exec.halt``, an operator pause, a lost reactivity service or twin, a
``between_steps`` replan, the wait for a detector verdict, the e-stop seen pressed). When the last reason
goes, the step carries on from where its clock stopped, joined from the held
position (:mod:`services.executor.joins`). See the contract in ``README.md``.

With ``verdicts: wait`` the arms hold after each action's last step until the
detector's final verdict on the action (:mod:`services.executor.verdicts`);
meanwhile the expected state still reports the action, with no step running
(:func:`~services.executor.expected.after_action`), so an ``action_success``
RT sees the verdict of the action just finished, and a reaction's plan update
replaces that action.

Every segment sent carries a lease (``lease_s`` of sim time), and once
anything was sent every control period extends it (a :class:`CommandLease`):
a dead or silent executor stops the arm when the lease runs out. The twin then
answers ``held``, and an executor that was only late holds where the twin
stopped and carries on.

The e-stop is the twin's (the robot controller's): while it is seen pressed the
arms are held here too, without a command (the twin follows none: it holds where
the e-stop stopped it, and that is where the arms are believed commanded). A
halt whose reaction resolved while the e-stop was still seen pressed stays until
the e-stop is seen released. After a release the first command sent names it
(``rearm``), which is what lets the twin move the robot again.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import msgspec

from common.messages import (
    Action,
    CommandLease,
    CommandResult,
    DetectorVerdict,
    ExpectedState,
    GripperCommand,
    Header,
    JointTrajectory,
    JointTrajectorySegment,
    MonitorCommand,
    ObservedState,
    OperatorAnswer,
    OperatorRequest,
    Plan,
    PlanEvent,
    PlanFailure,
    PlanRequest,
    PlanUpdate,
    PlanUpdateResult,
    PolicyResult,
    ReactionRequest,
    Step,
    StepEvent,
    WorldDescription,
)
from common.messages.reactivity import ReactionEvent
from common.robot import Kinematics
from services.executor import expected, verdicts
from services.executor.command import ArmCommands
from services.executor.config import Mode, RunnerConfig, RunnerStatus, State
from services.executor.errors import PlanRejected, UpdateRefused
from services.executor.holds import Holds
from services.executor.joins import Playback
from services.executor.preconditions import Tolerances, mismatch
from services.executor.splice import Spliced, splice
from services.executor.validation import RobotLimits, check_plan, check_unique_ids, check_update_actions

__all__ = ["ESTOP", "NO_REACTIVITY", "NO_TWIN", "Mode", "Runner", "RunnerConfig", "RunnerStatus", "State"]

Out = list[msgspec.Struct]
log = logging.getLogger(__name__)

NO_REACTIVITY = "reactivity is not alive: no motion without its monitors"
NO_TWIN = "the twin is not alive: nothing is commanded until it is back"
ESTOP = "the e-stop is pressed: nothing moves until it is released"
_HOLDING_POLICIES = frozenset({"geom.replan", "symb.replan"})


@dataclass
class _Running:
    """The step at the cursor: where its clock stands, and how it maps onto sim time while it plays."""

    action_index: int
    step_index: int
    action: Action
    step: Step
    tau_ns: int = 0
    playback: Playback | None = None
    end_ns: int = 0
    gripper_sent: bool = False


@dataclass
class _Awaiting:
    """``verdicts: wait``: the action whose last step ``done`` finished at ``since_ns``, held for its
    verdict; ``failed`` is a failed verdict being reacted on (``on_failed_verdict: react``), since
    ``since_ns``."""

    done: _Running
    since_ns: int
    failed: DetectorVerdict | None = None


class Runner:
    """Runs one plan at a time in sim time; see the module docstring."""

    def __init__(self, config: RunnerConfig, kinematics: Kinematics) -> None:
        self.config = config
        robot = kinematics.description
        arms = {side: arm.joints for side, arm in robot.arms.items()}
        limits = {
            joint: bounds
            for side, joints in arms.items()
            for joint, bounds in zip(joints, kinematics.joint_limits(side), strict=True)
        }
        self._robot = RobotLimits(arms, limits)
        self._period_ns = round(config.control_period_s * 1e9)
        self._lease_ns = round(config.lease_s * 1e9)
        self._arms = ArmCommands(kinematics, self._period_ns, config.max_step_rad)
        self._tolerances = Tolerances(config.position_tolerance_m, config.orientation_tolerance_rad)
        self._now = 0
        self._observed: ObservedState | None = None
        self._objects: set[str] | None = None
        self._scene = ""
        self._reported: set[str] = set()
        self._alive = {"reactivity": True, "twin": True, "planner": True}
        self._resync = False
        self._plan: Plan | None = None
        self._next: Plan | None = None
        self._step: _Running | None = None
        self._awaiting: _Awaiting | None = None
        self._no_model = False
        self._blocked: int | None = None
        self._ended: tuple[State, str] | None = None
        self._holds = Holds()
        self._resolved: set[str] = set()
        """Halts whose reaction resolved while the e-stop was seen pressed: released once it is not."""
        self._rearm = 0
        """The e-stop release the next command names (0: the twin is armed)."""
        self._holders: dict[str, str] = {}
        self._pending: ReactionRequest | None = None
        self._pending_since = 0
        self._replan: PlanRequest | None = None
        self._replan_since = 0
        self._stale: dict[str, str] = {}
        self._operator: OperatorRequest | None = None
        self._tried: list[str] = []
        self._sent: set[str] = set()
        self._count = 0
        self._template: ExpectedState = expected.idle(config.mode)
        self._not_applicable = ""
        self._out: Out = []
        self._handlers: dict[type, Callable[[Any], None]] = {
            ObservedState: self._on_observed,
            Plan: self._on_plan,
            PlanUpdate: self._on_update,
            ReactionRequest: self._on_reaction,
            ReactionEvent: self._on_reaction_event,
            PolicyResult: self._on_policy_result,
            OperatorAnswer: self._on_operator_answer,
            WorldDescription: self._on_world,
            CommandResult: self._on_command_result,
            PlanFailure: self._on_plan_failure,
            DetectorVerdict: self._on_verdict,
        }

    # -- the interface ----------------------------------------------------------------------------

    def handle(self, msg: msgspec.Struct) -> Out:
        """Feed one input; returns the messages to publish, in order (anything unknown: none)."""
        handler = self._handlers.get(type(msg))
        if handler is None:
            return []
        self._out = []
        handler(msg)
        return self._flush()

    def on_peer(self, service: str, alive: bool) -> Out:
        """The liveliness of ``reactivity``, ``twin`` or ``planner`` changed (the fail-safe)."""
        self._out = []
        was_alive = self._alive.get(service, alive)
        if service in self._alive:
            self._alive[service] = alive
        if service == "reactivity" and self.config.mode == "reactive":
            if alive:
                self._release("reactivity")
            else:
                self._hold("reactivity", NO_REACTIVITY)
        elif service == "twin":
            if not alive:
                self._hold("twin", NO_TWIN)
            elif not was_alive:
                self._resync = True  # back after it was lost (its first token is no news): resync
        return self._flush()

    @property
    def plan(self) -> Plan | None:
        """The plan as it runs now (its latest revision), or None."""
        return self._plan

    @property
    def status(self) -> RunnerStatus:
        plan, step = self._plan, self._cursor()
        ids = (plan.plan_id, plan.revision) if plan else ("", 0)
        where = (step.action.id, step.step.id) if step else ("", "")
        state, why = self._state()
        return RunnerStatus(state, why, *ids, *where, self._operator)

    def _cursor(self) -> _Running | None:
        """The step execution is at: the running one, else the last step of the action held for its
        verdict (where a reaction, an update or an operator's answer is taken)."""
        if self._step is not None:
            return self._step
        return self._awaiting.done if self._awaiting is not None else None

    def _state(self) -> tuple[State, str]:
        if self._ended is not None:
            return self._ended
        held = self._holds.state()
        if held is None:
            return ("running", "") if self._plan is not None else ("idle", "")
        state, why = held
        if state == "holding" and self._pending is not None and not self._alive["planner"]:
            why += "; the planner is not alive"
        return state, why

    # -- output -------------------------------------------------------------------------------------

    def _header(self) -> Header:
        return Header(robot=self.config.robot, seq=0, stamp_ns=self._now)

    def _flush(self) -> Out:
        out, self._out = self._out, []
        if not self._alive["twin"]:
            out = [m for m in out if not isinstance(m, (JointTrajectorySegment, GripperCommand))]
        return out

    def _new_id(self, kind: str) -> str:
        self._count += 1
        return f"{kind}{self._count}-{self._now}"

    def _send_trajectory(self, trajectory: JointTrajectory) -> None:
        command_id = self._new_id("jc")
        self._sent.add(command_id)
        lease_ns = self._lease_ns
        self._out.append(
            JointTrajectorySegment(
                self._header(), command_id, self._now, trajectory, rearm=self._rearm, lease_ns=lease_ns
            )
        )

    def _step_event(self, event: str, reason: str = "", running: _Running | None = None) -> None:
        running = running or self._step
        self._out.append(
            StepEvent(
                self._header(),
                self._plan.plan_id,
                self._plan.revision,
                running.action.id,
                running.step.id,
                event,
                reason,
            )
        )

    def _plan_event(self, plan: Plan, event: str, reason: str = "") -> None:
        self._out.append(
            PlanEvent(self._header(), plan.plan_id, plan.revision, event, reason, plan.request_id)
        )

    def _monitors(self, command: str, running: _Running, rts: Iterable[str] | None = None) -> None:
        """Start or stop the explicit monitors of ``running`` (those in ``rts``, else all it names)."""
        step, action = running.step, running.action
        bindings = {**action.args, **({"hand": step.arm} if step.arm else {})}
        for rt in step.monitors if rts is None else rts:
            self._out.append(
                MonitorCommand(
                    self._header(), command, rt, self._plan.plan_id, action.id, step.id, dict(bindings)
                )
            )

    # -- holding ------------------------------------------------------------------------------------

    def _hold(self, key: str, why: str) -> None:
        """Add a hold reason; the first one stops the arms where they are commanded now."""
        if self._holds.add(key, why):
            self._stop()

    def _release(self, key: str) -> None:
        """Drop a hold reason; when none is left the running step carries on."""
        if self._holds.drop(key):
            self._go()

    def _stop(self) -> None:
        self._pause()
        if self._arms.synced:
            self._send_trajectory(self._arms.hold(self._now))

    def _pause(self) -> None:
        """Stop the running step's clock where it is now."""
        running = self._step
        if running is not None and running.playback is not None:
            running.tau_ns = running.playback.tau(self._now)
            running.playback = None

    def _go(self) -> None:
        """Play the running step from its clock, unless something holds the arms."""
        running = self._step
        if running is None or running.playback is not None or self._holds or not self._arms.synced:
            return
        step = running.step
        if step.trajectory is not None:
            played = self._arms.play(step.trajectory, running.tau_ns, self._now)
            self._send_trajectory(played.trajectory)
            running.playback = played.playback
        else:
            running.playback = Playback(self._now, running.tau_ns)
        if step.gripper is not None and not running.gripper_sent:
            command_id = self._new_id("gc")
            self._sent.add(command_id)
            self._out.append(
                GripperCommand(self._header(), command_id, self._now, step.gripper, rearm=self._rearm)
            )
            running.gripper_sent = True
        running.end_ns = running.playback.end_ns(_duration(step))

    # -- the control period -------------------------------------------------------------------------

    def _on_observed(self, obs: ObservedState) -> None:
        if self._observed is not None and obs.header.stamp_ns < self._now:
            self._new_episode(obs.header.stamp_ns)
        self._now, self._observed = obs.header.stamp_ns, obs
        self._reported.update(f.predicate for f in obs.facts)
        if not self._arms.synced or self._resync:
            self._resync_arms(obs)
        self._follow_estop(obs)
        if self._next is not None:
            self._start_plan(self._next)
        self._check_timeouts()
        self._check_verdict_timeout()
        self._advance()
        if self._sent:
            self._out.append(CommandLease(self._header(), self._lease_ns))
        self._out.append(self._expected())

    def _follow_estop(self, obs: ObservedState) -> None:
        """Hold while the e-stop is seen pressed (the twin holds on its own: no command); once it is seen
        released, the halts resolved meanwhile and the e-stop's own hold go."""
        self._rearm = 0 if obs.armed else obs.estop_releases
        if obs.estop:
            if self._holds.add("estop", ESTOP):
                self._pause()
                self._arms.sync(obs)
            return
        for request_id in sorted(self._resolved):
            self._clear_halt(request_id)
        self._resolved.clear()
        self._release("estop")

    def _new_episode(self, stamp_ns: int) -> None:
        """The twin's clock went back: a new episode began (its joints, objects, time). What ran belonged
        to the old one: its plan is aborted, and the arms are commanded from where they now are."""
        why = f"the twin's episode restarted (sim time went back to {stamp_ns * 1e-9:.2f} s)"
        if self._plan is not None and self._ended is None:
            if self._step is not None:
                self._step_event("preempted", why)
                self._monitors("stop", self._step)
            self._plan_event(self._plan, "aborted", why)
            self._end("aborted", why)
        self._next = None
        self._resync = True

    def _resync_arms(self, obs: ObservedState) -> None:
        """Believe the observed joints are commanded (at the start, or the twin held on its own): after
        anything was commanded, hold there first; a twin that is back lets the step carry on."""
        commanded_before = self._arms.synced
        self._arms.sync(obs)
        self._resync = False
        if commanded_before and not obs.estop:
            self._send_trajectory(self._arms.hold(self._now))
            running = self._step
            if running is not None and running.playback is not None:
                running.tau_ns, running.playback = running.playback.tau(self._now), None
        if self._alive["twin"]:
            self._holds.drop("twin")
        self._go()

    def _expected(self) -> ExpectedState:
        ee = self._arms.end_effectors(self._now)
        return expected.stamped(self._template, self._header(), ee, bool(self._holds))

    def _advance(self) -> None:
        """Finish every step whose time is up and start the next, in this period."""
        for _ in range(1 + sum(len(a.steps) for a in self._plan.actions) if self._plan else 0):
            running = self._step
            if running is None or running.playback is None or self._now < running.end_ns:
                return
            self._finish_step("")
            self._next_step(running)

    def _check_timeouts(self) -> None:
        timeout = round(self.config.pending_timeout_s * 1e9)
        if self._operator is not None:
            return
        if self._pending is not None and self._now - self._pending_since >= timeout:
            pending, self._pending = self._pending, None
            self._stale[pending.request_id] = "it came after the pending timeout; the operator was asked"
            what = (
                f"no plan update for {pending.policy} ({pending.request_id}) "
                f"within {self.config.pending_timeout_s:g} s"
            )
            if self._not_applicable:
                what += f"; last, {self._not_applicable}"
            self._ask_operator(what)
            self._release("pending")
        elif self._replan is not None and self._now - self._replan_since >= timeout:
            replan, self._replan = self._replan, None
            what = f"no new plan for {replan.request_id} within {self.config.pending_timeout_s:g} s"
            self._ask_operator(what)
            self._release("replan")

    # -- plans --------------------------------------------------------------------------------------

    def _on_world(self, world: WorldDescription) -> None:
        self._objects = {o.name for o in world.objects}
        self._scene = world.scene

    def _on_plan(self, plan: Plan) -> None:
        try:
            check_plan(plan, self._robot, self._objects)
        except PlanRejected as error:
            self._plan_event(plan, "refused", str(error))
            return
        self._plan_event(plan, "accepted")
        if self._next is not None:
            self._plan_event(self._next, "preempted", f"plan {plan.plan_id!r} came before it started")
        if self._plan is not None and self._ended is None:
            self._preempt(f"preempted by plan {plan.plan_id!r}")
            self._plan_event(self._plan, "preempted", f"plan {plan.plan_id!r} takes over")
            self._ended = ("idle", f"preempted by plan {plan.plan_id!r}")
        self._next = plan

    def _preempt(self, reason: str) -> None:
        self._awaiting = None
        running = self._step
        if running is not None:
            self._step_event("preempted", reason)
            self._monitors("stop", running)
            self._step = None

    def _start_plan(self, plan: Plan) -> None:
        self._next = None
        self._plan, self._ended, self._step, self._blocked = plan, None, None, None
        self._awaiting = None
        self._pending = self._replan = self._operator = None
        self._holds.forget_plan()
        self._holders, self._tried, self._sent, self._stale = {}, [], set(), {}
        self._begin_action(0)

    def _begin_action(self, index: int, *, checked: bool = False) -> None:
        plan = self._plan
        self._blocked = None
        if index >= len(plan.actions):
            self._finish_plan()
            return
        action = plan.actions[index]
        if self.config.mode == "between_steps" and not checked and self._observed is not None:
            why = mismatch(action, self._observed, self._reported, self._holders, self._tolerances)
            if why:
                self._ask_replan(index, why)
                return
        self._begin_step(index, 0)

    def _begin_step(self, action_index: int, step_index: int) -> None:
        action = self._plan.actions[action_index]
        step = action.steps[step_index]
        self._step = _Running(action_index, step_index, action, step)
        self._tried, self._not_applicable = [], ""
        self._holders.update(step.binds)
        self._template = expected.for_step(self._plan, action, step, self._holders, self.config.mode)
        self._step_event("started")
        self._monitors("start", self._step)
        self._go()

    def _finish_step(self, reason: str) -> None:
        running = self._step
        self._step_event("finished", reason)
        self._monitors("stop", running)
        for obj in running.step.releases:
            self._holders.pop(obj, None)
        self._step = None

    def _next_step(self, done: _Running) -> None:
        if done.step_index + 1 < len(done.action.steps):
            self._begin_step(done.action_index, done.step_index + 1)
        elif self.config.verdicts == "wait":
            self._awaiting = _Awaiting(done, self._now)
            self._template = expected.after_action(self._template)
            self._hold("verdict", verdicts.waiting(done.action))
        else:
            self._begin_action(done.action_index + 1)

    def _finish_plan(self) -> None:
        self._plan_event(self._plan, "finished")
        self._end("finished", f"plan {self._plan.plan_id!r} revision {self._plan.revision} finished")

    def _end(self, state: State, why: str) -> None:
        self._step, self._blocked, self._ended = None, None, (state, why)
        self._awaiting = None
        self._pending = self._replan = self._operator = None
        self._holds.forget_plan()
        self._template = expected.for_plan(self._plan, self.config.mode)

    def _ask_replan(self, index: int, why: str) -> None:
        """``between_steps``: action ``index`` does not match what is observed; ask for a new plan."""
        action = self._plan.actions[index]
        blocked = _Running(index, 0, action, action.steps[0])
        self._step_event("failed", why, blocked)
        self._blocked = index
        self._template = expected.for_plan(self._plan, self.config.mode)
        self._request_plan(f"{why}; asking for a new plan")

    def _request_plan(self, why: str) -> None:
        request = PlanRequest(self._header(), self._new_id("replan"), list(self._plan.goal), self._scene)
        self._replan, self._replan_since = request, self._now
        self._hold("replan", f"{why} ({request.request_id})")
        self._out.append(request)

    def _on_plan_failure(self, failure: PlanFailure) -> None:
        if self._replan is not None and failure.request_id == self._replan.request_id:
            self._replan = None
            self._ask_operator(f"the planner found no new plan ({failure.layer}): {failure.reason}")
            self._release("replan")

    # -- reactions ----------------------------------------------------------------------------------

    def _on_reaction(self, request: ReactionRequest) -> None:
        if self.config.mode != "reactive":
            return
        if request.policy == "exec.halt":
            self._hold(f"halt:{request.request_id}", f"halted by exec.halt ({request.request_id})")
            return
        plan, running = self._plan, self._cursor()
        if plan is None or self._ended is not None:
            return
        if (request.plan_id, request.revision) != (plan.plan_id, plan.revision):
            return
        if running is not None and request.step_id == self._template.step_id:
            self._tried.append(request.policy)
        if request.supersedes:
            self._stale[request.supersedes] = f"its request was superseded by {request.request_id}"
        policy = request.policy
        if policy == "step.complete":
            self._end_early(request)
        elif policy in _HOLDING_POLICIES:
            self._pending, self._pending_since = request, self._now
            self._hold("pending", f"waiting for a plan update for {policy} ({request.request_id})")
        elif policy == "teleop.error":
            self._ask_operator(request.reason or f"teleop.error requested by {request.request_id}")
            self._pending = None
            self._release("pending")

    def _end_early(self, request: ReactionRequest) -> None:
        running = self._step
        if running is None or request.step_id != running.step.id or not running.step.may_end_early:
            return
        if running.playback is not None and self._arms.synced:
            self._send_trajectory(self._arms.hold(self._now))
        self._finish_step("ended early: step.complete")
        self._next_step(running)

    def _on_reaction_event(self, event: ReactionEvent) -> None:
        if self.config.mode != "reactive" or event.kind != "resolved":
            return
        if f"halt:{event.request_id}" not in self._holds:
            return
        if self._observed is not None and self._observed.estop:
            self._resolved.add(event.request_id)
            return
        self._clear_halt(event.request_id)

    def _clear_halt(self, request_id: str) -> None:
        if self.config.after_halt == "replan" and self._plan is not None and self._ended is None:
            self._request_plan(f"the halt {request_id} cleared; asking for a new plan")
        self._release(f"halt:{request_id}")

    def _on_policy_result(self, result: PolicyResult) -> None:
        """The planner could not apply a policy (the reactivity service escalates): kept for an operator."""
        if result.status == "not_applicable":
            self._not_applicable = f"{result.policy} was not applicable: {result.reason}"

    def _ask_operator(self, what: str) -> None:
        plan, running = self._plan, self._cursor()
        request = OperatorRequest(
            self._header(),
            self._new_id("op"),
            what,
            list(self._tried),
            plan.plan_id if plan else "",
            running.action.id if running else "",
            running.step.id if running else "",
        )
        self._operator = request
        self._hold("operator", f"paused: {what}; waiting for the operator ({request.request_id})")
        self._out.append(request)

    def _on_operator_answer(self, answer: OperatorAnswer) -> None:
        if self._operator is None or answer.request_id != self._operator.request_id:
            return
        self._operator = None
        if answer.decision == "abort":
            self._preempt(f"aborted by the operator ({answer.operator or 'no name'})")
            self._plan_event(self._plan, "aborted", f"the operator aborted at {answer.request_id}")
            self._end("aborted", f"aborted by the operator ({answer.request_id})")
            return
        if self._awaiting is not None:  # the operator judged the held action: the next one starts
            self._proceed()
        elif answer.decision == "skip":
            self._skip_action()
        elif self._blocked is not None:
            self._begin_action(self._blocked, checked=True)
        self._release("operator")

    def _skip_action(self) -> None:
        running = self._step
        if running is not None:
            index = running.action_index
            self._preempt("skipped by the operator")
        elif self._blocked is not None:
            index = self._blocked
        else:
            return
        self._replan = None
        self._holds.drop("replan")
        self._begin_action(index + 1)

    # -- plan updates -------------------------------------------------------------------------------

    def _on_update(self, update: PlanUpdate) -> None:
        try:
            self._apply(update)
        except (UpdateRefused, PlanRejected) as error:
            self._out.append(
                PlanUpdateResult(
                    self._header(), update.request_id, update.plan_id, update.revision, "refused", str(error)
                )
            )
            return
        self._out.append(
            PlanUpdateResult(self._header(), update.request_id, update.plan_id, update.revision, "applied")
        )

    def _apply(self, update: PlanUpdate) -> None:
        if self.config.mode != "reactive":
            raise UpdateRefused(
                f"in {self.config.mode} mode plans run as they were made: updates answer reactions, "
                "which only reactive mode takes"
            )
        running = self._cursor()
        if self._plan is None or self._ended is not None or running is None:
            raise UpdateRefused("no step of a plan is running")
        if update.request_id in self._stale:
            raise UpdateRefused(self._stale[update.request_id])
        check_update_actions(update, self._robot, self._objects)
        if self._awaiting is not None:
            result = self._splice_held(update)
        else:
            result = splice(self._plan, update, running.action_index, running.step.id)
        check_unique_ids(result.plan.actions, f"plan {update.plan_id!r} revision {update.revision}")
        self._plan = result.plan
        if self._pending is not None:
            self._stale[self._pending.request_id] = f"revision {update.revision} was applied before it"
        self._pending = None
        if self._awaiting is not None:  # the held action is done: what the update brings starts afresh
            self._awaiting = None
            self._begin_step(result.action_index, result.step_index)
            self._release("verdict")
        elif result.continues:
            self._continue_as(result.action_index, result.step_index)
        else:
            self._step_event("preempted", f"replaced by revision {update.revision} ({update.policy})")
            self._monitors("stop", running)
            self._step = None
            self._begin_step(result.action_index, result.step_index)
        self._release("pending")

    def _splice_held(self, update: PlanUpdate) -> Spliced:
        """An update while the arms hold after an action for its verdict: it replaces that action (the
        request named the action, no step: its policy re-did it from its start or planned anew)."""
        done = self._awaiting.done
        if update.from_action != done.action.id:
            raise UpdateRefused(
                f"the executor holds after action {done.action.id!r} for its verdict; the update is "
                f"from action {update.from_action!r}"
            )
        return splice(self._plan, update, done.action_index, update.from_step)

    def _continue_as(self, action_index: int, step_index: int) -> None:
        """The running step goes on as its version in the updated plan (from its start if it changed)."""
        old = self._step
        action = self._plan.actions[action_index]
        new = action.steps[step_index]
        running = _Running(action_index, step_index, action, new, gripper_sent=old.gripper_sent)
        if new == old.step:
            running.tau_ns, running.playback, running.end_ns = old.tau_ns, old.playback, old.end_ns
        else:
            self._monitors("stop", old, [rt for rt in old.step.monitors if rt not in new.monitors])
            self._monitors("start", running, [rt for rt in new.monitors if rt not in old.step.monitors])
            running.gripper_sent = old.gripper_sent and new.gripper == old.step.gripper
        self._step = running
        self._template = expected.for_step(self._plan, action, new, self._holders, self.config.mode)
        self._go()

    # -- detector verdicts (verdicts: wait) ---------------------------------------------------------

    def _on_verdict(self, verdict: DetectorVerdict) -> None:
        if self.config.verdicts != "wait":
            return
        if verdict.available == self._no_model:  # the detector lost (or got) its model: said once
            self._no_model = not verdict.available
            if self._no_model:
                log.warning(verdicts.NO_MODEL)
        awaiting, plan = self._awaiting, self._plan
        if awaiting is None or awaiting.failed is not None or self._operator is not None:
            return
        action = awaiting.done.action
        if not verdicts.answers(verdict, plan.plan_id, action.id):
            return
        threshold = self.config.verdict_threshold
        if not verdict.available or not verdicts.failed(verdict, threshold):
            self._proceed()
            return
        why = verdicts.failure(verdict, action, threshold)
        if self.config.on_failed_verdict == "stop":
            self._plan_event(plan, "failed", why)
            self._end("failed", why)
            return
        awaiting.failed, awaiting.since_ns = verdict, self._now
        self._holds.add("verdict", f"{why}; holding for the reaction")

    def _proceed(self) -> None:
        """The held action is judged done: the next one starts (the plan ends after the last)."""
        awaiting, self._awaiting = self._awaiting, None
        self._begin_action(awaiting.done.action_index + 1)
        self._release("verdict")

    def _check_verdict_timeout(self) -> None:
        """No verdict (or, after a failed one, no reaction) in time: an operator judges the action."""
        awaiting = self._awaiting
        if awaiting is None or self._operator is not None or self._pending is not None:
            return
        timeout_s = self.config.verdict_timeout_s
        if self._now - awaiting.since_ns >= round(timeout_s * 1e9):
            action = awaiting.done.action
            self._ask_operator(
                verdicts.overdue(action, awaiting.failed, timeout_s, self.config.verdict_threshold)
            )

    def _on_command_result(self, result: CommandResult) -> None:
        if result.status == "accepted" or result.command_id not in self._sent:
            return
        self._resync = True
        if result.status == "held":
            return
        if self._plan is None or self._ended is not None:
            return
        reason = f"the twin refused {result.command_id}: {result.reason}"
        if self._step is not None:
            self._step_event("failed", reason)
            self._monitors("stop", self._step)
        self._plan_event(self._plan, "failed", reason)
        self._end("failed", reason)


def _duration(step: Step) -> int:
    last = step.trajectory.points[-1].t_ns if step.trajectory is not None else 0
    return max(step.duration_ns, last)

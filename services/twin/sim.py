"""The digital twin's world: one scene with the robot in MuJoCo, driven by commands and faults.

:class:`Sim` knows nothing of the bus; the service loop calls it between
control periods. It steps the physics at a fixed step, turning the joint
trajectory segments and gripper targets it accepted into servo set points;
it answers what is *observed* (with noise and perception biases, and the
symbolic facts read off the contacts), what the world looks like (for the
planner's collision scene) and what the episode achieved physically.

Commands and faults are checked completely before anything changes: a refused
one raises :class:`CommandError` / :class:`InjectionError` and the robot keeps
doing what it did (holding, if it was holding).

The e-stop is the controller's, not a message's to override: pressed, it holds
every arm joint and gripper where they are and no command is followed
(:class:`HeldError`); released, the robot still follows nothing until a command
re-arms it by naming that release (its ``rearm``), so a stale or stray command
sent before the release cannot start it moving.

A segment off the bus (:meth:`Sim.follow`) carries a lease, how long it may be
followed from when it is taken, which the sender renews every control period
(:meth:`Sim.renew`); when it runs out the arm is braked to rest and held, so a
dead or silent executor stops it. A segment that ended
more than :data:`MAX_BEHIND_NS` ago (made for a world long gone), starts more
than :data:`MAX_AHEAD_NS` ahead, or leases longer than :data:`MAX_LEASE_NS` is
refused.

``RTAMP_TWIN_PERTURB=k`` (k > 0) nudges every start by perturbation number k
(:func:`perturbation_from_env`), a stand-in for another CPU.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping

import mujoco
import numpy as np

from common.errors import ConfigError
from common.messages import (
    CommandStatus,
    Fact,
    GripperCommand,
    GripperTarget,
    Header,
    InjectionKind,
    JointState,
    JointTrajectory,
    JointTrajectorySegment,
    MoveObject,
    ObjectInHandOffset,
    ObservedState,
    Outcome,
    PerceptionBias,
    Pose,
    Quat,
    RobotGeometry,
    SetEStop,
    SetNoise,
    SetReleaseForce,
    Vec3,
    WorldDescription,
)
from common.robot import RobotDescription, load_robot
from common.robot.transforms import pose_from_arrays
from common.trajectory import Segment, Tracker
from services.twin.commands import check_gripper, check_limits, check_speeds, check_trajectory
from services.twin.errors import CommandError, HeldError, InjectionError
from services.twin.facts import ContactFacts
from services.twin.geometry import RobotBodies
from services.twin.injection import Biases, ObjectMover, checked_pose, in_hand_pose
from services.twin.noise import Noise
from services.twin.release import PlugRelease
from services.twin.scenes import Scene, build_scene

__all__ = [
    "MAX_AHEAD_NS",
    "MAX_BEHIND_NS",
    "MAX_LEASE_NS",
    "PERTURB_ENV",
    "PERTURB_SIZE",
    "Sim",
    "perturbation_from_env",
]

MAX_AHEAD_NS = 1_000_000_000
"""The furthest (sim ns) a segment off the bus may start after now."""
MAX_BEHIND_NS = 200_000_000
"""The longest (sim ns) before now a segment off the bus may have ended: a sender is a control period or
two behind the twin (a hold is a segment that ends where it starts), never this far."""
BRAKE_STEP_FRACTION = 0.5
"""While braking, each arm joint is damped to lose this fraction of its speed per physics step (its own
inertia decides the damping, which keeps it stable), as far as its actuator's force limit allows."""
BRAKE_AT_REST_RAD_S = 0.002
"""Braking ends, and the arm holds where it is, once every arm joint is slower than this."""
MAX_LEASE_NS = 1_000_000_000
"""The longest (sim ns) a segment or a renewal may lease the arm for without further word from its sender."""

DEFAULT_NOISE = Noise()
PERTURB_ENV = "RTAMP_TWIN_PERTURB"
PERTURB_SIZE = 1e-6
"""The most a perturbation changes one coordinate of a start: m for positions, rad for angles."""

log = logging.getLogger(__name__)


def perturbation_from_env() -> int:
    """The perturbation number in :data:`PERTURB_ENV`: 0 (none) when it is unset, empty or 0.

    Granule and contact physics is chaotic: the last bits of a floating-point
    result, which differ between CPUs, grow into a different trajectory. A
    test of a physical outcome must hold on any CPU, so CI runs it again from
    starts moved by :data:`PERTURB_SIZE`, as another CPU would move them.
    """
    raw = os.environ.get(PERTURB_ENV, "").strip()
    if not raw:
        return 0
    if not (raw.isascii() and raw.isdigit()):
        raise ConfigError(
            f"{PERTURB_ENV}={raw!r} is not a non-negative integer: "
            "leave it unset, empty or 0 for no perturbation, or set k > 0 for perturbation number k"
        )
    return int(raw)


class Sim:
    """A MuJoCo world for ``scene`` and ``seed`` with the robot at home; see the module docstring.

    ``noise`` applies to what :meth:`observe` reports (it lasts across resets,
    like a setting; :class:`SetNoise` changes it). ``estop``, ``estop_releases``
    and ``armed`` are the e-stop's state (see the module docstring). ``clear_bias_on_touch`` drops an
    object's perception bias as soon as the robot touches it. ``releases``
    holds each plug's release watcher (its force, and when it let go).
    ``perturbation`` is the number read from :data:`PERTURB_ENV` when it was built.
    """

    def __init__(
        self,
        scene: str,
        seed: int = 0,
        *,
        robot: str = "openarm",
        noise: Noise = DEFAULT_NOISE,
        clear_bias_on_touch: bool = True,
    ) -> None:
        self.robot: RobotDescription = load_robot(robot)
        self.noise = noise
        self.clear_bias_on_touch = clear_bias_on_touch
        self.episode = 0
        self.perturbation = perturbation_from_env()
        if self.perturbation:
            log.warning(
                "%s=%d: every start of this twin is nudged by up to %g m / rad, a stand-in for another CPU",
                PERTURB_ENV,
                self.perturbation,
                PERTURB_SIZE,
            )
        self._load(build_scene(scene, seed, self.robot))

    # -- episode --------------------------------------------------------------------------------

    @property
    def scene_name(self) -> str:
        return self.scene.name

    @property
    def seed(self) -> int:
        return self.scene.seed

    @property
    def time_ns(self) -> int:
        return self._steps * self.dt_ns

    def reset(self, scene: str | None = None, seed: int | None = None) -> None:
        """Start a new episode (counted in :attr:`episode`); rebuilds the scene if it or the seed changed."""
        name = scene or self.scene.name
        seed = self.scene.seed if seed is None else seed
        if (name, seed) != (self.scene.name, self.scene.seed):
            self._load(build_scene(name, seed, self.robot))
        else:
            self._start()
        self.episode += 1

    def _load(self, scene: Scene) -> None:
        self.scene, self.model = scene, scene.model
        self.data, self._fk = mujoco.MjData(self.model), mujoco.MjData(self.model)
        self.dt_ns = round(self.model.opt.timestep * 1e9)
        arms = self.robot.arms.values()
        self._arm_joints = tuple(j for arm in arms for j in arm.joints)
        self._arm_qpos = np.array([self.model.joint(j).qposadr[0] for j in self._arm_joints])
        self._arm_ctrl = np.array([self.model.actuator(a).id for arm in arms for a in arm.actuators])
        self._arm_dof = np.array([self.model.joint(j).dofadr[0] for j in self._arm_joints])
        gains = [self.robot.servos[a] for arm in arms for a in arm.actuators]
        self._servo_kp, self._servo_kv = np.array([[g.kp, g.kv] for g in gains]).T
        self._limits = {j: tuple(self.model.joint(j).range) for j in self._arm_joints}
        self._grip_ctrl = np.array([self.model.actuator(arm.gripper_actuator).id for arm in arms])
        self._grip_open = np.array([arm.gripper_open for arm in arms])
        self._grip_closed = np.array([arm.gripper_closed for arm in arms])
        observed = sorted((j for arm in arms for j in (*arm.joints, *arm.finger_joints)), key=self._qpos_of)
        self._observed_joints = observed
        self._obs_qpos = np.array([self._qpos_of(j) for j in observed])
        self._obs_dof = np.array([self.model.joint(j).dofadr[0] for j in observed])
        self._ee_sites = {side: self.model.site(arm.ee_site).id for side, arm in self.robot.arms.items()}
        self._object_ids = np.array([self.model.body(n).id for n in self.scene.movable], dtype=int)
        self._facts = ContactFacts(scene)
        self._robot_bodies = RobotBodies(self.model, (*scene.objects, *scene.granules))
        self._start()

    def _qpos_of(self, joint: str) -> int:
        return int(self.model.joint(joint).qposadr[0])

    def _start(self) -> None:
        """The world at its start: objects at rest where the scene puts them, robot at home, hands open."""
        mujoco.mj_resetData(self.model, self.data)
        for joint, value in self.robot.home_q.items():
            self.data.joint(joint).qpos = value
        if self.perturbation:
            self._perturb(np.random.default_rng((self.perturbation, self.scene.seed)))
        self._steps = 0
        home = [self.robot.home_q[j] for j in self._arm_joints]
        self._arms = Tracker(self._arm_joints, home)
        self._grippers = Tracker(tuple(self.robot.arms), np.ones(len(self.robot.arms)))
        self._apply_controls(0)
        self._mover = ObjectMover(self.model, self.scene)
        self._biases = Biases()
        self.releases = {link.plug: PlugRelease(self.model, link) for link in self.scene.plugs}
        self.estop, self.estop_releases, self.armed = False, 0, True
        self._lease_until_ns: int | None = None
        self._braking = False
        self._lease_command = ""
        self._expired: tuple[str, int] | None = None
        self._rng = np.random.default_rng(self.scene.seed)
        mujoco.mj_step(self.model, self.data, round(self.scene.settle_s * 1e9 / self.dt_ns))
        self.data.time = 0.0
        mujoco.mj_forward(self.model, self.data)

    def _perturb(self, rng: np.random.Generator) -> None:
        """Shift every free body by up to :data:`PERTURB_SIZE` along each axis, turn it as much about each
        of its axes, and turn each arm joint as much: before the settle, so the whole episode differs."""
        model, qpos, size = self.model, self.data.qpos, PERTURB_SIZE
        for joint in np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE):
            adr = model.jnt_qposadr[joint]
            qpos[adr : adr + 3] += rng.uniform(-size, size, 3)
            mujoco.mju_quatIntegrate(qpos[adr + 3 : adr + 7], rng.uniform(-size, size, 3), 1.0)
        qpos[self._arm_qpos] += rng.uniform(-size, size, len(self._arm_qpos))

    # -- physics --------------------------------------------------------------------------------

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps, following the accepted commands and any sliding object."""
        model, data = self.model, self.data
        for _ in range(n):
            t = self.time_ns
            if self._lease_until_ns is not None and t >= self._lease_until_ns:
                self._expire(t)
            self._apply_controls(t)
            if self._braking:
                self._brake()
            self._mover.advance(data, t)
            mujoco.mj_step(model, data)
            self._steps += 1
            for release in self.releases.values():
                release.update(data, self.time_ns)

    def _apply_controls(self, t_ns: int) -> None:
        self.data.ctrl[self._arm_ctrl] = self._arms.at(t_ns)
        opening = self._grippers.at(t_ns)
        self.data.ctrl[self._grip_ctrl] = self._grip_closed + opening * (self._grip_open - self._grip_closed)

    # -- commands -------------------------------------------------------------------------------

    def hold(self) -> None:
        """Every arm joint stays where it is now, grippers at their target; pending segments (and their
        lease, a stop under way) are dropped."""
        self._lease_until_ns, self._braking = None, False
        now = self.time_ns
        self._arms.hold(self.data.qpos[self._arm_qpos], now)
        self._grippers.hold(self._grippers.at(now), now)

    def set_joint_positions(self, q: Mapping[str, float]) -> None:
        """Put arm joints at ``q`` at once (at rest) and hold them there: a scripted start pose.

        Only for setting a scene up (tests, scenarios); a running robot is moved with commands.
        """
        unknown = sorted(set(q) - set(self._arms.index))
        if unknown:
            raise CommandError(f"unknown joints {unknown}; arm joints: {', '.join(self._arm_joints)}")
        names = list(q)
        check_limits(names, np.array([[q[n] for n in names]], dtype=float), self._limits)
        for name in names:
            self.data.joint(name).qpos = q[name]
            self.data.joint(name).qvel = 0.0
        mujoco.mj_forward(self.model, self.data)
        self.hold()

    def follow(self, command: JointTrajectorySegment | GripperCommand) -> tuple[CommandStatus, str] | None:
        """Apply a command off the bus; None when it is followed, else its status and reason. A refused
        one stops the robot where it is, as a real controller would; a held one finds it stopped."""
        try:
            if isinstance(command, JointTrajectorySegment):
                lease = (command.command_id, command.lease_ns)
                self.command_trajectory(command.start_ns, command.trajectory, command.rearm, lease)
            else:
                self.command_gripper(command.start_ns, command.target, command.rearm)
        except HeldError as err:
            return "held", str(err)
        except CommandError as err:
            self.hold()
            return "refused", str(err)
        return None

    def _check_timing(self, start_ns: int, end_ns: int, lease_for_ns: int) -> None:
        """Refuse a segment off the bus that is over, starts too far ahead or leases too long."""
        now = self.time_ns
        if end_ns < now - MAX_BEHIND_NS:
            ends = end_ns * 1e-9
            raise CommandError(
                f"stale: the segment ended at {ends:.3f} s, more than {MAX_BEHIND_NS * 1e-9:g} s"
                f" before now ({now * 1e-9:.3f} s)"
            )
        if start_ns > now + MAX_AHEAD_NS:
            raise CommandError(
                f"too far ahead: the segment starts at {start_ns * 1e-9:.3f} s, more than"
                f" {MAX_AHEAD_NS * 1e-9:g} s after now ({now * 1e-9:.3f} s)"
            )
        self._check_lease(lease_for_ns)

    def _check_lease(self, for_ns: int) -> None:
        if for_ns <= 0:
            raise CommandError("no lease: a segment off the bus must say how long it may be followed")
        if for_ns > MAX_LEASE_NS:
            raise CommandError(
                f"lease too long: {for_ns * 1e-9:.3f} s, more than {MAX_LEASE_NS * 1e-9:g} s without word"
            )

    def renew(self, for_ns: int) -> None:
        """Extend the lease of the segment being followed to ``for_ns`` from now (at most
        :data:`MAX_LEASE_NS`); after it ran out, a renewal starts nothing."""
        if self._lease_until_ns is not None:
            self._lease_until_ns = max(self._lease_until_ns, self.time_ns + min(for_ns, MAX_LEASE_NS))

    def _expire(self, t_ns: int) -> None:
        """The lease ran out: the arm holds where it is, and the service is told which segment it was."""
        self._expired = (self._lease_command, t_ns)
        self._lease_until_ns = None
        inertia = np.empty((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, inertia)
        damping = BRAKE_STEP_FRACTION * np.diag(inertia)[self._arm_dof] / self.model.opt.timestep
        self._brake_lead_s = np.maximum(damping - self._servo_kv, 0.0) / self._servo_kp
        self._braking = True

    def _brake(self) -> None:
        """A controlled stop: each arm servo's set point trails its joint by the velocity that makes it a
        damper of :data:`BRAKE_STEP_FRACTION` (no spring to rebound) until the arm is at rest, then holds."""
        qvel = self.data.qvel[self._arm_dof]
        if np.abs(qvel).max() < BRAKE_AT_REST_RAD_S:
            self.hold()
            self._apply_controls(self.time_ns)
            return
        self.data.ctrl[self._arm_ctrl] = self.data.qpos[self._arm_qpos] - self._brake_lead_s * qvel

    def take_expired(self) -> tuple[str, str] | None:
        """The segment whose lease ran out since the last call, and why the arm holds; None if none did."""
        if self._expired is None:
            return None
        (command_id, at_ns), self._expired = self._expired, None
        return command_id, f"the command lease ran out at {at_ns * 1e-9:.3f} s without word from its sender"

    def command_trajectory(
        self, start_ns: int, trajectory: JointTrajectory, rearm: int = 0, lease: tuple[str, int] | None = None
    ) -> None:
        """Follow ``trajectory`` from sim time ``start_ns`` (its ``t_ns`` are relative to that).

        The named joints leave what they followed at ``start_ns``; a first
        point after ``t_ns`` 0 is reached from the command in force then.
        ``rearm`` names the e-stop release after which it may move the robot;
        ``lease`` (a command off the bus: its id and lease) is checked with the
        segment's timing, and holds the arm when it runs out.
        """
        joints, times, positions, velocities = check_trajectory(start_ns, trajectory, self._limits)
        if lease is not None:
            self._check_timing(start_ns, start_ns + int(times[-1]), lease[1])
        self._require_armed(rearm)
        if times[0] > 0:
            now = self._arms.values_at(joints, start_ns)
            times, positions = np.concatenate([[0.0], times]), np.vstack([now, positions])
            if velocities is not None:
                velocities = np.vstack([np.zeros(len(joints)), velocities])
        check_speeds(joints, times, positions, velocities, self.robot.velocity_limits)
        self._arms.command(joints, Segment(start_ns, times, positions, velocities))
        if lease is not None:
            self._lease_command, self._lease_until_ns = lease[0], self.time_ns + lease[1]

    def command_gripper(self, start_ns: int, target: GripperTarget, rearm: int = 0) -> None:
        """Move gripper ``target.gripper`` to ``target.opening`` (0 closed .. 1 open) from ``start_ns``."""
        check_gripper(start_ns, target, self._grippers.names)
        self._require_armed(rearm)
        self._grippers.command([target.gripper], Segment.constant(start_ns, [target.opening]))

    def _require_armed(self, rearm: int) -> None:
        """:class:`HeldError` unless the robot may move: the e-stop is not pressed, and after a release
        the robot was re-armed (by this command naming the release, or an earlier one)."""
        if self.estop:
            raise HeldError("the e-stop is pressed: the robot holds and follows no command until released")
        if self.armed:
            return
        if rearm != self.estop_releases:
            named = f"it names release {rearm}" if rearm else "it names none"
            raise HeldError(
                f"the e-stop was released (release {self.estop_releases}): the robot follows no command"
                f" until one re-arms it naming that release; {named}"
            )
        self.armed = True

    # -- faults ---------------------------------------------------------------------------------

    def inject(self, fault: InjectionKind) -> None:
        """Apply one fault injection now; a bad one raises :class:`InjectionError` and changes nothing."""
        match fault:
            case MoveObject():
                self._move_object(fault)
            case ObjectInHandOffset():
                self._offset_in_hand(fault)
            case PerceptionBias():
                self._mover.require(fault.object)
                self._biases.set(fault.object, checked_pose(fault.offset, f"bias of {fault.object!r}"))
            case SetEStop():
                self._set_estop(bool(fault.pressed))
            case SetReleaseForce():
                self._set_release_force(fault)
            case SetNoise():
                self.noise = Noise.from_message(fault)
            case _:
                raise InjectionError(f"unknown fault kind {type(fault).__name__}")

    def _set_estop(self, pressed: bool) -> None:
        """Pressed: hold everything where it is now. Released: count the release, disarmed until a
        command names it."""
        if pressed:
            self.hold()
            self.armed = False
        elif self.estop:
            self.estop_releases += 1
        self.estop = pressed

    def _move_object(self, fault: MoveObject) -> None:
        self._mover.require(fault.object)
        if (fault.pose is None) == (fault.delta is None):
            raise InjectionError(f"move of {fault.object!r} needs exactly one of pose or delta")
        if not (math.isfinite(fault.slide_s) and 0.0 <= fault.slide_s <= 60.0):
            raise InjectionError(f"slide_s must be within [0, 60] s, got {fault.slide_s}")
        position, quaternion = self._mover.pose(self.data, fault.object)
        if fault.pose is not None:
            target = checked_pose(fault.pose, f"pose for {fault.object!r}")
        else:
            delta = np.array([fault.delta.x, fault.delta.y, fault.delta.z])
            target = checked_pose(
                pose_from_arrays(position + delta, quaternion), f"{fault.object!r} moved by {delta.tolist()}"
            )
        if fault.slide_s > 0:
            self._mover.slide(self.data, fault.object, target, self.time_ns, fault.slide_s)
        else:
            self._mover.teleport(self.data, fault.object, target, stop=True)

    def _offset_in_hand(self, fault: ObjectInHandOffset) -> None:
        self._mover.require(fault.object)
        offset = checked_pose(fault.offset, f"in-hand offset of {fault.object!r}")
        facts, _ = self._facts.facts(self.data)
        hands = [f.args[1] for f in facts if f.predicate == "bound" and f.args[0] == fault.object]
        if not hands:
            raise InjectionError(f"{fault.object!r} is not held: no hand has it between both fingers")
        site = self._ee_sites[hands[0]]
        hand = self.data.site_xpos[site].copy(), _site_quat(self.data, site)
        target = in_hand_pose(hand, self._mover.pose(self.data, fault.object), offset)
        self._mover.teleport(self.data, fault.object, target, stop=False)

    def _set_release_force(self, fault: SetReleaseForce) -> None:
        release = self.releases.get(fault.plug)
        if release is None:
            plugs = ", ".join(self.releases) or "none in this scene"
            raise InjectionError(f"unknown plug {fault.plug!r}; plugs: {plugs}")
        if not (math.isfinite(fault.force_n) and fault.force_n > 0):
            raise InjectionError(f"release force must be a positive number of newtons, got {fault.force_n}")
        release.force_n = float(fault.force_n)

    # -- what is seen ---------------------------------------------------------------------------

    def observe(self, header: Header) -> ObservedState:
        """The observed state now: noisy joints and poses, biased object poses, facts from physics."""
        data, rng, noise = self.data, self._rng, self.noise
        facts, contacts = self._facts.facts(data)
        if self.clear_bias_on_touch:
            self._biases.clear(self._facts.touched(contacts))
        facts += [
            Fact("connected", (r.link.plug, r.link.socket))
            for r in self.releases.values()
            if r.connected(data)
        ]
        if self.estop:
            facts.append(Fact("estop"))
        objects, sides = self.scene.movable, list(self._ee_sites)
        positions, quats = self._believed_object_poses()
        sites = [self._ee_sites[s] for s in sides]
        positions = noise.positions(rng, np.vstack([positions, data.site_xpos[sites]]))
        quats = noise.quaternions(rng, np.vstack([quats, [_site_quat(data, site) for site in sites]]))
        poses = _poses(positions, quats)
        return ObservedState(
            header=header,
            joints=JointState(
                names=list(self._observed_joints),
                positions=noise.joints(rng, data.qpos[self._obs_qpos]).tolist(),
                velocities=data.qvel[self._obs_dof].tolist(),
                efforts=data.qfrc_actuator[self._obs_dof].tolist(),
            ),
            objects=dict(zip(objects, poses[: len(objects)], strict=True)),
            end_effectors=dict(zip(sides, poses[len(objects) :], strict=True)),
            tracking_error=self._tracking_error(),
            facts=facts,
            estop=self.estop,
            estop_releases=self.estop_releases,
            armed=self.armed,
        )

    def _believed_object_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """World poses of the movable objects with their perception biases, before noise."""
        ids = self._object_ids
        positions, quats = self.data.xpos[ids].copy(), self.data.xquat[ids].copy()
        for i, name in enumerate(self.scene.movable):
            positions[i], quats[i] = self._biases.apply(name, positions[i], quats[i])
        return positions, quats

    def _tracking_error(self) -> dict[str, float]:
        """Per arm: distance (m) from the grasp site at the commanded joints to where it is."""
        fk = self._fk
        fk.qpos[:] = self.data.qpos
        fk.qpos[self._arm_qpos] = self.data.ctrl[self._arm_ctrl]
        mujoco.mj_kinematics(self.model, fk)
        return {
            side: float(np.linalg.norm(fk.site_xpos[site] - self.data.site_xpos[site]))
            for side, site in self._ee_sites.items()
        }

    def world(self, header: Header) -> WorldDescription:
        """Every object's shape, size and (believed: biased, noise-free) pose, for the planner."""
        positions, quats = self._believed_object_poses()
        believed = {
            n: pose_from_arrays(p, q) for n, p, q in zip(self.scene.movable, positions, quats, strict=True)
        }
        objects = [
            obj.describe(believed.get(name, obj.start_pose())) for name, obj in self.scene.objects.items()
        ]
        return WorldDescription(
            header=header, scene=self.scene.name, seed=self.scene.seed, robot=self.robot.name, objects=objects
        )

    def robot_geometry(self, header: Header) -> RobotGeometry:
        """Every robot body's true world pose and its primitives, for viewers (see :mod:`.geometry`)."""
        return self._robot_bodies.geometry(self.data, header, self.robot.name)

    def outcome(self, header: Header, *, final: bool = False) -> Outcome:
        """What the episode achieved so far, measured physically, with the scene's success criterion."""
        measures = self.scene.outcome.measure(self.model, self.data)
        measures["elapsed_s"] = self.time_ns * 1e-9
        return Outcome(
            header=header,
            scene=self.scene.name,
            seed=self.scene.seed,
            episode=self.episode,
            success=self.scene.outcome.success(measures),
            measures=measures,
            elapsed_ns=self.time_ns,
            final=final,
        )

    def true_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """The real world pose ``(position, quaternion)`` of object ``name`` (no bias, no noise)."""
        self._mover.require(name)
        return self._mover.pose(self.data, name)


def _poses(positions: np.ndarray, quats: np.ndarray) -> list[Pose]:
    """Poses from rows of positions (n, 3) and quaternions (n, 4), normalised with ``w >= 0``."""
    quats = quats / np.linalg.norm(quats, axis=1, keepdims=True)
    quats *= np.where(quats[:, :1] < 0, -1.0, 1.0)
    return [
        Pose(position=Vec3(*p), orientation=Quat(*q))
        for p, q in zip(positions.tolist(), quats.tolist(), strict=True)
    ]


def _site_quat(data: mujoco.MjData, site: int) -> np.ndarray:
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, data.site_xmat[site])
    return quat

"""One description of the robot, from which the twin (MuJoCo) and the planner (Pinocchio) both build.

The vendor MJCF is loaded fresh for every :meth:`RobotDescription.spec`, and the
physics the vendor leaves out is added here, once: gravity compensation (the
vendor model has none: its hand sags 5 mm in 1 s at home_q), the servo gains and force
limits measured in docs/architecture.md §8, the friction cone and step that grasping
needs, and a grasp-centre site between the fingertips (the vendor's
``*_ee_control_point`` sits at the wrist flange, 16 cm behind the pads).

MuJoCo is imported by the functions that build a spec, not by this module: the
processes that only need Pinocchio (planner, executor, detector) read the
normalised model from :mod:`common.robot.cache` and never pay MuJoCo's import,
nor the vendor package's, which imports MuJoCo to give its file's path.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

from common.errors import ConfigError
from common.messages import Pose
from common.robot.transforms import IDENTITY, pose_to_arrays

if TYPE_CHECKING:
    import mujoco

__all__ = [
    "ROBOTS",
    "ArmInfo",
    "RobotDescription",
    "ServoGains",
    "compile_spec",
    "load_robot",
]

TIMESTEP_S = 0.002
IMPRATIO = 10.0
_EMPTY_PREFIX_WARNING = "Attaching a spec with an empty prefix"


class ServoGains(NamedTuple):
    """A position servo: ``force = clamp(kp * (ctrl - q) - kv * qdot, ±force_limit)`` (N·m, rad)."""

    kp: float
    kv: float
    force_limit: float


class ArmInfo(NamedTuple):
    """Names of one arm's elements in the MuJoCo model (and the Pinocchio copy), in q order.

    ``gripper_open`` / ``gripper_closed`` are the gripper actuator's control
    values (rad) at full opening and with the jaws touching.
    """

    side: str
    joints: tuple[str, ...]
    actuators: tuple[str, ...]
    finger_joints: tuple[str, ...]
    gripper_actuator: str
    ee_site: str
    bodies: tuple[str, ...]
    gripper_open: float = 0.0
    gripper_closed: float = 0.0


@dataclass(frozen=True)
class RobotDescription:
    """A robot model with its physics settings, arms and a safe start configuration.

    ``servos`` maps actuator name to its gains; ``grasp_sites`` maps a new site's
    name to ``(body, position in that body's frame)``.
    """

    name: str
    arms: dict[str, ArmInfo]
    mjcf_package: str
    """The distribution that installs the MJCF and its meshes: its files and version key the cache."""
    locate_mjcf: Callable[[], str] = field(repr=False, compare=False)
    """The MJCF's path, asked only when it is read (the vendor's package imports MuJoCo to say it)."""
    home_q: dict[str, float]
    servos: dict[str, ServoGains]
    velocity_limits: dict[str, float]
    """Each arm joint's top speed (rad/s), the vendor's: the twin refuses a segment that would pass it."""
    grasp_sites: dict[str, tuple[str, tuple[float, float, float]]] = field(default_factory=dict)

    @cached_property
    def mjcf_path(self) -> Path:
        """The vendor MJCF this description starts from."""
        return Path(self.locate_mjcf())

    def spec(self) -> mujoco.MjSpec:
        """A fresh spec of the robot alone, with gravity compensation, servo gains and contact options."""
        import mujoco

        spec = mujoco.MjSpec.from_file(str(self.mjcf_path))
        for body in spec.bodies[1:]:
            body.gravcomp = 1.0
        for joint in spec.joints:
            joint.actgravcomp = True
        for name, gains in self.servos.items():
            _set_servo(spec.actuator(name), gains)
        for site_name, (body_name, pos) in self.grasp_sites.items():
            spec.body(body_name).add_site(name=site_name, pos=list(pos), size=[0.01, 0.0, 0.0], group=4)
        set_contact_options(spec)
        return spec

    def attach_to(self, scene: mujoco.MjSpec, base: Pose = IDENTITY) -> None:
        """Attach the robot into ``scene`` with its root at world pose ``base``, keeping every name.

        ``attach`` carries neither the friction cone, impratio nor timestep into
        the parent, so they are set on the scene. Names stay unchanged (empty
        prefix), about which MuJoCo warns; :func:`compile_spec` compiles quietly.
        """
        set_contact_options(scene)
        position, quaternion = pose_to_arrays(base)
        frame = scene.worldbody.add_frame(pos=position, quat=quaternion)
        with _quiet_empty_prefix():
            scene.attach(self.spec(), frame=frame, prefix="")

    def joint_values(self, q: Mapping[str, float]) -> dict[str, float]:
        """``home_q`` overridden by ``q``; unknown joint names raise :class:`ConfigError`."""
        unknown = sorted(set(q) - set(self.home_q))
        if unknown:
            raise ConfigError(
                f"unknown joints {unknown} for robot {self.name!r}; joints: {sorted(self.home_q)}"
            )
        return {**self.home_q, **q}

    def arm(self, side: str) -> ArmInfo:
        """The arm on ``side``; a clear error lists the sides that exist."""
        try:
            return self.arms[side]
        except KeyError:
            raise ConfigError(f"robot {self.name!r} has no arm {side!r}; arms: {sorted(self.arms)}") from None


def set_contact_options(spec: mujoco.MjSpec) -> None:
    """Elliptic cone and impratio 10 (a pinched object otherwise creeps out of the jaws), 2 ms step."""
    import mujoco

    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = IMPRATIO
    spec.option.timestep = TIMESTEP_S


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile a spec holding an attached robot without MuJoCo's empty-prefix warning on every compile."""
    with _quiet_empty_prefix():
        return spec.compile()


def _set_servo(actuator: mujoco.MjsActuator, gains: ServoGains) -> None:
    """Make ``actuator`` a position servo with these gains and a symmetric force limit."""
    import mujoco

    actuator.gainprm[0] = gains.kp
    actuator.biasprm[:3] = [0.0, -gains.kp, -gains.kv]
    actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    actuator.forcerange = [-gains.force_limit, gains.force_limit]


@contextmanager
def _quiet_empty_prefix() -> Iterator[None]:
    """Drop MuJoCo's warning about an empty attach prefix (C handler and Python), pass others on.

    The C warning would otherwise also write ``MUJOCO_LOG.TXT`` into the working directory.
    """
    import mujoco

    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(_pass_on_other_warnings)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=_EMPTY_PREFIX_WARNING)
            yield
    finally:
        mujoco.set_mju_user_warning(previous)


def _pass_on_other_warnings(message: str) -> None:
    if not message.startswith(_EMPTY_PREFIX_WARNING):
        warnings.warn(f"MuJoCo: {message}", RuntimeWarning, stacklevel=2)


def _openarm(finger_kp: float) -> RobotDescription:
    """OpenArm bimanual v2 (Apache-2.0, package ``openarm-mujoco``): two 7-DoF arms with hinged jaws."""
    arms, servos, home, speeds = {}, {}, {}, {}
    for side, sign in (("left", 1.0), ("right", -1.0)):
        arm = _openarm_arm(side, sign)
        arms[side] = arm
        speeds |= dict(zip(arm.joints, _OPENARM_VELOCITY_LIMITS, strict=True))
        for index, actuator in enumerate(arm.actuators):
            servos[actuator] = _OPENARM_ARM_SERVOS[index]
        servos[arm.gripper_actuator] = ServoGains(finger_kp, _OPENARM_FINGER_KV, _OPENARM_FINGER_FORCE)
        home |= dict(zip(arm.joints, _OPENARM_HOME[side], strict=True))
        home |= {finger: arm.gripper_open for finger in arm.finger_joints}
    return RobotDescription(
        name="openarm",
        arms=arms,
        mjcf_package="openarm-mujoco",
        locate_mjcf=_openarm_bimanual_xml,
        home_q=home,
        servos=servos,
        velocity_limits=speeds,
        grasp_sites={
            arm.ee_site: (f"openarm_{side}_ee_base_link", _OPENARM_GRASP_OFFSET) for side, arm in arms.items()
        },
    )


def _openarm_bimanual_xml() -> str:
    import openarm_mujoco.v2

    return openarm_mujoco.v2.openarm_bimanual_xml()


def _openarm_arm(side: str, sign: float) -> ArmInfo:
    """Names of one OpenArm arm; ``sign`` is the way its jaws open (the right gripper mirrors the left)."""
    links = [f"openarm_{side}_link{i}" for i in range(1, 7)]
    return ArmInfo(
        side=side,
        joints=tuple(f"openarm_{side}_joint{i}" for i in range(1, 8)),
        actuators=tuple(f"{side}_joint{i}_ctrl" for i in range(1, 8)),
        finger_joints=(f"openarm_{side}_finger_joint1", f"openarm_{side}_finger_joint2"),
        gripper_actuator=f"{side}_finger1_ctrl",
        ee_site=f"{side}_grasp_site",
        bodies=(
            f"openarm_{side}_base_link",
            *links,
            f"openarm_{side}_ee_base_link",
            f"openarm_{side}_ee_inner_finger",
            f"openarm_{side}_ee_outer_finger",
        ),
        gripper_open=sign * _OPENARM_FINGER_OPEN_RAD,
        gripper_closed=0.0,
    )


# docs/architecture.md §8: joints 1-2 kp 230 ±40 N·m, 3-4 kp 190 ±27 N·m, 5-7 kp 30 ±7 N·m; vendor kv.
_OPENARM_ARM_SERVOS = (
    ServoGains(230.0, 2.7, 40.0),
    ServoGains(230.0, 2.7, 40.0),
    ServoGains(190.0, 2.2, 27.0),
    ServoGains(190.0, 2.2, 27.0),
    ServoGains(30.0, 1.5, 7.0),
    ServoGains(30.0, 1.5, 7.0),
    ServoGains(30.0, 1.5, 7.0),
)
# The `<limit velocity>` of joints 1-7 in the vendor's URDF (openarm_description, v1.0; the MJCF carries
# none), rad/s; its `<limit effort>` values are the force limits above.
_OPENARM_VELOCITY_LIMITS = (16.754666, 16.754666, 5.445426, 5.445426, 20.943946, 20.943946, 20.943946)
_OPENARM_FINGER_KV = 0.2
_OPENARM_FINGER_FORCE = 7.0
_OPENARM_FINGER_OPEN_RAD = 0.7854  # the finger joints' range end; at 0 the jaws touch
# Between the fingertip pads, along the hand axis from the joint-7 flange (m, in ee_base_link).
_OPENARM_GRASP_OFFSET = (0.0, 0.0, -0.16)
# Elbows bent, hands forward and level, well above a table 0.335 m below the arm origin. The right
# arm mirrors the left: its joints 1-3 and 5-7 turn about mirrored axes (opposite sign), joint 4 not.
_OPENARM_HOME = {
    "left": (0.4, -0.2, 0.0, 2.35, 0.0, -0.3, 0.0),
    "right": (-0.4, 0.2, 0.0, 2.35, 0.0, 0.3, 0.0),
}

ROBOTS: dict[str, Callable[[float], RobotDescription]] = {"openarm": _openarm}


def load_robot(name: str = "openarm", *, finger_kp: float = 100.0) -> RobotDescription:
    """The description of robot ``name``; ``finger_kp`` is the gripper servo gain (N·m/rad).

    Raises :class:`ConfigError` listing the known robots when ``name`` is not one of them.
    """
    try:
        build = ROBOTS[name]
    except KeyError:
        raise ConfigError(f"unknown robot {name!r}; known robots: {sorted(ROBOTS)}") from None
    if not finger_kp > 0:
        raise ConfigError(f"finger_kp must be positive, got {finger_kp}")
    return build(finger_kp)

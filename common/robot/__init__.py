"""The robot model shared by the twin and the planner: description, kinematics, pose maths.

``description`` loads the MJCF once per spec and adds the physics the vendor
leaves out; ``kinematics`` builds Pinocchio from a normalised copy of that same
spec (``normalise``); ``transforms`` converts between wire poses and numpy.
"""

from common.robot.description import ROBOTS, ArmInfo, RobotDescription, ServoGains, compile_spec, load_robot
from common.robot.kinematics import IkResult, Kinematics

__all__ = [
    "ROBOTS",
    "ArmInfo",
    "IkResult",
    "Kinematics",
    "RobotDescription",
    "ServoGains",
    "compile_spec",
    "load_robot",
]

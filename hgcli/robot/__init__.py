"""Robot descriptions: loading, the kinematic chain, forward kinematics, link meshes.

This package imports no heavy library at import time; trimesh and yourdfpy load on use.
"""

from hgcli.robot.description import BUILTIN_ROBOTS, load_robot
from hgcli.robot.model import Geometry, JointSpec, RobotModel

__all__ = ["BUILTIN_ROBOTS", "Geometry", "JointSpec", "RobotModel", "load_robot"]

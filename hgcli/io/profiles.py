"""Driver profiles: the names, topics and rules one ROS driver expects of an export.

A profile says which ROS version and distro the bag is for, what the driver calls each
joint, which controller takes the commands and on which topic, whether a forward position
controller exists to feed, the controller's cycle, whether each trajectory must end at
rest (ros2_control's ``allow_nonzero_velocity_at_trajectory_end: false``, Jazzy's default)
and the name of the ROS package the robot's meshes are written to. Three ship
(:data:`BUILTIN_PROFILES`, docs/outputs.md says where each fact comes from); any other
driver is described by a TOML file of the same keys.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from hgcli.errors import ExportError

RosVersion = Literal[1, 2]
KR_JOINTS = tuple(f"joint_a{i}" for i in range(1, 7))


@dataclass(frozen=True)
class DriverProfile:
    """What one driver expects. ``joints`` maps the robot's URDF joint names to the
    driver's (empty: the driver uses the URDF's names); ``package`` may hold ``{robot}``."""

    name: str
    summary: str
    ros_version: RosVersion
    distro: str
    controller: str
    trajectory_topic: str
    forward_topic: str | None
    cycle_s: float
    zero_end_velocity: bool
    joints: tuple[tuple[str, str], ...] = ()
    package: str = "{robot}_hgcli_description"

    def joint_names(self, robot_joints: Sequence[str]) -> tuple[str, ...]:
        """The driver's name of each robot joint, in the robot's order.

        Raises ExportError when the profile names a joint the robot lacks, or leaves one
        of the robot's joints unnamed.
        """
        if not self.joints:
            return tuple(robot_joints)
        mapping = dict(self.joints)
        lacking = [j for j in mapping if j not in robot_joints]
        if lacking:
            raise ExportError(
                f"target {self.name}: names joint(s) the robot lacks: {', '.join(lacking)} "
                f"(the robot's joints: {', '.join(robot_joints)})",
                hint="pick another --target (hgcli export --list-targets) or write a "
                     "profile for this robot")
        unnamed = [j for j in robot_joints if j not in mapping]
        if unnamed:
            raise ExportError(
                f"target {self.name}: gives no driver name for the robot's joint(s) "
                f"{', '.join(unnamed)}", hint="name every joint in the profile's [joints]")
        return tuple(mapping[j] for j in robot_joints)

    def package_name(self, robot_name: str) -> str:
        name = self.package.replace("{robot}", robot_name)
        return re.sub(r"[^a-z0-9_]", "_", name.lower())

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "summary": self.summary, "ros_version": self.ros_version,
                "distro": self.distro, "controller": self.controller,
                "trajectory_topic": self.trajectory_topic, "forward_topic": self.forward_topic,
                "cycle_s": self.cycle_s, "zero_end_velocity": self.zero_end_velocity,
                "joints": dict(self.joints) or "the URDF's", "package": self.package}


BUILTIN_PROFILES: Mapping[str, DriverProfile] = {
    "ros1-rsi": DriverProfile(
        name="ros1-rsi",
        summary="kuka_rsi_hw_interface (ROS-Industrial kuka_experimental)",
        ros_version=1, distro="noetic", controller="position_trajectory_controller",
        trajectory_topic="/position_trajectory_controller/command", forward_topic=None,
        cycle_s=0.004, zero_end_velocity=False,
        joints=tuple((j, j) for j in KR_JOINTS)),
    "ros2-kuka-drivers": DriverProfile(
        name="ros2-kuka-drivers",
        summary="kuka_rsi_driver (kroshu/kuka_drivers)",
        ros_version=2, distro="humble", controller="joint_trajectory_controller",
        trajectory_topic="/joint_trajectory_controller/joint_trajectory", forward_topic=None,
        cycle_s=0.004, zero_end_velocity=False,
        joints=tuple((j, f"joint_{i}") for i, j in enumerate(KR_JOINTS, 1))),
    "ros2-jtc": DriverProfile(
        name="ros2-jtc",
        summary="any ros2_control driver, its controllers at Jazzy's defaults",
        ros_version=2, distro="jazzy", controller="joint_trajectory_controller",
        trajectory_topic="/joint_trajectory_controller/joint_trajectory",
        forward_topic="/forward_position_controller/commands", cycle_s=0.004,
        zero_end_velocity=True),
}
#: Names earlier hgcli versions took, and the profile each now means.
OLD_NAMES: Mapping[str, str] = {"ros2-rsi": "ros2-jtc"}
DEFAULT_PROFILE: Mapping[RosVersion, str] = {1: "ros1-rsi", 2: "ros2-jtc"}

_TOML_KEYS = {"name", "summary", "ros_version", "distro", "controller", "trajectory_topic",
              "forward_topic", "cycle_s", "zero_end_velocity", "joints", "package"}
_TOPIC = re.compile(r"/[A-Za-z_][A-Za-z0-9_/]*")


def load_profile_file(path: Path) -> DriverProfile:
    """A user profile from TOML: the keys of :class:`DriverProfile` at the top level,
    ``[joints]`` a table of URDF name = driver name, ``forward_topic`` omitted or ``""``
    when the driver has no forward position controller."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise ExportError(f"target profile {path}: cannot read it ({err.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ExportError(f"target profile {path}: not valid TOML ({err})") from None
    where = f"target profile {path}"
    unknown = sorted(set(data) - _TOML_KEYS)
    if unknown:
        raise ExportError(f"{where}: unknown key(s) {', '.join(unknown)}",
                          hint=f"the keys are {', '.join(sorted(_TOML_KEYS))}")

    def need(key: str, kind: type | tuple[type, ...]) -> Any:
        if key not in data:
            raise ExportError(f"{where}: lacks the key {key!r}")
        if not isinstance(data[key], kind) or isinstance(data[key], bool) != (kind is bool):
            raise ExportError(f"{where}: {key} has the wrong type ({data[key]!r})")
        return data[key]

    ros = need("ros_version", int)
    if ros not in (1, 2):
        raise ExportError(f"{where}: ros_version must be 1 or 2, got {ros}")
    cycle = float(need("cycle_s", (int, float)))
    if not 0.0 < cycle <= 1.0:
        raise ExportError(f"{where}: cycle_s must be in (0, 1] s, got {cycle}")
    topic = need("trajectory_topic", str)
    forward = data.get("forward_topic", "") or None
    for key, value in (("trajectory_topic", topic), ("forward_topic", forward)):
        if value is not None and not (isinstance(value, str) and _TOPIC.fullmatch(value)):
            raise ExportError(f"{where}: {key} {value!r} is not an absolute ROS topic name")
    joints = data.get("joints", {})
    if not isinstance(joints, dict) or not all(isinstance(v, str) for v in joints.values()):
        raise ExportError(f"{where}: [joints] must map URDF joint names to driver names")
    return DriverProfile(
        name=str(data.get("name", path.stem)), summary=str(data.get("summary", str(path))),
        ros_version=ros, distro=need("distro", str), controller=need("controller", str),
        trajectory_topic=topic, forward_topic=forward, cycle_s=cycle,
        zero_end_velocity=need("zero_end_velocity", bool),
        joints=tuple((str(k), str(v)) for k, v in joints.items()),
        package=str(data.get("package", "{robot}_hgcli_description")))


def resolve_profile(target: str | None, ros_version: RosVersion) -> DriverProfile:
    """The profile ``target`` names (a built-in name, an old name, or a ``.toml`` path),
    or the default for ``ros_version``; it must be for that ROS version."""
    name = target if target is not None else DEFAULT_PROFILE[ros_version]
    name = OLD_NAMES.get(name, name)
    if name in BUILTIN_PROFILES:
        profile = BUILTIN_PROFILES[name]
    elif name.endswith(".toml"):
        profile = load_profile_file(Path(name))
    else:
        raise ExportError(f"unknown target {target!r}: the targets are "
                          f"{', '.join(BUILTIN_PROFILES)} or a profile .toml file",
                          hint="'hgcli export --list-targets' describes them")
    if profile.ros_version != ros_version:
        raise ExportError(f"target {profile.name} is for ROS {profile.ros_version}, but the "
                          f"format writes ROS {ros_version} messages",
                          hint="rosbag1 takes ROS 1 targets, mcap and rosbag2 ROS 2 ones")
    return profile

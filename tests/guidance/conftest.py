"""Shared fixtures: the KR 5 arc, and a 7-axis arm with a prismatic variant in tmp_path."""

from __future__ import annotations

from pathlib import Path

import pytest

from hgcli.robot import load_robot
from hgcli.robot.model import RobotModel

_LINK = """  <link name="{name}"><collision><geometry><box size="0.08 0.08 {length}"/></geometry>
    <origin xyz="0 0 {half}"/></collision></link>
"""
_JOINT = """  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>
    <origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>
    <limit lower="{lo}" upper="{hi}" velocity="2.0" effort="0"/></joint>
"""


def chain_urdf(path: Path, joints: list[tuple[str, str, str, str]]) -> Path:
    """A serial arm: each entry (type, origin xyz, origin rpy, axis) adds a joint and a
    0.3 m box link; limits ±2.5 rad (±0.3 m for prismatic)."""
    parts = ['<?xml version="1.0"?>\n<robot name="test_arm">\n',
             _LINK.format(name="base_link", length=0.1, half=0.05)]
    for i, (kind, xyz, rpy, axis) in enumerate(joints):
        child = f"link_{i + 1}"
        parts.append(_LINK.format(name=child, length=0.3, half=0.15))
        lo, hi = (-0.3, 0.3) if kind == "prismatic" else (-2.5, 2.5)
        parts.append(_JOINT.format(name=f"j{i + 1}", kind=kind,
                                   parent="base_link" if i == 0 else f"link_{i}",
                                   child=child, xyz=xyz, rpy=rpy, axis=axis, lo=lo, hi=hi))
    parts.append("</robot>\n")
    path.write_text("".join(parts))
    return path


SEVEN_AXIS = [("revolute", "0 0 0.1", "0 0 0", "0 0 1"),
              ("revolute", "0 0 0.3", "0 0 0", "0 1 0"),
              ("revolute", "0 0 0.3", "0 0 0", "0 0 1"),
              ("revolute", "0 0 0.3", "0 0 0", "0 1 0"),
              ("revolute", "0 0 0.3", "0 0 0", "0 0 1"),
              ("revolute", "0 0 0.3", "0 0 0", "0 1 0"),
              ("revolute", "0 0 0.3", "0 0 0", "0 0 1")]


@pytest.fixture(scope="session")
def kr5() -> RobotModel:
    return load_robot("kr5_arc")


@pytest.fixture(scope="session")
def seven_axis(tmp_path_factory: pytest.TempPathFactory) -> RobotModel:
    path = chain_urdf(tmp_path_factory.mktemp("arm7") / "arm7.urdf", SEVEN_AXIS)
    return load_robot(path)


@pytest.fixture(scope="session")
def prismatic_arm(tmp_path_factory: pytest.TempPathFactory) -> RobotModel:
    joints = [("revolute", "0 0 0.1", "0 0 0", "0 0 1"),
              ("prismatic", "0 0 0.3", "0 0 0", "1 0 0"),
              ("revolute", "0 0 0.3", "0 0 0", "0 1 0")]
    path = chain_urdf(tmp_path_factory.mktemp("armp") / "armp.urdf", joints)
    return load_robot(path)

"""Driver profiles: each one's names in every message, trajectories its controller accepts,
and the commands through a simulated controller at its cycle giving the trajectory back."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hgcli.errors import ExportError
from hgcli.io.export import export_session
from hgcli.io.profiles import BUILTIN_PROFILES, resolve_profile
from hgcli.robot import load_robot
from hgcli.session.artifacts import load_trajectory
from tests.io.readback import read_mcap, read_rosbags
from tests.io.scenario import JOINTS, make_session
from tests.io.test_export import run_trajectory_controller

START = 1_765_700_000_000_000_000
FORMAT = {"ros1-rsi": "rosbag1", "ros2-kuka-drivers": "mcap", "ros2-jtc": "mcap"}
DRIVER_JOINTS = {"ros1-rsi": JOINTS, "ros2-kuka-drivers": tuple(f"joint_{i}" for i in range(1, 7)),
                 "ros2-jtc": JOINTS}
FLOAT_EPS = float(np.finfo(np.float32).eps)  # what ros2_controllers compares end velocity to


@pytest.fixture(scope="module")
def exports(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("profiles")
    d = make_session(root)
    out: dict[str, Any] = {"traj": load_trajectory(d)}
    for name, fmt in FORMAT.items():
        suffix = ".bag" if fmt == "rosbag1" else ".mcap"
        path = export_session(d, [fmt], target=name, start_ns=START,  # type: ignore[list-item]
                              out=root / name / f"s{suffix}").results[0].path
        out[name] = read_rosbags(path)[0] if fmt == "rosbag1" else read_mcap(path)[0]
    return out


def jazzy_jtc_rejects(msg: Any, controller_joints: tuple[str, ...],
                      allow_nonzero_end_velocity: bool) -> str | None:
    """Why Jazzy's joint_trajectory_controller (validate_trajectory_msg, at its defaults
    but the one flag) refuses ``msg``, or None. Its documented checks, in its order: every
    controller joint named (partial goals are off by default), names given, points given,
    every name a controller joint, the last point at rest unless allowed, a stamped start
    not in the past (0: start now), time_from_start strictly increasing, positions one per
    joint, velocities and accelerations empty or one per joint, no efforts."""
    names = tuple(msg.joint_names)
    if len(names) != len(controller_joints):
        return "Joints on incoming trajectory don't match the controller joints."
    if not names:
        return "Empty joint names on incoming trajectory."
    if not msg.points:
        return "Empty trajectory received."
    for n in names:
        if n not in controller_joints:
            return f"Incoming joint {n} doesn't match the controller's joints."
    if not allow_nonzero_end_velocity:
        for n, v in zip(names, msg.points[-1].velocities, strict=False):
            if abs(v) > FLOAT_EPS:
                return f"Velocity of last trajectory point of joint {n} is not zero: {v:.15f}"
    if msg.header.stamp.sec or msg.header.stamp.nanosec:
        return "stamped trajectory: would be checked against the controller's clock"
    previous = -1
    for i, p in enumerate(msg.points):
        t = p.time_from_start.sec * 1_000_000_000 + p.time_from_start.nanosec
        if i > 0 and t <= previous:
            return f"Time between points {i - 1} and {i} is not strictly increasing"
        previous = t
        if len(p.positions) != len(names):
            return f"Mismatch between joint_names size and positions at point #{i}."
        for field in ("velocities", "accelerations"):
            if len(getattr(p, field)) not in (0, len(names)):
                return f"Mismatch between joint_names size and {field} at point #{i}."
        if len(p.effort):
            return "Trajectories with effort fields are only supported for effort"
    return None


def _commands(exports: dict[str, Any], name: str) -> list[tuple[int, Any]]:
    msgs = exports[name]
    return msgs[BUILTIN_PROFILES[name].trajectory_topic]  # type: ignore[no-any-return]


@pytest.mark.parametrize("name", list(FORMAT))
def test_names_in_every_message(exports: dict[str, Any], name: str) -> None:
    msgs = exports[name]
    joints = DRIVER_JOINTS[name]
    assert all(tuple(m.name) == joints for _, m in msgs["/joint_states"])
    assert all(tuple(m.joint_names) == joints for _, m in _commands(exports, name))
    urdf = msgs["/robot_description"][0][1].data
    movable = re.findall(r'<joint name="([^"]+)" type="revolute"', urdf)
    assert tuple(movable) == joints
    profile = BUILTIN_PROFILES[name]
    assert (profile.forward_topic in msgs) == (profile.forward_topic is not None)


def test_ros2_jtc_passes_jazzy_defaults(exports: dict[str, Any]) -> None:
    cmds = _commands(exports, "ros2-jtc")
    assert cmds
    for _, msg in cmds:
        assert jazzy_jtc_rejects(msg, JOINTS, allow_nonzero_end_velocity=False) is None


def test_kuka_drivers_allow_what_jazzy_defaults_refuse(exports: dict[str, Any]) -> None:
    """kuka_drivers' own controller config allows a moving end, so its profile keeps the
    true end velocity; the validator refuses those at Jazzy's defaults (it can fail)."""
    joints = DRIVER_JOINTS["ros2-kuka-drivers"]
    cmds = _commands(exports, "ros2-kuka-drivers")
    assert all(jazzy_jtc_rejects(m, joints, True) is None for _, m in cmds)
    refused = [jazzy_jtc_rejects(m, joints, False) for _, m in cmds]
    assert sum(r is not None and "not zero" in r for r in refused) >= len(cmds) // 2
    assert jazzy_jtc_rejects(cmds[0][1], JOINTS, True) is not None  # URDF names: refused


@pytest.mark.parametrize("name", list(FORMAT))
def test_round_trip_at_the_profile_cycle(exports: dict[str, Any], name: str) -> None:
    """A position controller at the profile's cycle (quintic between points, the robot's
    speed and range limits) gives the trajectory back within 1e-6 rad."""
    traj = exports["traj"]
    robot = load_robot("kr5_arc")
    cycle_ns = round(BUILTIN_PROFILES[name].cycle_s * 1e9)
    t = traj.t_ns + START
    ticks, q = run_trajectory_controller(_commands(exports, name), int(t[0]), int(t[-1]),
                                         cycle_ns, robot.lower, robot.upper,
                                         robot.max_velocity)
    idx = np.searchsorted(t, ticks)
    np.testing.assert_array_equal(t[idx], ticks)
    assert np.max(np.abs(q - traj.position[idx])) < 1e-6


def test_user_profile_from_toml(tmp_path: Path) -> None:
    d = make_session(tmp_path)
    prof = tmp_path / "mine.toml"
    joints = "\n".join(f'{j} = "axis_{i}"' for i, j in enumerate(JOINTS, 1))
    prof.write_text('name = "mine"\nros_version = 2\ndistro = "jazzy"\ncontroller = "arm"\n'
                    'trajectory_topic = "/arm/joint_trajectory"\ncycle_s = 0.012\n'
                    'zero_end_velocity = true\npackage = "my_cell"\n[joints]\n' + joints + "\n")
    rep = export_session(d, ["mcap"], target=str(prof), start_ns=START)
    res = rep.results[0]
    assert res.target == "mine" and res.package is not None and res.package.name == "my_cell"
    assert rep.safety.cycle_s == 0.012
    msgs, _ = read_mcap(res.path)
    cmds = msgs["/arm/joint_trajectory"]
    axes = tuple(f"axis_{i}" for i in range(1, 7))
    assert all(jazzy_jtc_rejects(m, axes, False) is None for _, m in cmds)
    assert "/forward_position_controller/commands" not in msgs


@pytest.mark.parametrize(("text", "match"), [
    ("ros_version = 3", "ros_version must be 1 or 2"),
    ('colour = "red"', "unknown key"),
    ("ros_version = 2", "lacks the key 'cycle_s'"),
])
def test_bad_profiles(tmp_path: Path, text: str, match: str) -> None:
    prof = tmp_path / "bad.toml"
    prof.write_text(text + "\n")
    with pytest.raises(ExportError, match=match):
        resolve_profile(str(prof), 2)


def test_old_target_name_still_works() -> None:
    assert resolve_profile("ros2-rsi", 2).name == "ros2-jtc"


def test_a_robot_from_a_ros_package_keeps_its_uris(tmp_path: Path) -> None:
    """Meshes given as package:// stay the user's; only relative ones are packaged."""
    import shutil

    from hgcli.io.description import build_description

    shipped = load_robot("kr5_arc")
    pkg = tmp_path / "my_kr5"
    shutil.copytree(shipped.urdf_path.parent / "meshes", pkg / "meshes")
    (pkg / "package.xml").write_text("<package><name>my_kr5</name></package>")
    text = shipped.urdf_path.read_text().replace('filename="meshes/visual/',
                                                 'filename="package://my_kr5/meshes/visual/')
    (pkg / "kr5.urdf").write_text(text)
    robot = load_robot(pkg / "kr5.urdf", package_paths=[tmp_path])
    desc = build_description(robot, {}, "exported")
    uris = re.findall(r'filename="([^"]+)"', desc.urdf)
    assert {u.split("/meshes/")[0] for u in uris} == {"package://my_kr5",
                                                       "package://exported"}
    assert all("/visual/" in u for u in uris if u.startswith("package://my_kr5"))
    assert sorted(desc.meshes) == sorted(f"meshes/collision/{p.name}" for p in
                                         (pkg / "meshes" / "collision").iterdir())

"""Export: bags read back with the libraries' own readers, replayed through a controller."""

from __future__ import annotations

import errno
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hgcli.errors import ExportError, HgcliError
from hgcli.frames import matrix_to_quat_xyzw
from hgcli.io import messages as msgs_mod
from hgcli.io.export import check_trajectory, export_session, parse_start_time
from hgcli.robot import load_robot
from hgcli.session.artifacts import load_trajectory
from tests.io.readback import read_mcap, read_rosbags
from tests.io.scenario import BASE2WORLD, JOINTS, make_session, make_trajectory

START = 1_765_700_000_123_456_789  # an arbitrary --start-time, ns
FORWARD = "/forward_position_controller/commands"


def test_recorded_command_stamps(tmp_path: Path) -> None:
    """commands_on_receipt = false: header stamps are the recording's time, and the
    trajectory still replays through the controller."""
    from hgcli.io.config import ExportConfig

    d = make_session(tmp_path)
    cfg = ExportConfig(commands_on_receipt=False)
    path = export_session(d, ["mcap"], start_ns=START, cfg=cfg).results[0].path
    msgs, _ = read_mcap(path)
    cmds = msgs["/joint_trajectory_controller/joint_trajectory"]
    assert [_stamp(m) for _, m in cmds] == [t for t, _ in cmds]
    traj = load_trajectory(d)
    robot = load_robot("kr5_arc")
    _ticks, q = run_trajectory_controller(cmds, int(traj.t_ns[0] + START),
                                         int(traj.t_ns[-1] + START), 4_000_000, robot.lower,
                                         robot.upper, robot.max_velocity)
    assert np.max(np.abs(q - traj.position)) < 1e-6


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = make_session(tmp_path_factory.mktemp("export"))
    report = export_session(d, ["mcap", "rosbag2", "rosbag1"], start_ns=START)
    paths = {r.format: r.path for r in report.results}
    return {"dir": d, "report": report, "traj": load_trajectory(d),
            "mcap": read_mcap(paths["mcap"]), "rosbag2": read_rosbags(paths["rosbag2"]),
            "rosbag1": read_rosbags(paths["rosbag1"])}


def _stamp(msg: Any) -> int:
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


EXPECTED_TYPES = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/robot_description": "std_msgs/msg/String",
    "/spatial_mesh/points": "sensor_msgs/msg/PointCloud2",
    "/hands/markers": "visualization_msgs/msg/MarkerArray",
}


@pytest.mark.parametrize("fmt", ["mcap", "rosbag2", "rosbag1"])
def test_topics_types_counts(exported: dict[str, Any], fmt: str) -> None:
    msgs, conns = exported[fmt]
    traj = exported["traj"]
    command = ("/position_trajectory_controller/command" if fmt == "rosbag1"
               else "/joint_trajectory_controller/joint_trajectory")
    # kuka_rsi_hw_interface has no forward position controller; ros2-jtc's docs set one up
    forward = {} if fmt == "rosbag1" else {FORWARD: "std_msgs/msg/Float64MultiArray"}
    assert set(msgs) == {*EXPECTED_TYPES, command, *forward}
    types = ({t: c[0] for t, c in conns.items()} if fmt == "mcap"
             else {t: c.msgtype for t, c in conns.items()})
    assert types == {**EXPECTED_TYPES, command: "trajectory_msgs/msg/JointTrajectory",
                     **forward}
    m = len(traj.t_ns)
    assert len(msgs["/joint_states"]) == m
    if forward:
        assert len(msgs[FORWARD]) == m
    assert len(msgs[command]) == -(-m // 25)  # every 0.1 s at 250 Hz
    assert len(msgs["/tf"]) == 101  # 50 Hz over 2 s, first and last included
    assert len(msgs["/hands/markers"]) == 60  # the session's 30 Hz hand frames
    for latched in ("/tf_static", "/robot_description", "/spatial_mesh/points"):
        assert len(msgs[latched]) == 1


@pytest.mark.parametrize("fmt", ["mcap", "rosbag2", "rosbag1"])
def test_joint_states_values_and_times(exported: dict[str, Any], fmt: str) -> None:
    msgs, _ = exported[fmt]
    traj = exported["traj"]
    js = msgs["/joint_states"]
    log_t = np.array([t for t, _ in js])
    np.testing.assert_array_equal(log_t, traj.t_ns + START)
    np.testing.assert_array_equal([_stamp(m) for _, m in js], traj.t_ns + START)
    assert all(tuple(m.name) == JOINTS for _, m in js)
    np.testing.assert_array_equal(np.array([m.position for _, m in js]), traj.position)
    np.testing.assert_array_equal(np.array([m.velocity for _, m in js]), traj.velocity)
    if fmt != "rosbag1":
        fwd = np.array([m.data for _, m in msgs[FORWARD]])
        np.testing.assert_array_equal(fwd, traj.position)


@pytest.mark.parametrize("fmt", ["mcap", "rosbag1"])
def test_tf_matches_forward_kinematics(exported: dict[str, Any], fmt: str) -> None:
    """world → base_link from the registration, the links from FK: composing the bag's
    transforms gives the tool pose FK gives."""
    from hgcli.frames import pose_to_transform

    msgs, _ = exported[fmt]
    robot = load_robot("kr5_arc")
    traj = exported["traj"]

    def mat(tr: Any) -> np.ndarray:
        t, r = tr.transform.translation, tr.transform.rotation
        return pose_to_transform([t.x, t.y, t.z], [r.x, r.y, r.z, r.w])

    static = {(tr.header.frame_id, tr.child_frame_id): mat(tr)
              for tr in msgs["/tf_static"][0][1].transforms}
    np.testing.assert_allclose(static[("world", "base_link")], BASE2WORLD, atol=1e-12)
    stamp, tf = msgs["/tf"][37]
    k = int(np.flatnonzero(traj.t_ns + START == stamp)[0])
    chain = {tr.child_frame_id: (tr.header.frame_id, mat(tr)) for tr in tf.transforms}
    chain.update({c: (p, m) for (p, c), m in static.items()})
    pose, link = np.eye(4), "tool0"
    while link != "world":
        parent, m = chain[link]
        pose = m @ pose
        link = parent
    np.testing.assert_allclose(pose, BASE2WORLD @ robot.fk(traj.position[k]), atol=1e-9)


def test_robot_description_and_clouds(exported: dict[str, Any]) -> None:
    """The description is the robot's, its meshes in the package beside the bag: loaded
    back through that package it is the same robot, mesh for mesh."""
    msgs, _ = exported["rosbag2"]
    urdf = msgs["/robot_description"][0][1].data
    uris = re.findall(r'filename="([^"]+)"', urdf)
    assert uris and all(u.startswith("package://kuka_kr5_arc_hgcli_description/meshes/")
                        for u in uris)
    package = exported["report"].results[1].package
    assert (package / "urdf" / "kuka_kr5_arc.urdf").read_text() == urdf
    shipped = load_robot("kr5_arc")
    again = load_robot(package / "urdf" / "kuka_kr5_arc.urdf",
                       package_paths=[package.parent])
    assert again.joint_names == shipped.joint_names
    np.testing.assert_allclose(again.fk(traj_q := exported["traj"].position[100]),
                               shipped.fk(traj_q))
    for link, geoms in shipped.visuals.items():
        for g, h in zip(geoms, again.visuals[link], strict=True):
            assert g.path is not None and h.path is not None
            assert h.path.read_bytes() == g.path.read_bytes()
    cloud = msgs["/spatial_mesh/points"][0][1]
    from hgcli.session.store import load_session

    verts = load_session(exported["dir"]).mesh.vertices
    pts = np.frombuffer(bytes(cloud.data), "<f4").reshape(-1, 3)
    assert (cloud.width, cloud.point_step, cloud.header.frame_id) == (len(verts), 12, "world")
    np.testing.assert_allclose(pts, verts, atol=1e-6)


def test_hand_markers(exported: dict[str, Any]) -> None:
    from hgcli.session.store import load_session

    hands = load_session(exported["dir"]).hands
    msgs, _ = exported["mcap"]
    stamps = [t for t, _ in msgs["/hands/markers"]]
    np.testing.assert_array_equal(stamps, hands.t_ns + START)
    frame = 6  # the right hand is lost in frames 5-8 (tests/session/factory.py)
    arr = msgs["/hands/markers"][frame][1]
    left_joints, right_joints = arr.markers[0], arr.markers[3]
    got = np.array([[p.x, p.y, p.z] for p in left_joints.points])
    np.testing.assert_allclose(got, hands.position[frame, 0], atol=1e-6)
    expected = (msgs_mod.MARKER_ADD, msgs_mod.MARKER_DELETE)
    assert (left_joints.action, right_joints.action) == expected
    bones = np.array([[p.x, p.y, p.z] for p in arr.markers[1].points]).reshape(-1, 2, 3)
    assert bones.shape == (25, 2, 3)
    # every bone joins two joints of the hand, and the palm marker sits on the palm
    np.testing.assert_allclose(bones[0, 1], hands.position[frame, 0, 0], atol=1e-6)
    ctrl = arr.markers[2].pose.position
    np.testing.assert_allclose([ctrl.x, ctrl.y, ctrl.z], hands.position[frame, 0, 0],
                               atol=1e-6)


def test_latched_topics_offer_transient_local(exported: dict[str, Any]) -> None:
    _, mcap_channels = exported["mcap"]
    qos = mcap_channels["/robot_description"][1].metadata["offered_qos_profiles"]
    assert "durability: 1" in qos  # TRANSIENT_LOCAL
    assert "durability: 2" in mcap_channels["/joint_states"][1].metadata[
        "offered_qos_profiles"]
    _, conns2 = exported["rosbag2"]
    from rosbags.interfaces import QosDurability

    prof = conns2["/tf_static"].ext.offered_qos_profiles[0]
    assert prof.durability == QosDurability.TRANSIENT_LOCAL
    _, conns1 = exported["rosbag1"]
    assert conns1["/robot_description"].ext.latching == 1
    assert not conns1["/joint_states"].ext.latching


# ---- the commands through a simulated position controller ----------------------------------
def _quintic(p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, p1: np.ndarray,
             v1: np.ndarray, a1: np.ndarray, T: float, s: float) -> np.ndarray:
    """Position at s in [0, T] of the quintic through both ends' p, v, a (as ros_control)."""
    c0, c1, c2 = p0, v0, a0 / 2
    h = p1 - p0 - v0 * T - a0 * T**2 / 2
    hv = v1 - v0 - a0 * T
    ha = a1 - a0
    c3 = (20 * h - 8 * hv * T + ha * T**2) / (2 * T**3)
    c4 = (-30 * h + 14 * hv * T - 2 * ha * T**2) / (2 * T**4)
    c5 = (12 * h - 6 * hv * T + ha * T**2) / (2 * T**5)
    return c0 + c1 * s + c2 * s**2 + c3 * s**3 + c4 * s**4 + c5 * s**5


def run_trajectory_controller(commands: list[tuple[int, Any]], t0: int, t1: int,
                              cycle_ns: int, lower: np.ndarray, upper: np.ndarray,
                              vmax: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A JointTrajectoryController at ``cycle_ns``: each tick samples the newest trajectory
    (quintic between points), then the joint moves there, limited in speed and range.
    A trajectory stamped 0 starts when it is received (its log time in the bag), as in
    ros_control."""
    msgs = sorted(((_stamp(m) or log_t, m) for log_t, m in commands), key=lambda x: x[0])
    starts = np.array([s for s, _ in msgs])
    ticks = np.arange(t0, t1 + 1, cycle_ns)
    q = np.array(msgs[0][1].points[0].positions, float)
    out = []
    for tick in ticks:
        stamp, msg = msgs[int(np.searchsorted(starts, tick, side="right")) - 1]
        pts = msg.points
        rel = np.array([p.time_from_start.sec * 1e9 + p.time_from_start.nanosec
                        for p in pts]) + stamp
        k = int(np.searchsorted(rel, tick, side="right")) - 1
        if k >= len(pts) - 1:
            target = np.array(pts[-1].positions, float)
        else:
            a, b = pts[k], pts[k + 1]
            target = _quintic(*(np.array(x, float) for x in (
                a.positions, a.velocities, a.accelerations, b.positions, b.velocities,
                b.accelerations)), (rel[k + 1] - rel[k]) / 1e9, (tick - rel[k]) / 1e9)
        step = np.clip(target - q, -vmax * cycle_ns / 1e9, vmax * cycle_ns / 1e9)
        q = np.clip(q + step, lower, upper)
        out.append(q.copy())
    return ticks, np.array(out)


@pytest.mark.parametrize("fmt", ["mcap", "rosbag2", "rosbag1"])
@pytest.mark.parametrize("cycle_ms", [4, 12])
def test_commands_reproduce_trajectory_through_controller(exported: dict[str, Any], fmt: str,
                                                          cycle_ms: int) -> None:
    msgs, _ = exported[fmt]
    traj = exported["traj"]
    robot = load_robot("kr5_arc")
    topic = next(t for t in msgs if "trajectory" in t)
    t = traj.t_ns + START
    assert all(_stamp(m) == 0 for _, m in msgs[topic])  # start on receipt (the default)
    ticks, q = run_trajectory_controller(msgs[topic], int(t[0]), int(t[-1]),
                                         cycle_ms * 1_000_000, robot.lower, robot.upper,
                                         robot.max_velocity)
    idx = np.searchsorted(t, ticks)
    np.testing.assert_array_equal(t[idx], ticks)
    assert np.max(np.abs(q - traj.position[idx])) < 1e-6


def test_forward_commands_through_position_controller(exported: dict[str, Any]) -> None:
    """A forward position controller at 4 ms applies the newest command each cycle."""
    msgs, _ = exported["mcap"]
    traj = exported["traj"]
    robot = load_robot("kr5_arc")
    cmds = msgs[FORWARD]
    times = np.array([t for t, _ in cmds])
    data = np.array([m.data for _, m in cmds])
    q = data[0].copy()
    ticks = np.arange(times[0], times[-1] + 1, 4_000_000)
    got = []
    for tick in ticks:
        target = data[np.searchsorted(times, tick, side="right") - 1]
        q = np.clip(q + np.clip(target - q, -robot.max_velocity * 0.004,
                                robot.max_velocity * 0.004), robot.lower, robot.upper)
        got.append(q.copy())
    assert np.max(np.abs(np.array(got) - traj.position)) < 1e-6


# ---- column-wise serialization is the typestore's own, byte for byte -----------------------
@pytest.mark.parametrize("ros", [1, 2])
def test_columnar_bytes_equal_typestore(ros: msgs_mod.RosVersion) -> None:
    f = msgs_mod.MessageFactory(ros)
    rng = np.random.default_rng(3)
    t = np.sort(rng.integers(0, 2**40, 20))
    pos, vel = rng.normal(size=(20, 6)), rng.normal(size=(20, 6))
    stream = msgs_mod.joint_states(f, JOINTS, t, pos, vel)
    for i in (0, 7, 19):
        sec, nsec = divmod(int(t[i]), 1_000_000_000)
        header = f.default("std_msgs/msg/Header",
                           stamp=f.default("builtin_interfaces/msg/Time", sec=sec, nanosec=nsec))
        if ros == 1:
            header = f.ts.types["std_msgs/msg/Header"](seq=i, stamp=header.stamp, frame_id="")
        msg = f.default("sensor_msgs/msg/JointState", header=header, name=list(JOINTS),
                        position=pos[i], velocity=vel[i])
        assert stream.payloads[i] == f.serialize(msg)
    frames = np.tile(np.eye(4), (20, 6, 1, 1))
    frames[..., :3, 3] = rng.normal(size=(20, 6, 3))
    tf = msgs_mod.moving_tf(f, [("a", "b")] * 6, t, frames)
    decode = f.ts.deserialize_ros1 if ros == 1 else f.ts.deserialize_cdr
    msg = decode(tf.payloads[4], "tf2_msgs/msg/TFMessage")
    assert [x.transform.translation.y for x in msg.transforms] == list(frames[4, :, 1, 3])


# ---- the safety check -------------------------------------------------------------------------
def test_check_passes_known_motion_and_flags_fast_one() -> None:
    robot = load_robot("kr5_arc")
    ok = check_trajectory(make_trajectory(), robot, 0.004)
    assert ok.ok and 0.0 < ok.peak_ratio["velocity"] < 1.0
    fast = check_trajectory(make_trajectory(scale=6.0), robot, 0.004)
    kinds = {(v.kind, v.joint) for v in fast.violations}
    # x6: joint_a4 peaks at 0.5 rad * 12 rad/s = 6 rad/s > 5.99; joint_a6 at 0.8 * 15 = 12
    # rad/s < 12.58; accelerations grow 36-fold: joint_a1 0.3 * 36 = 10.8 > 5.38 rad/s²
    assert ("velocity", "joint_a4") in kinds and ("acceleration", "joint_a1") in kinds
    assert ("velocity", "joint_a6") not in kinds


def test_sampling_that_misses_the_cycle_is_refused() -> None:
    """5 ms commands on a 4 ms controller arrive as uneven steps: acceleration spikes."""
    robot = load_robot("kr5_arc")
    report = check_trajectory(make_trajectory(rate_hz=200.0), robot, 0.004)
    assert not report.ok
    assert {v.kind for v in report.violations} == {"acceleration"}
    assert check_trajectory(make_trajectory(rate_hz=250.0), robot, 0.012).ok


def test_out_of_range_position_is_a_violation() -> None:
    from dataclasses import replace

    robot = load_robot("kr5_arc")
    traj = make_trajectory()
    pos = traj.position.copy()
    pos[100:, 2] = robot.upper[2] + 0.01  # a step past joint_a3's range
    report = check_trajectory(replace(traj, position=pos), robot, 0.004)
    assert ("position", "joint_a3") in {(v.kind, v.joint) for v in report.violations}


def test_export_refuses_unless_forced(tmp_path: Path) -> None:
    d = make_session(tmp_path, scale=6.0)
    with pytest.raises(ExportError, match="breaks the robot's limits"):
        export_session(d, ["mcap"])
    assert not (d / "exports").exists() or not any((d / "exports").iterdir())
    report = export_session(d, ["mcap"], force=True)
    assert report.forced and report.results[0].path.is_file()


def test_parse_start_time() -> None:
    assert parse_start_time("1700000000000000001") == 1700000000000000001
    assert parse_start_time("1970-01-01T00:00:01Z") == 1_000_000_000
    import calendar

    utc = calendar.timegm((2026, 12, 14, 8, 30, 0)) * 1_000_000_000 + 500_000_000
    assert parse_start_time("2026-12-14T09:30:00.5+01:00") == utc
    assert parse_start_time("2026-12-14T08:30:00.5") == utc
    with pytest.raises(ExportError, match="ISO 8601"):
        parse_start_time("yesterday")


def test_enospc_is_reported(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A disk that fills up mid-write: one clear error and no file left behind."""
    from mcap.writer import Writer

    d = make_session(tmp_path)
    calls = {"n": 0}
    original = Writer.add_message

    def full(self: Any, *args: Any, **kwargs: Any) -> None:
        calls["n"] += 1
        if calls["n"] > 300:
            raise OSError(errno.ENOSPC, "No space left on device")
        original(self, *args, **kwargs)

    monkeypatch.setattr(Writer, "add_message", full)
    with pytest.raises(HgcliError, match="No space left on device"):
        export_session(d, ["mcap"])
    assert list((d / "exports").iterdir()) == []


def test_export_parallel_writes_every_format(tmp_path: Path) -> None:
    """One process per ROS version, into a chosen folder: the same outputs."""
    from hgcli.io.export import export_parallel

    d = make_session(tmp_path)
    report = export_parallel(d, ["mcap", "rosbag2", "rosbag1"], 2, out=tmp_path / "o")
    assert [r.format for r in report.results] == ["mcap", "rosbag2", "rosbag1"]
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["s.bag", "s.mcap",
                                                                 "s_rosbag2", "share"]
    msgs, _ = read_rosbags(tmp_path / "o" / "s.bag")
    assert len(msgs["/joint_states"]) == len(load_trajectory(d).t_ns)


@settings(max_examples=25, deadline=None)
@given(ros=st.sampled_from([1, 2]), n=st.integers(1, 9), m=st.integers(1, 6),
       seed=st.integers(0, 2**32 - 1), frame=st.text(max_size=7))
def test_columnar_is_the_typestore_property(ros: int, n: int, m: int, seed: int,
                                            frame: str) -> None:
    """Any joint count, any values and stamps, any frame name: each column-wise message is
    byte for byte what the typestore writes for it (property)."""
    f = msgs_mod.MessageFactory(ros)  # type: ignore[arg-type]
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, 2**31 * 1_000_000_000, m))  # ROS time: 32-bit seconds
    names = [f"j{i}" for i in range(n)]
    pos, vel = rng.normal(size=(m, n)) * 1e3, rng.normal(size=(m, n))
    stream = msgs_mod.joint_states(f, names, t, pos, vel)
    frames = np.tile(np.eye(4), (m, 2, 1, 1))
    frames[..., :3, 3] = rng.normal(size=(m, 2, 3))
    tf = msgs_mod.moving_tf(f, [(frame, "a"), ("a", frame + "b")], t, frames)
    quat = matrix_to_quat_xyzw(frames[..., :3, :3])
    for i in range(m):
        sec, nsec = divmod(int(t[i]), 1_000_000_000)
        stamp = f.default("builtin_interfaces/msg/Time", sec=sec, nanosec=nsec)
        header = f.default("std_msgs/msg/Header", stamp=stamp)
        if ros == 1:
            header = f.ts.types["std_msgs/msg/Header"](seq=i, stamp=stamp, frame_id="")
        js = f.default("sensor_msgs/msg/JointState", header=header, name=names,
                       position=pos[i], velocity=vel[i])
        assert stream.payloads[i] == f.serialize(js)
        transforms = []
        for k, (parent, child) in enumerate([(frame, "a"), ("a", frame + "b")]):
            x, y, z = frames[i, k, :3, 3]
            qx, qy, qz, qw = quat[i, k]
            transforms.append(f.default(
                "geometry_msgs/msg/TransformStamped",
                header=f.default("std_msgs/msg/Header", stamp=stamp, frame_id=parent),
                child_frame_id=child,
                transform=f.default(
                    "geometry_msgs/msg/Transform",
                    translation=f.default("geometry_msgs/msg/Vector3", x=x, y=y, z=z),
                    rotation=f.default("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz,
                                       w=qw))))
        msg = f.default("tf2_msgs/msg/TFMessage", transforms=transforms)
        assert tf.payloads[i] == f.serialize(msg)


def test_times_beyond_ros_time_are_refused(tmp_path: Path) -> None:
    d = make_session(tmp_path)
    with pytest.raises(ExportError, match="2038"):
        export_session(d, ["rosbag1"], start_ns=2**31 * 1_000_000_000)
    assert _leftovers_none(d)


def _leftovers_none(d: Path) -> bool:
    return not (d / "exports").exists() or not any((d / "exports").iterdir())

"""ROS messages of an exported session, serialized for ROS 2 (CDR) or ROS 1.

The message types come from rosbags' typestores (ROS 2 Humble, ROS 1 Noetic). High-rate
topics (joint states, commands, /tf, hand markers) are serialized column-wise from numpy
arrays (:mod:`hgcli.io.columnar`); single messages (URDF, clouds, /tf_static) go through
the typestore one by one. Writers (:mod:`hgcli.io.mcap_export`,
:mod:`hgcli.io.rosbag_export`) only store what this module returns.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64, I64
from hgcli.errors import ExportError
from hgcli.frames import matrix_to_quat_xyzw
from hgcli.io.columnar import ColumnPacker, FieldPath, rows_to_bytes
from hgcli.io.skeleton import BONE_INDEX

RosVersion = Literal[1, 2]

JOINT_STATES = "/joint_states"
MEASURED_JOINT_STATES = "/measured/joint_states"
TF, TF_STATIC = "/tf", "/tf_static"
ROBOT_DESCRIPTION = "/robot_description"
SPATIAL_MESH_CLOUD = "/spatial_mesh/points"
CLEANED_CLOUD = "/registration/cleaned_cloud"
HAND_MARKERS = "/hands/markers"
WORLD = "world"

_NUMPY_OF = {
    "bool": "bool", "byte": "u1", "char": "u1", "uint8": "u1", "int8": "i1",
    "uint16": "<u2", "int16": "<i2", "uint32": "<u4", "int32": "<i4",
    "uint64": "<u8", "int64": "<i8", "float32": "<f4", "float64": "<f8",
}


@dataclass(frozen=True)
class Stream:
    """One topic's messages: log times (M,) int64 ns and the serialized payloads."""

    topic: str
    msgtype: str
    latched: bool
    t_ns: I64
    payloads: list[bytes]

    def __len__(self) -> int:
        return len(self.payloads)


@dataclass(frozen=True)
class ExportScene:
    """What goes into a bag, already in ROS terms and on the export clock.

    t_ns (M,) absolute int64 ns; position, velocity, acceleration (M, n); moving_tf names
    (parent, child) per moving joint and moving_transforms (T, K, 4, 4) child2parent at
    tf_t_ns (T,) (/tf may run slower than the commands);
    static_tf (parent, child, child2parent 4x4); clouds (topic, points (P, 3)); hands:
    hand_t_ns (H,), hand_positions (H, 2, 26, 3) float, hand_tracked (H, 2) bool,
    control_points (H, 2, 3) the point of each hand that drives guidance; measured_t_ns
    (R,) and measured_position (R, n) the joints a robot reported (empty: none). Commands are
    chunked into JointTrajectory messages of ``chunk`` samples each holding the next
    ``horizon`` samples, stamped 0 (start on receipt) when ``commands_on_receipt``.
    """

    joint_names: tuple[str, ...]
    t_ns: I64
    position: F64
    velocity: F64
    acceleration: F64
    moving_tf: tuple[tuple[str, str], ...]
    moving_transforms: F64
    tf_t_ns: I64
    static_tf: tuple[tuple[str, str, F64], ...]
    urdf: str
    clouds: tuple[tuple[str, F64], ...] = ()
    hand_t_ns: I64 = field(default_factory=lambda: np.zeros(0, np.int64))
    hand_positions: F64 = field(default_factory=lambda: np.zeros((0, 2, 26, 3)))
    hand_tracked: NDArray[np.bool_] = field(default_factory=lambda: np.zeros((0, 2), bool))
    control_points: F64 = field(default_factory=lambda: np.zeros((0, 2, 3)))
    measured_t_ns: I64 = field(default_factory=lambda: np.zeros(0, np.int64))
    measured_position: F64 = field(default_factory=lambda: np.zeros((0, 0)))
    chunk: int = 25
    horizon: int = 50
    commands_on_receipt: bool = True


class MessageFactory:
    """Message classes, templates and serializers of one ROS version."""

    def __init__(self, ros_version: RosVersion) -> None:
        self.ros_version = ros_version
        self.ts = _typestore(ros_version)

    def serialize(self, msg: Any) -> bytes:
        if self.ros_version == 1:
            return bytes(self.ts.serialize_ros1(msg, msg.__msgtype__))
        return bytes(self.ts.serialize_cdr(msg, msg.__msgtype__))

    def msgdef(self, msgtype: str) -> tuple[str, str]:
        """The message definition text and its hash (md5 for ROS 1, RIHS01 for ROS 2)."""
        text, digest = self.ts.generate_msgdef(msgtype, ros_version=self.ros_version)
        if self.ros_version == 2:
            digest = self.ts.hash_rihs01(msgtype)
        return str(text), str(digest)

    def default(self, typename: str, **values: Any) -> Any:
        """A message with every field zero / empty, then ``values`` set."""
        _, fields = self.ts.fielddefs[typename]
        kwargs = {name: self._default_field(desc) for name, desc in fields}
        kwargs.update(values)
        return self.ts.types[typename](**kwargs)

    def _default_field(self, desc: tuple[Any, Any]) -> Any:
        kind, detail = desc
        kind = int(kind)
        if kind == 1:  # BASE
            name = detail[0]
            if name == "string":
                return ""
            if name == "bool":
                return False
            return 0.0 if name.startswith("float") else 0
        if kind == 2:  # NAME: a nested message
            return self.default(detail)
        sub, length = detail
        if int(sub[0]) == 1 and sub[1][0] in _NUMPY_OF and sub[1][0] != "bool":
            return np.zeros(length if kind == 3 else 0, np.dtype(_NUMPY_OF[sub[1][0]]))
        if kind == 3:  # fixed ARRAY of something else
            return [self._default_field(sub) for _ in range(length)]
        return []

    def stamp(self, t_ns: int) -> Any:
        sec, nsec = _sec_nsec(np.array([t_ns], np.int64))
        return self.default("builtin_interfaces/msg/Time", sec=int(sec[0]), nanosec=int(nsec[0]))

    def header(self, t_ns: int, frame_id: str = "") -> Any:
        return self.default("std_msgs/msg/Header", stamp=self.stamp(t_ns), frame_id=frame_id)

    def packer(self, template: Any, paths: Sequence[FieldPath]) -> ColumnPacker:
        return ColumnPacker(self.serialize, template, paths, _int_widths(self.ros_version))


@lru_cache(maxsize=2)
def _typestore(ros_version: RosVersion) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.fielddefs:
        # rosbags' Noetic store lacks tf2_msgs; its one message is this (tf2_msgs/TFMessage).
        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                       "tf2_msgs/msg/TFMessage"))
    return ts


_COLUMN_TYPES = ("sensor_msgs/msg/JointState", "std_msgs/msg/Float64MultiArray",
                 "trajectory_msgs/msg/JointTrajectory", "tf2_msgs/msg/TFMessage",
                 "visualization_msgs/msg/MarkerArray")


@lru_cache(maxsize=2)
def _int_widths(ros_version: RosVersion) -> dict[str, str]:
    """Integer field name -> little-endian numpy dtype, over the column-serialized types."""
    ts = _typestore(ros_version)
    out: dict[str, str] = {}
    seen: set[str] = set()
    todo = list(_COLUMN_TYPES)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        for fname, (kind, detail) in ts.fielddefs[name][1]:
            k = int(kind)
            if k == 2:
                todo.append(detail)
            elif k in (3, 4) and int(detail[0][0]) == 2:
                todo.append(detail[0][1])
            elif k == 1 and detail[0] in _NUMPY_OF and detail[0][0] in "ibuc":
                width = _NUMPY_OF[detail[0]]
                if out.setdefault(fname, width) != width:
                    raise ExportError(f"field {fname!r} has two integer widths in the "
                                      "typestore; cannot serialize column-wise")
    return out


def _sec_nsec(t_ns: I64) -> tuple[I64, I64]:
    if t_ns.size and int(t_ns.min()) < 0:
        raise ExportError("a message time is before 1970 (negative)",
                          hint="pass a later --start-time")
    sec, nsec = np.divmod(t_ns.astype(np.int64), 1_000_000_000)
    if sec.size and int(sec.max()) > 2**31 - 1:
        raise ExportError("a message time is after 2038-01-19 03:14:07 UTC, beyond ROS "
                          "time's 32-bit seconds", hint="pass an earlier --start-time")
    return sec, nsec


def _stream(topic: str, t_ns: I64, rows: NDArray[np.uint8], msgtype: str,
            latched: bool = False) -> Stream:
    return Stream(topic, msgtype, latched, np.asarray(t_ns, np.int64), rows_to_bytes(rows))


def time_order(streams: Sequence[Stream]) -> tuple[I64, I64, I64]:
    """Stream index, message index and time of every message, sorted by time (stable)."""
    t = np.concatenate([s.t_ns for s in streams]) if streams else np.zeros(0, np.int64)
    which = np.concatenate([np.full(len(s), i) for i, s in enumerate(streams)])
    index = np.concatenate([np.arange(len(s)) for s in streams])
    order = np.argsort(t, kind="stable")
    return which[order], index[order], t[order]


# ---- the streams ---------------------------------------------------------------------------
def joint_states(f: MessageFactory, names: Sequence[str], t_ns: I64, position: F64,
                 velocity: F64 | None, topic: str = JOINT_STATES) -> Stream:
    """sensor_msgs/JointState per sample (effort left empty, and velocity when None)."""
    n = len(names)
    tpl = f.default("sensor_msgs/msg/JointState", header=f.header(0), name=list(names),
                    position=np.zeros(n), velocity=np.zeros(n if velocity is not None else 0))
    paths: list[FieldPath] = [("header", "stamp", "sec"), ("header", "stamp", "nanosec"),
                              ("position",)]
    sec, nsec = _sec_nsec(t_ns)
    cols: list[NDArray[Any]] = [sec, nsec, position]
    if velocity is not None:
        paths.append(("velocity",))
        cols.append(velocity)
    if f.ros_version == 1:
        paths.append(("header", "seq"))
        cols.append(np.arange(len(t_ns)))
    rows = f.packer(tpl, paths).pack(cols)
    return _stream(topic, t_ns, rows, "sensor_msgs/msg/JointState")


def forward_commands(f: MessageFactory, topic: str, t_ns: I64, position: F64) -> Stream:
    """std_msgs/Float64MultiArray per sample: a forward position controller's input."""
    tpl = f.default("std_msgs/msg/Float64MultiArray", data=np.zeros(position.shape[1]))
    rows = f.packer(tpl, [("data",)]).pack([position])
    return _stream(topic, t_ns, rows, "std_msgs/msg/Float64MultiArray")


def trajectory_commands(f: MessageFactory, topic: str, names: Sequence[str], t_ns: I64,
                        position: F64, velocity: F64, acceleration: F64, chunk: int,
                        horizon: int, on_receipt: bool = True,
                        end_at_rest: bool = False) -> Stream:
    """trajectory_msgs/JointTrajectory every ``chunk`` samples, each ``horizon`` samples long.

    Each message is logged at the time of its first point and ``time_from_start`` counts
    from there. With ``on_receipt`` its header stamp is 0, which a JointTrajectoryController
    (ROS 1 and 2) reads as "start when received": played from the bag, each message starts
    as it arrives. Otherwise the stamp is the first point's time (for analysis, or a player
    publishing /clock to a controller on sim time). Consecutive messages overlap and agree,
    so a controller that replaces its trajectory with each new one follows the whole.

    With ``end_at_rest`` each message's last point has zero velocity and acceleration, as
    a joint_trajectory_controller with ``allow_nonzero_velocity_at_trajectory_end: false``
    demands: the controller reaches that point only when the next message is a whole
    chunk late, and then it stops there instead of running on.
    """
    m, n = position.shape
    if chunk < 1 or horizon < chunk:
        raise ExportError(f"command chunk {chunk} / horizon {horizon}: need 1 <= chunk <= "
                          "horizon")
    starts = np.arange(0, m, chunk)
    lengths = np.minimum(horizon, m - starts)
    rows_by_start: dict[int, bytes] = {}
    for length in np.unique(lengths):
        group = starts[lengths == length]
        k = int(length)
        point = f.default("trajectory_msgs/msg/JointTrajectoryPoint", positions=np.zeros(n),
                          velocities=np.zeros(n), accelerations=np.zeros(n))
        tpl = f.default("trajectory_msgs/msg/JointTrajectory", header=f.header(0),
                        joint_names=list(names), points=[point] * k)
        paths: list[FieldPath] = [("header", "stamp", "sec"), ("header", "stamp", "nanosec")]
        for j in range(k):
            paths += [("points", j, "positions"), ("points", j, "velocities"),
                      ("points", j, "accelerations"), ("points", j, "time_from_start", "sec"),
                      ("points", j, "time_from_start", "nanosec")]
        idx = group[:, None] + np.arange(k)[None, :]
        sec, nsec = _sec_nsec(t_ns[group])
        if on_receipt:
            sec, nsec = np.zeros_like(sec), np.zeros_like(nsec)
        rel_sec, rel_nsec = _sec_nsec(t_ns[idx] - t_ns[group][:, None])
        cols: list[NDArray[Any]] = [sec, nsec]
        for j in range(k):
            vel, acc = velocity[idx[:, j]], acceleration[idx[:, j]]
            if end_at_rest and j == k - 1:
                vel, acc = np.zeros_like(vel), np.zeros_like(acc)
            cols += [position[idx[:, j]], vel, acc, rel_sec[:, j], rel_nsec[:, j]]
        if f.ros_version == 1:
            paths.append(("header", "seq"))
            cols.append(np.searchsorted(starts, group))
        packed = rows_to_bytes(f.packer(tpl, paths).pack(cols))
        rows_by_start.update(zip(group.tolist(), packed, strict=True))
    payloads = [rows_by_start[int(s)] for s in starts]
    return Stream(topic, "trajectory_msgs/msg/JointTrajectory", False, t_ns[starts], payloads)


def _transform(f: MessageFactory, parent: str, child: str, t_ns: int, a2b: F64) -> Any:
    q = matrix_to_quat_xyzw(a2b[:3, :3])
    tr = f.default("geometry_msgs/msg/Transform",
                   translation=f.default("geometry_msgs/msg/Vector3", x=float(a2b[0, 3]),
                                         y=float(a2b[1, 3]), z=float(a2b[2, 3])),
                   rotation=f.default("geometry_msgs/msg/Quaternion", x=float(q[0]),
                                      y=float(q[1]), z=float(q[2]), w=float(q[3])))
    return f.default("geometry_msgs/msg/TransformStamped", header=f.header(t_ns, parent),
                     child_frame_id=child, transform=tr)


def moving_tf(f: MessageFactory, pairs: Sequence[tuple[str, str]], t_ns: I64,
              child2parent: F64) -> Stream:
    """tf2_msgs/TFMessage per sample with one transform per moving joint."""
    tpl = f.default("tf2_msgs/msg/TFMessage", transforms=[
        _transform(f, p, c, 0, np.eye(4)) for p, c in pairs])
    sec, nsec = _sec_nsec(t_ns)
    quat = matrix_to_quat_xyzw(child2parent[..., :3, :3])
    paths: list[FieldPath] = []
    cols: list[NDArray[Any]] = []
    for k in range(len(pairs)):
        paths += [("transforms", k, "header", "stamp", "sec"),
                  ("transforms", k, "header", "stamp", "nanosec"),
                  ("transforms", k, "transform", "translation"),
                  ("transforms", k, "transform", "rotation")]
        cols += [sec, nsec, child2parent[:, k, :3, 3], quat[:, k]]
    rows = f.packer(tpl, paths).pack(cols)
    return _stream(TF, t_ns, rows, "tf2_msgs/msg/TFMessage")


def static_tf(f: MessageFactory, transforms: Sequence[tuple[str, str, F64]],
              t_ns: int) -> Stream:
    """One latched tf2_msgs/TFMessage with every fixed transform."""
    msg = f.default("tf2_msgs/msg/TFMessage", transforms=[
        _transform(f, p, c, t_ns, m) for p, c, m in transforms])
    return Stream(TF_STATIC, "tf2_msgs/msg/TFMessage", True, np.array([t_ns], np.int64),
                  [f.serialize(msg)])


def robot_description(f: MessageFactory, urdf: str, t_ns: int) -> Stream:
    """One latched std_msgs/String holding the URDF."""
    msg = f.default("std_msgs/msg/String", data=urdf)
    return Stream(ROBOT_DESCRIPTION, "std_msgs/msg/String", True,
                  np.array([t_ns], np.int64), [f.serialize(msg)])


def point_cloud(f: MessageFactory, topic: str, points: F64, t_ns: int,
                frame_id: str = WORLD) -> Stream:
    """One latched sensor_msgs/PointCloud2 of float32 x, y, z (points (P, 3))."""
    pts = np.ascontiguousarray(points, dtype="<f4")
    fields = [f.default("sensor_msgs/msg/PointField", name=axis, offset=4 * i, datatype=7,
                        count=1) for i, axis in enumerate("xyz")]
    msg = f.default("sensor_msgs/msg/PointCloud2", header=f.header(t_ns, frame_id), height=1,
                    width=len(pts), fields=fields, is_bigendian=False, point_step=12,
                    row_step=12 * len(pts), data=pts.view(np.uint8).reshape(-1),
                    is_dense=True)
    return Stream(topic, "sensor_msgs/msg/PointCloud2", True, np.array([t_ns], np.int64),
                  [f.serialize(msg)])


_HAND_RGBA = ((0.2, 0.6, 1.0, 1.0), (1.0, 0.5, 0.1, 1.0))
MARKER_SPHERE, MARKER_LINE_LIST, MARKER_SPHERE_LIST = 2, 5, 7
MARKER_ADD, MARKER_DELETE = 0, 2


def hand_markers(f: MessageFactory, t_ns: I64, positions: F64, tracked: NDArray[np.bool_],
                 control_points: F64) -> Stream:
    """visualization_msgs/MarkerArray per hand frame: per hand its 26 joints (SPHERE_LIST),
    25 bones (LINE_LIST) and the control point (SPHERE), in ``world``.

    An untracked hand's markers are sent with action DELETE, so viewers drop them.
    """
    n_bones = len(BONE_INDEX)
    markers = []
    for hand, side in enumerate(("left", "right")):
        r, g, b, a = _HAND_RGBA[hand]
        color = f.default("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=a)
        for mid, (kind, count, size) in enumerate(((MARKER_SPHERE_LIST, 26, 0.012),
                                                   (MARKER_LINE_LIST, 2 * n_bones, 0.004),
                                                   (MARKER_SPHERE, 0, 0.03))):
            scale = f.default("geometry_msgs/msg/Vector3", x=size, y=size, z=size)
            pose = f.default("geometry_msgs/msg/Pose", orientation=f.default(
                "geometry_msgs/msg/Quaternion", w=1.0))
            markers.append(f.default(
                "visualization_msgs/msg/Marker", header=f.header(0, WORLD), ns=f"hand_{side}",
                id=mid, type=kind, action=MARKER_ADD, pose=pose, scale=scale, color=color,
                points=[f.default("geometry_msgs/msg/Point")] * count))
    tpl = f.default("visualization_msgs/msg/MarkerArray", markers=markers)
    sec, nsec = _sec_nsec(t_ns)
    pos = np.nan_to_num(np.asarray(positions, np.float64), nan=0.0)
    action = np.where(tracked, MARKER_ADD, MARKER_DELETE)
    paths: list[FieldPath] = []
    cols: list[NDArray[Any]] = []
    for hand in range(2):
        for mid in range(3):
            k = 3 * hand + mid
            paths += [("markers", k, "header", "stamp", "sec"),
                      ("markers", k, "header", "stamp", "nanosec"), ("markers", k, "action")]
            cols += [sec, nsec, action[:, hand]]
        paths += [("markers", 3 * hand, "points"), ("markers", 3 * hand + 1, "points"),
                  ("markers", 3 * hand + 2, "pose", "position")]
        cols += [pos[:, hand], pos[:, hand][:, BONE_INDEX.reshape(-1)],
                 np.nan_to_num(control_points[:, hand], nan=0.0)]
    rows = f.packer(tpl, paths).pack(cols)
    return _stream(HAND_MARKERS, t_ns, rows, "visualization_msgs/msg/MarkerArray")


@dataclass(frozen=True)
class CommandTopics:
    """Where a driver takes commands: the trajectory topic, the forward position
    controller's topic (None: the driver has none, and none is written), and whether each
    trajectory must end at rest."""

    trajectory: str
    forward: str | None = None
    end_at_rest: bool = False


def build_streams(scene: ExportScene, ros_version: RosVersion,
                  commands: CommandTopics) -> list[Stream]:
    """Every topic of the export, serialized for ``ros_version``."""
    f = MessageFactory(ros_version)
    t0 = int(scene.t_ns[0])
    streams = [
        robot_description(f, scene.urdf, t0),
        static_tf(f, scene.static_tf, t0),
        joint_states(f, scene.joint_names, scene.t_ns, scene.position, scene.velocity),
        trajectory_commands(f, commands.trajectory, scene.joint_names, scene.t_ns,
                            scene.position, scene.velocity, scene.acceleration, scene.chunk,
                            scene.horizon, scene.commands_on_receipt, commands.end_at_rest),
    ]
    if commands.forward is not None:
        streams.append(forward_commands(f, commands.forward, scene.t_ns, scene.position))
    if len(scene.measured_t_ns):
        streams.append(joint_states(f, scene.joint_names, scene.measured_t_ns,
                                    scene.measured_position, None, MEASURED_JOINT_STATES))
    streams += [
        moving_tf(f, scene.moving_tf, scene.tf_t_ns, scene.moving_transforms),
    ]
    streams += [point_cloud(f, topic, pts, t0) for topic, pts in scene.clouds]
    if len(scene.hand_t_ns):
        streams.append(hand_markers(f, scene.hand_t_ns, scene.hand_positions,
                                    scene.hand_tracked, scene.control_points))
    return streams


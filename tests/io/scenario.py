"""A session with a known joint motion, for the writer tests (no other stage needed).

The trajectory is q(t) = q0 + A sin(w t + phase) per joint, sampled at the controller rate,
with its exact velocity and acceleration: well inside the KR 5 arc's limits unless scaled.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from hgcli.frames import xyz_yaw_to_transform
from hgcli.robot import load_robot
from hgcli.session.artifacts import (
    Event,
    Registration,
    Trajectory,
    registration_sha256,
    save_registration,
    save_trajectory,
)
from hgcli.session.model import SpatialMesh
from hgcli.session.store import save_session
from tests.session.factory import tiny_session

JOINTS = tuple(f"joint_a{i}" for i in range(1, 7))
Q0 = np.array([0.1, -1.4, 1.5, 0.2, 0.6, -0.3])
AMP = np.array([0.3, 0.2, 0.25, 0.5, 0.4, 0.8])
OMEGA = np.array([1.0, 1.5, 1.2, 2.0, 1.7, 2.5])
PHASE = np.linspace(0.0, 1.0, 6)
BASE2WORLD = xyz_yaw_to_transform(1.0, -0.5, 0.0, 0.3)
SEED_JOINTS = np.array([0.0, -1.5707963, 1.5707963, 0.0, 0.5, 0.0])  # tiny_session's


def known_motion(t_s: np.ndarray, scale: float = 1.0) -> tuple[np.ndarray, ...]:
    """Position, velocity, acceleration (M, 6) of the known motion at times (M,) s."""
    arg = OMEGA * scale * t_s[:, None] + PHASE
    q = Q0 + AMP * np.sin(arg)
    v = AMP * OMEGA * scale * np.cos(arg)
    a = -AMP * (OMEGA * scale) ** 2 * np.sin(arg)
    return q, v, a


def make_trajectory(duration_s: float = 2.0, rate_hz: float = 250.0, scale: float = 1.0,
                    t0_ns: int = 0) -> Trajectory:
    robot = load_robot("kr5_arc")
    m = round(duration_s * rate_hz) + 1
    t_ns = t0_ns + np.round(np.arange(m) * 1e9 / rate_hz).astype(np.int64)
    q, v, a = known_motion((t_ns - t0_ns) / 1e9, scale)
    f = 30
    frame_t = np.arange(int(duration_s * f)) * (1_000_000_000 // f)
    return Trajectory(
        joint_names=JOINTS, link_names=robot.link_names, rate_hz=rate_hz, t_ns=t_ns,
        position=q, velocity=v, acceleration=a, gain=np.ones(m),
        frame_t_ns=frame_t.astype(np.int64), frame_target=known_motion(frame_t / 1e9)[0],
        frame_link=np.where(np.arange(len(frame_t))[:, None] % 20 < 10,
                            robot.link_names.index("link_3"), -1).repeat(
            2, axis=1).astype(np.int16),
        events=(Event(int(t_ns[10]), "engage", 0, "link_3"),
                Event(int(t_ns[-10]), "release", 0, "link_3")),
        config={"control_point": "palm", "zone_margin_m": 0.04},
        robot_base2world=BASE2WORLD)


def robot_scene(offset_m: float) -> SpatialMesh:
    """The robot's collision mesh at the seed joints and pose, pushed out by ``offset_m``."""
    from hgcli.robot.meshes import robot_mesh

    mesh = robot_mesh(load_robot("kr5_arc"), SEED_JOINTS, BASE2WORLD)
    verts = np.asarray(mesh.vertices) + offset_m * np.asarray(mesh.vertex_normals)
    return SpatialMesh(verts, np.asarray(mesh.faces, np.int64))


def make_session(root: Path, name: str = "s", duration_s: float = 2.0, rate_hz: float = 250.0,
                 scale: float = 1.0, trajectory: bool = True,
                 scene_offset_m: float | None = None) -> Path:
    """A session dir with hands (30 Hz), a registration and (optionally) a trajectory;
    with ``scene_offset_m`` the spatial mesh is the robot itself, that far off its surface."""
    base = tiny_session(n=int(duration_s * 30), seed=1)
    session = replace(base, manifest=replace(base.manifest, name=name))
    if scene_offset_m is not None:
        session = replace(session, mesh=robot_scene(scene_offset_m))
    d = save_session(session, root / name)
    save_registration(d, Registration(robot_base2world=BASE2WORLD, method="test", success=True,
                                      metrics={"rms_m": 0.004}))
    if trajectory:
        traj = replace(make_trajectory(duration_s, rate_hz, scale),
                       registration_sha256=registration_sha256(d) or "")
        save_trajectory(d, traj)
    return d

"""Small synthetic robot cells for registration tests (independent of hgcli.sim).

A cell is the KR 5 arc's visual mesh at a known base pose, a floor and a table box, with
the triangles subdivided to a headset-like edge length, vertex noise and a few outliers:
enough to check registration against a known answer, fast.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from hgcli.frames import F64, xyz_yaw_to_transform
from hgcli.robot import RobotModel
from hgcli.robot.meshes import robot_mesh
from hgcli.session.model import SpatialMesh

JOINTS = np.radians([20.0, -80.0, 100.0, 10.0, 40.0, 0.0])


@dataclass
class Cell:
    mesh: SpatialMesh
    base2world: F64
    joints: F64


def _box(extents: tuple[float, float, float],
         center: tuple[float, float, float]) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=extents)
    box.apply_translation(center)
    return box


def make_cell(robot: RobotModel, *, seed: int = 0, table_gap: float | None = 0.1,
              noise: float = 0.003, outlier_fraction: float = 0.005, with_robot: bool = True,
              edge: float = 0.03, joints: F64 = JOINTS) -> Cell:
    """A cell with the robot base at a seeded pose near (1.0, 0.5, 0) and yaw ~ 30 deg."""
    rng = np.random.default_rng(seed)
    b2w = xyz_yaw_to_transform(1.0 + rng.uniform(-0.2, 0.2), 0.5 + rng.uniform(-0.2, 0.2),
                               0.0, np.radians(30.0 + rng.uniform(-20, 20)))
    parts = [_box((4.0, 4.0, 0.02), (1.0, 0.5, -0.01))]
    if with_robot:
        parts.append(robot_mesh(robot, joints, b2w, kind="visual"))
    if table_gap is not None:
        # a table beside the robot: its near edge table_gap from the base plate's -y side
        local = np.array([0.0, -0.211 - table_gap - 0.4, 0.0])
        c = b2w[:3, :3] @ local + b2w[:3, 3]
        table = _box((0.8, 0.8, 0.75), (0.0, 0.0, 0.375))
        yaw = np.arctan2(b2w[1, 0], b2w[0, 0])
        table.apply_transform(xyz_yaw_to_transform(c[0], c[1], 0.0, yaw))
        parts.append(table)
    scene = trimesh.util.concatenate(parts)
    v, f = trimesh.remesh.subdivide_to_size(scene.vertices, scene.faces, max_edge=edge)
    v = v + rng.normal(0.0, noise, v.shape)
    n_out = int(outlier_fraction * len(f))
    if n_out:
        centers = v[f[rng.choice(len(f), n_out)]].mean(axis=1) + rng.normal(0, 0.1, (n_out, 3))
        tri = centers[:, None, :] + rng.normal(0, 0.01, (n_out, 3, 3))
        f = np.concatenate([f, len(v) + np.arange(3 * n_out).reshape(-1, 3)])
        v = np.concatenate([v, tri.reshape(-1, 3)])
    return Cell(SpatialMesh(np.asarray(v, np.float64), np.asarray(f, np.int64)), b2w, joints)


def write_session(out, mesh: SpatialMesh, robot: RobotModel, joints: F64, seed_base2world: F64,
                  true_base2world: F64 | None = None, robot_name: str = "kr5_arc"):
    """A minimal session directory (no hands) holding a mesh, a seed and optional ground truth."""
    from hgcli.session.artifacts import GroundTruth, ground_truth_files
    from hgcli.session.model import HandTrack, HeadTrack, Manifest, Session
    from hgcli.session.store import save_session

    hands = HandTrack.empty(2)
    hands = HandTrack(np.array([0, 33_000_000], np.int64), hands.position, hands.orientation,
                      hands.radius, hands.flags)
    head = HeadTrack(np.array([0, 33_000_000], np.int64), np.zeros((2, 3), np.float32),
                     np.tile(np.array([0, 0, 0, 1], np.float32), (2, 1)))
    manifest = Manifest(name="registration-test", robot=robot_name,
                        joint_names=robot.joint_names,
                        joints_at_seed=tuple(float(v) for v in joints),
                        seed_base2world=seed_base2world, hand_rate_hz=30.0, head_rate_hz=30.0,
                        created_by="tests/registration")
    extra = None
    if true_base2world is not None:
        extra = ground_truth_files(GroundTruth(robot_base2world=true_base2world))
    return save_session(Session(manifest, mesh, hands, head), out, extra_files=extra)

"""Hand streams and sessions for the guidance tests, built directly as HandTrack arrays.

A scripted "push" rides a point on a link while the true joints move along a known path,
so the hand is exactly where the grasped point must go (the decomposition's known answer).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hgcli.frames import transform_points
from hgcli.robot.model import F64, RobotModel
from hgcli.session.artifacts import (
    Contact,
    GroundTruth,
    Registration,
    ground_truth_files,
    save_registration,
)
from hgcli.session.model import (
    ALL_VALID,
    N_HAND_JOINTS,
    HandTrack,
    HeadTrack,
    Manifest,
    Session,
    SpatialMesh,
)
from hgcli.session.store import save_session

RATE_HZ = 60.0


def frame_times(n: int, rate_hz: float = RATE_HZ) -> np.ndarray:
    return np.round(np.arange(n) * 1e9 / rate_hz).astype(np.int64)


def hands_from_points(t_ns: np.ndarray, points: F64, hand: int = 1,
                      other: F64 | None = None) -> HandTrack:
    """A HandTrack with every joint of ``hand`` at ``points`` (N, 3) world (NaN rows =
    untracked); the other hand at ``other`` (N, 3) or untracked."""
    n = len(t_ns)
    track = HandTrack.empty(n)
    pos, flags = track.position.copy(), track.flags.copy()
    ori = track.orientation.copy()
    for h, pts in ((hand, points), (1 - hand, other)):
        if pts is None:
            continue
        ok = np.all(np.isfinite(pts), axis=1)
        pos[ok, h] = pts[ok, None, :].astype(np.float32)
        flags[ok, h] = ALL_VALID
        ori[ok, h] = np.array([0, 0, 0, 1], np.float32)
    return HandTrack(np.asarray(t_ns, np.int64), pos, ori, np.full((n, 2, N_HAND_JOINTS),
                                                                    0.01, np.float32), flags)


def riding_point(robot: RobotModel, q_path: F64, link: str, local: F64,
                 base2world: F64) -> F64:
    """World positions (N, 3) of a point fixed at ``local`` (3,) in ``link``'s frame."""
    poses = robot.link_pose(q_path, link)
    base = np.einsum("nij,j->ni", poses[:, :3, :3], local) + poses[:, :3, 3]
    return transform_points(base2world, base)


def floor_mesh(size: float = 2.0, z: float = 0.0) -> SpatialMesh:
    """A square floor (2 triangles) of half-width ``size`` at height ``z``."""
    v = np.array([[-size, -size, z], [size, -size, z], [size, size, z], [-size, size, z]])
    return SpatialMesh(v, np.array([[0, 1, 2], [0, 2, 3]], np.int64))


def write_session(out: Path, robot: RobotModel, hands: HandTrack, q0: F64, base2world: F64,
                  *, register: bool = True, gt: GroundTruth | None = None,
                  joint_names: tuple[str, ...] | None = None,
                  mesh: SpatialMesh | None = None) -> Path:
    """A session directory with ``mesh`` (default a 4 m floor), the hands, and optionally
    a registration at ``base2world`` and a ground truth."""
    man = Manifest(
        name=out.name, robot=str(robot.urdf_path),
        joint_names=joint_names or robot.joint_names,
        joints_at_seed=tuple(float(v) for v in q0), seed_base2world=base2world,
        hand_rate_hz=RATE_HZ, head_rate_hz=RATE_HZ, created_by="tests")
    head = HeadTrack(hands.t_ns.copy(), np.zeros((len(hands), 3), np.float32),
                     np.tile(np.array([0, 0, 0, 1], np.float32), (len(hands), 1)))
    extra = ground_truth_files(gt) if gt is not None else None
    save_session(Session(man, mesh or floor_mesh(), hands, head), out, extra_files=extra)
    if register:
        save_registration(out, Registration(base2world, "test", True))
    return out


def push_session(out: Path, robot: RobotModel, *, link: str = "link_3",
                 seconds: float = 4.0, base2world: F64 | None = None) -> tuple[Path, F64]:
    """A push on ``link``: the true joints move smoothly; the palm rides a point 2 cm
    off the link's origin; ground truth holds the hand path and the contact."""
    b2w = np.eye(4) if base2world is None else base2world
    n = int(seconds * RATE_HZ)
    t = frame_times(n)
    q0 = np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0])
    s = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, n))
    delta = np.radians([25.0, -15.0, 20.0, 0.0, 0.0, 0.0])
    q_path = q0 + s[:, None] * delta
    pts = riding_point(robot, q_path, link, np.array([0.05, 0.02, 0.0]), b2w)
    hands = hands_from_points(t, pts)
    gt = GroundTruth(robot_base2world=b2w,
                     contacts=(Contact(1, link, int(t[0]), int(t[-1])),),
                     joint_t_ns=t, joint_positions=q_path, target_t_ns=t, target_path=pts,
                     target_hand=1, target_link=link)
    return write_session(out, robot, hands, q0, b2w, gt=gt), q_path

"""Small sessions for the issue-7 tests (ee drag, scaling, collision, real time)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hgcli.robot.model import F64, RobotModel
from hgcli.session.artifacts import Registration, save_registration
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

RATE = 60.0
HOME = np.radians([0.0, -90.0, 90.0, 0.0, 45.0, 0.0])


def times(n: int, rate: float = RATE) -> np.ndarray:
    return np.round(np.arange(n) * 1e9 / rate).astype(np.int64)


def track(t_ns: np.ndarray, right: F64 | None, left: F64 | None = None,
          left_aperture: F64 | None = None) -> HandTrack:
    """Hands with every joint at the given points (N, 3) (NaN rows untracked); the left
    hand's thumb and index tips ``left_aperture`` (N,) apart along x when given."""
    n = len(t_ns)
    empty = HandTrack.empty(n)
    pos, flags, ori = empty.position.copy(), empty.flags.copy(), empty.orientation.copy()
    for h, pts in ((1, right), (0, left)):
        if pts is None:
            continue
        ok = np.all(np.isfinite(pts), axis=1)
        pos[ok, h] = pts[ok, None, :].astype(np.float32)
        flags[ok, h] = ALL_VALID
        ori[ok, h] = np.array([0, 0, 0, 1], np.float32)
    if left is not None and left_aperture is not None:
        pos[:, 0, 5, 0] = (left[:, 0] - left_aperture / 2).astype(np.float32)
        pos[:, 0, 10, 0] = (left[:, 0] + left_aperture / 2).astype(np.float32)
    return HandTrack(np.asarray(t_ns, np.int64), pos, ori,
                     np.full((n, 2, N_HAND_JOINTS), 0.01, np.float32), flags)


def floor_mesh(size: float = 2.0, z: float = 0.0) -> SpatialMesh:
    v = np.array([[-size, -size, z], [size, -size, z], [size, size, z], [-size, size, z]])
    return SpatialMesh(v, np.array([[0, 1, 2], [0, 2, 3]], np.int64))


def write(out: Path, robot: RobotModel, hands: HandTrack, q0: F64,
          mesh: SpatialMesh | None = None, base2world: F64 | None = None) -> Path:
    b2w = np.eye(4) if base2world is None else base2world
    man = Manifest(name=out.name, robot=str(robot.urdf_path), joint_names=robot.joint_names,
                   joints_at_seed=tuple(float(v) for v in q0), seed_base2world=b2w,
                   hand_rate_hz=RATE, head_rate_hz=RATE, created_by="tests")
    head = HeadTrack(hands.t_ns.copy(), np.zeros((len(hands), 3), np.float32),
                     np.tile(np.array([0, 0, 0, 1], np.float32), (len(hands), 1)))
    save_session(Session(man, mesh or floor_mesh(), hands, head), out)
    save_registration(out, Registration(b2w, "test", True))
    return out


def tool_push(robot: RobotModel, seconds: float, velocity: F64, q0: F64 = HOME,
              still_s: float = 0.5) -> tuple[np.ndarray, F64]:
    """Frame times and a right-hand palm path that rests on the tool point for ``still_s``
    then moves at ``velocity`` (3,) m/s (base = world)."""
    n = int(seconds * RATE)
    t = times(n)
    start = robot.fk(q0)[:3, 3]
    s = np.clip(t * 1e-9 - still_s, 0.0, None)
    return t, start + s[:, None] * np.asarray(velocity, float)

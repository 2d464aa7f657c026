"""Small sessions for the tests beyond the paper (ee drag, scaling, collision, real time)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hgcli.robot.model import F64, RobotModel
from hgcli.session.model import HandTrack, SpatialMesh
from tests.guidance.streams import RATE_HZ as RATE
from tests.guidance.streams import floor_mesh, hands_from_points, write_session
from tests.guidance.streams import frame_times as times

HOME = np.radians([0.0, -90.0, 90.0, 0.0, 45.0, 0.0])
__all__ = ["HOME", "RATE", "floor_mesh", "times", "tool_push", "track", "write"]


def track(t_ns: np.ndarray, right: F64 | None, left: F64 | None = None,
          left_aperture: F64 | None = None) -> HandTrack:
    """Hands with every joint at the given points (N, 3) (NaN rows untracked); the left
    hand's thumb and index tips ``left_aperture`` (N,) apart along x when given."""
    hands = hands_from_points(t_ns, right, hand=1, other=left)
    if left is not None and left_aperture is not None:
        hands.position[:, 0, 5, 0] = (left[:, 0] - left_aperture / 2).astype(np.float32)
        hands.position[:, 0, 10, 0] = (left[:, 0] + left_aperture / 2).astype(np.float32)
    return hands


def write(out: Path, robot: RobotModel, hands: HandTrack, q0: F64,
          mesh: SpatialMesh | None = None, base2world: F64 | None = None) -> Path:
    """A registered session (at ``base2world``, default the identity) over ``mesh``
    (default a 4 m floor at z = 0)."""
    b2w = np.eye(4) if base2world is None else base2world
    return write_session(out, robot, hands, q0, b2w, mesh=mesh)


def tool_push(robot: RobotModel, seconds: float, velocity: F64, q0: F64 = HOME,
              still_s: float = 0.5) -> tuple[np.ndarray, F64]:
    """Frame times and a right-hand palm path that rests on the tool point for ``still_s``
    then moves at ``velocity`` (3,) m/s (base = world)."""
    n = int(seconds * RATE)
    t = times(n)
    start = robot.fk(q0)[:3, 3]
    s = np.clip(t * 1e-9 - still_s, 0.0, None)
    return t, start + s[:, None] * np.asarray(velocity, float)

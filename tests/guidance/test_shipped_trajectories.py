"""The shipped sessions' offline trajectories, byte for byte, against committed digests.

The digests were computed with the code before guidance was reorganised (one driver
setup, the loop object, the layered modules): a refactor that changes any command, frame
target, engaged link or event by a single bit fails here. Each case guides a shipped
session from its ground-truth base pose, so no registration (open3d) runs.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np
import pytest

from hgcli.guidance.config import GuideConfig
from hgcli.session.artifacts import Trajectory, load_ground_truth

SESSIONS = Path(__file__).resolve().parents[2] / "sessions"

_DEFAULT = GuideConfig()
CASES: dict[str, tuple[str, GuideConfig]] = {
    "push_joint": ("kr5_push_a1", _DEFAULT),
    "drag_auto": ("kr5_tool_drag", dataclasses.replace(_DEFAULT, mode="auto")),
    "push_collision": ("kr5_push_a1", dataclasses.replace(
        _DEFAULT, collision=dataclasses.replace(_DEFAULT.collision, enabled=True))),
}

# sha256 of every array and event of the trajectory (trajectory_digest), on main's code
DIGESTS = {
    "push_joint": "cdb17d1ad3a352159db7a3e444a1432e99f23b20dbb89900fe3a1f193d447702",
    "drag_auto": "bd1e3c045cade0edad8493d44e1792092ff8fcdaa7e8747be6e2c97820c040ed",
    "push_collision": "bfade6ddfd8bcf487c754b3e3c490236d1351feb1e30a53cf03a0be7f4694181",
}


def trajectory_digest(traj: Trajectory) -> str:
    """SHA-256 over the arrays' dtypes, shapes and bytes, and the events in order."""
    h = hashlib.sha256()
    for name in ("t_ns", "position", "velocity", "acceleration", "gain", "frame_t_ns",
                 "frame_target", "frame_link"):
        arr = np.ascontiguousarray(getattr(traj, name))
        h.update(f"{name}:{arr.dtype.str}:{arr.shape}".encode())
        h.update(arr.tobytes())
    for e in traj.events:
        h.update(repr((e.t_ns, e.kind, e.hand, e.link, e.detail)).encode())
    return h.hexdigest()


def guide_case(name: str) -> Trajectory:
    from hgcli.guidance.pipeline import guide_session

    session, cfg = CASES[name]
    gt = load_ground_truth(SESSIONS / session)
    assert gt is not None
    return guide_session(SESSIONS / session, cfg, base2world=gt.robot_base2world)


@pytest.mark.parametrize("name", sorted(CASES))
def test_shipped_session_trajectory_is_byte_identical(name: str) -> None:
    assert trajectory_digest(guide_case(name)) == DIGESTS[name]

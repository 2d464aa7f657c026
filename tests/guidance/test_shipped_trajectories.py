"""The shipped sessions' offline trajectories, byte for byte, against committed digests.

The digests were first computed with the code before guidance was reorganised (one
driver setup, the loop object, the layered modules), and recomputed when a release and a
lost hand came to stop the robot at once and the target's lead was bounded (guidance
behaviour changed on purpose; the merged code gave the digests the pre-reorganisation
code with those changes gave): a refactor that changes any command, frame target,
engaged link or event by a single bit fails here. Each case guides a shipped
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

# sha256 of every array and event of the trajectory (trajectory_digest)
DIGESTS = {
    "push_joint": "46d041f62b2c1794f5b303dbf05d957feba5da32139d777b529fa2aad7136ee1",
    "drag_auto": "75496292af9ba34c1d7cd04c04dff4163eadc82fd354e26bc6363f4b9babbc78",
    "push_collision": "8a2dc82d0dd8d1bc20e668e061802b2e47946408550850fee9d957d5198e981d",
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

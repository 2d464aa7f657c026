"""Test data for the live sources: a start session with a drag, and the same hands as an
IWER ActionRecorder capture (the layout of docs/session-format.md's WebXR importer)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from hgcli.frames import axes_to_rep103
from hgcli.robot import load_robot
from hgcli.session.formats.joints import WEBXR_JOINTS

from ..guidance.beyond_sessions import HOME, tool_push, track, write

KR5 = load_robot("kr5_arc")
# world (REP-103) -> WebXR local-floor (+y up): the inverse of the importers' axis map.
WORLD2XR = axes_to_rep103("yup_rh").T


def start_session(out: Path, seconds: float = 1.5) -> tuple[Path, np.ndarray, np.ndarray]:
    """A registered session (base = world) whose right palm rests on the tool, then pushes
    it 8 cm/s along y; returns the folder, frame times (ns) and palm path (N, 3) world."""
    t, right = tool_push(KR5, seconds, [0.0, 0.08, 0.0], still_s=0.3)
    return write(out, KR5, track(t, right), HOME), t, right


def hand_joints_xr(palm_world: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """25 WebXR joints (25, 8: px py pz qx qy qz qw radius) in local-floor around a palm
    point: the middle metacarpal and proximal straddle the palm (so the palm OpenXR derives
    is the given point), the others a few cm away, with unit orientations."""
    offsets = rng.normal(scale=0.03, size=(25, 3))
    mc = WEBXR_JOINTS.index("middle-finger-metacarpal")
    px = WEBXR_JOINTS.index("middle-finger-phalanx-proximal")
    offsets[px] = -offsets[mc]
    out = np.zeros((25, 8))
    out[:, :3] = (palm_world + offsets) @ WORLD2XR.T
    q = rng.normal(size=(25, 4))
    out[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    out[:, 7] = 0.008
    return out


def capture(t_ns: np.ndarray, right_world: np.ndarray, seed: int = 7) -> dict[str, Any]:
    """An IWER capture of the right hand on the palm path, joints relative to a target-ray
    pose that turns and moves (so a reader must compose them), values rounded to 1e-4."""
    rng = np.random.default_rng(seed)
    schema = [[0, {"handedness": "right", "targetRayMode": "tracked-pointer",
                   "profiles": ["generic-hand"], "hasGrip": False, "hasHand": True,
                   "jointSequence": list(WEBXR_JOINTS), "hasGamepad": False}]]
    frames = []
    for k, (t, palm) in enumerate(zip(t_ns, right_world, strict=True)):
        joints = hand_joints_xr(palm, rng)
        yaw = 0.3 + 0.001 * k
        ray_q = np.array([0.0, np.sin(yaw / 2), 0.0, np.cos(yaw / 2)])
        ray_p = joints[0, :3] + [0.0, 0.05, 0.0]
        rel = np.zeros_like(joints)
        inv = ray_q * [-1, -1, -1, 1]
        rel[:, :3] = _rotate(inv, joints[:, :3] - ray_p)
        rel[:, 3:7] = _quat_mul(inv, joints[:, 3:7])
        rel[:, 7] = joints[:, 7]
        head = [0.2, 1.5, 2.2, 0.0, 0.0, 0.0, 1.0]   # 2 m in front of the base
        frames.append([round(float(t) * 1e-6, 3), *head,
                       [0, *np.round(np.concatenate([ray_p, ray_q]), 4).tolist(),
                        np.round(rel, 4).reshape(-1).tolist()]])
    return {"schema": schema, "frames": frames}


def write_capture(path: Path, cap: dict[str, Any]) -> Path:
    path.write_text(json.dumps(cap))
    return path


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    u, w = q[:3], q[3]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)

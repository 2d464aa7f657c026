"""Transforms, rotations, frame names and headset-to-ROS axis conversions.

The one home of rotation helpers outside compiled kernels: quaternions (x, y, z, w) to and
from matrices, rotation vectors to and from matrices (tests/test_rotations.py checks each
against scipy).

Conventions (docs/conventions.md): after ingest everything is in ``world``, ROS REP-103
(right-handed, x forward, y left, z up, metres). A transform ``a2b`` is a 4x4 float64 array
that maps points in frame ``a`` to frame ``b``. Quaternions are (x, y, z, w).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from hgcli.arrays import F64 as F64  # noqa: PLC0414 (re-exported: its importers predate arrays)
from hgcli.errors import HgcliError

SourceFrame = Literal["rep103", "yup_rh", "unity"]

# Headset world (OpenXR, WebXR, HoloLens): right-handed, +y up, -z forward.
# (x, y, z) -> (-z, -x, y); a proper rotation.
YUP_RH2REP103: F64 = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
# Unity: left-handed, +y up, +z forward. (x, y, z) -> (z, -x, y); a mirror (det -1).
UNITY2REP103: F64 = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

_AXES: dict[SourceFrame, F64] = {
    "rep103": np.eye(3),
    "yup_rh": YUP_RH2REP103,
    "unity": UNITY2REP103,
}


def axes_to_rep103(source: SourceFrame) -> F64:
    """The 3x3 axis map from a source frame convention to REP-103."""
    return _AXES[source].copy()


def is_mirror(source: SourceFrame) -> bool:
    """True when the source frame is left-handed (mesh winding must be reversed)."""
    return bool(np.linalg.det(_AXES[source]) < 0)


def check_transform(a2b: ArrayLike, name: str = "transform") -> F64:
    """Coerce to a float64 4x4 rigid transform, or raise saying what was expected."""
    m = np.asarray(a2b, dtype=np.float64)
    if m.shape != (4, 4):
        raise HgcliError(f"{name} must be a 4x4 matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise HgcliError(f"{name} has non-finite entries")
    r = m[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
        raise HgcliError(f"{name} is not a rigid transform (rotation part is not orthonormal)")
    if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise HgcliError(f"{name} has a last row other than 0 0 0 1")
    return m


def transform_from(rotation: ArrayLike, translation: ArrayLike) -> F64:
    """A 4x4 transform from a 3x3 rotation and a translation."""
    m = np.eye(4)
    m[:3, :3] = np.asarray(rotation, dtype=np.float64)
    m[:3, 3] = np.asarray(translation, dtype=np.float64)
    return m


def invert(a2b: ArrayLike) -> F64:
    """The inverse of a rigid transform: b2a."""
    m = np.asarray(a2b, dtype=np.float64)
    r = m[..., :3, :3]
    t = m[..., :3, 3]
    out = np.zeros_like(m)
    rt = np.swapaxes(r, -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rt, t)
    out[..., 3, 3] = 1.0
    return out


def transform_points(a2b: ArrayLike, points_a: ArrayLike) -> F64:
    """Map points (..., 3) in frame a to frame b."""
    m = np.asarray(a2b, dtype=np.float64)
    p = np.asarray(points_a, dtype=np.float64)
    return p @ m[:3, :3].T + m[:3, 3]


def quat_xyzw_to_matrix(q: ArrayLike) -> F64:
    """Rotation matrices (..., 3, 3) from unit quaternions (..., 4) in x, y, z, w order."""
    qa = np.asarray(q, dtype=np.float64)
    norm = np.linalg.norm(qa, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(qa / norm, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def matrix_to_quat_xyzw(r: ArrayLike) -> F64:
    """Unit quaternions (..., 4), x, y, z, w with w >= 0, from rotation matrices (..., 3, 3)."""
    from scipy.spatial.transform import Rotation

    ra = np.asarray(r, dtype=np.float64)
    flat = Rotation.from_matrix(ra.reshape(-1, 3, 3)).as_quat()
    flat[flat[:, 3] < 0] *= -1.0
    out: F64 = flat.reshape((*ra.shape[:-2], 4))
    return out


def quat_from_matrix(r: F64) -> F64:
    """Unit quaternions (..., 4) x, y, z, w (w >= 0) from rotation matrices (..., 3, 3).

    Shepperd's method, branch per element on the largest of w, x, y, z, vectorised, in
    numpy alone (the simulator's: its sessions are pinned byte for byte, so it keeps its
    own arithmetic rather than :func:`matrix_to_quat_xyzw`'s scipy call).
    """
    m = r.reshape(-1, 3, 3)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    pick = np.argmax(cand, axis=1)
    q = np.empty((len(m), 4))
    for k in range(4):
        sel = pick == k
        if not np.any(sel):
            continue
        a = m[sel]
        if k == 0:
            s = 2.0 * np.sqrt(1.0 + tr[sel])
            q[sel] = np.stack([(a[:, 2, 1] - a[:, 1, 2]) / s, (a[:, 0, 2] - a[:, 2, 0]) / s,
                               (a[:, 1, 0] - a[:, 0, 1]) / s, 0.25 * s], axis=1)
        elif k == 1:
            s = 2.0 * np.sqrt(np.maximum(1.0 + a[:, 0, 0] - a[:, 1, 1] - a[:, 2, 2], 1e-12))
            q[sel] = np.stack([0.25 * s, (a[:, 0, 1] + a[:, 1, 0]) / s,
                               (a[:, 0, 2] + a[:, 2, 0]) / s, (a[:, 2, 1] - a[:, 1, 2]) / s],
                              axis=1)
        elif k == 2:
            s = 2.0 * np.sqrt(np.maximum(1.0 + a[:, 1, 1] - a[:, 0, 0] - a[:, 2, 2], 1e-12))
            q[sel] = np.stack([(a[:, 0, 1] + a[:, 1, 0]) / s, 0.25 * s,
                               (a[:, 1, 2] + a[:, 2, 1]) / s, (a[:, 0, 2] - a[:, 2, 0]) / s],
                              axis=1)
        else:
            s = 2.0 * np.sqrt(np.maximum(1.0 + a[:, 2, 2] - a[:, 0, 0] - a[:, 1, 1], 1e-12))
            q[sel] = np.stack([(a[:, 0, 2] + a[:, 2, 0]) / s, (a[:, 1, 2] + a[:, 2, 1]) / s,
                               0.25 * s, (a[:, 1, 0] - a[:, 0, 1]) / s], axis=1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1.0
    out: F64 = q.reshape((*r.shape[:-2], 4))
    return out


def rotvec_from_matrix(r: F64) -> F64:
    """Rotation vector (3,) of a rotation matrix (3, 3) (axis times angle, angle ≤ π)."""
    cos = np.clip((np.trace(r) - 1.0) * 0.5, -1.0, 1.0)
    angle = float(np.arccos(cos))
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if angle < 1e-7:
        out: F64 = 0.5 * w
        return out
    if angle > np.pi - 1e-4:
        # Near π the skew part vanishes: take the axis from the symmetric part.
        # (r + r.T) / 2 = cos I + (1 - cos) a a.T: its column k is a times (1 - cos) a_k,
        # for the largest a_k; the skew part w = 2 sin a still says the axis's sign.
        k = int(np.argmax(np.diag(r)))
        axis = (r[:, k] + r[k, :]) * 0.5
        axis[k] = r[k, k] - cos
        axis /= np.linalg.norm(axis)
        if float(axis @ w) < 0.0:
            axis = -axis
        near_pi: F64 = axis * angle
        return near_pi
    general: F64 = w * (angle / (2.0 * np.sin(angle)))
    return general


def matrix_from_rotvec(v: F64) -> F64:
    """Rotation matrix (3, 3) of a rotation vector (3,) (Rodrigues)."""
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.eye(3)
    k = v / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    out: F64 = np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * (kx @ kx)
    return out


def matrix_from_quat(q: ArrayLike) -> F64:
    """Rotation matrix (3, 3) of a unit quaternion x, y, z, w (normalised here)."""
    # Plain floats: numpy's per-call cost would be most of the time (the hook runs it per frame).
    x, y, z, w = np.asarray(q, np.float64).reshape(4).tolist()
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def pose_to_transform(position: ArrayLike, quat_xyzw: ArrayLike) -> F64:
    """A 4x4 transform (or a stack of them) from positions (..., 3) and quaternions (..., 4)."""
    p = np.asarray(position, dtype=np.float64)
    r = quat_xyzw_to_matrix(quat_xyzw)
    m = np.zeros((*p.shape[:-1], 4, 4))
    m[..., :3, :3] = r
    m[..., :3, 3] = p
    m[..., 3, 3] = 1.0
    return m


def xyz_yaw_to_transform(x: float, y: float, z: float, yaw_rad: float) -> F64:
    """A transform from a position and a rotation about world z (a seed hologram's pose)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return transform_from([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], [x, y, z])


def convert_positions(points: ArrayLike, source: SourceFrame, scale: float = 1.0) -> F64:
    """Positions (..., 3) from a source frame convention (and unit scale) to REP-103 metres."""
    p = np.asarray(points, dtype=np.float64) * scale
    return p @ _AXES[source].T


def convert_quaternions(q_xyzw: ArrayLike, source: SourceFrame) -> F64:
    """Orientations (..., 4) from a source frame convention to REP-103.

    A rotation R in the source frame is C R C^T in REP-103; for a proper axis map C the
    quaternion's vector part maps like a position, for a mirror it also flips sign.
    """
    q = np.asarray(q_xyzw, dtype=np.float64)
    c = _AXES[source]
    det = np.linalg.det(c)
    out = np.empty_like(q)
    out[..., :3] = det * (q[..., :3] @ c.T)
    out[..., 3] = q[..., 3]
    return out


def rotation_angle_deg(a2b: ArrayLike, c2d: ArrayLike) -> float:
    """Angle in degrees of the rotation between two transforms' rotation parts."""
    ra = np.asarray(a2b, dtype=np.float64)[:3, :3]
    rb = np.asarray(c2d, dtype=np.float64)[:3, :3]
    cos = (np.trace(ra.T @ rb) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))

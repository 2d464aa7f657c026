"""The serial kinematic chain of a robot and its vectorised kinematics.

A chain has ``n`` movable joints and ``n + 1`` segments: segment 0 is the base link's frame,
segment ``i`` is the frame of joint ``i``'s child link. Every link of the robot rides on
exactly one segment, at a fixed offset (links behind fixed joints, or behind joints that are
not on the chain, which stay at their zero position).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hgcli.arrays import F64 as F64  # noqa: PLC0414 (re-exported: its importers predate arrays)
from hgcli.errors import RobotError

JointType = Literal["revolute", "continuous", "prismatic"]


@dataclass(frozen=True)
class Geometry:
    """One visual or collision element of a link, as the URDF states it.

    ``kind`` is ``mesh`` (``path`` resolved on disk, ``scale`` per axis), ``box`` (``size``),
    ``cylinder`` (``radius``, ``length``) or ``sphere`` (``radius``); ``origin`` is
    geometry2link.
    """

    kind: Literal["mesh", "box", "cylinder", "sphere"]
    origin: F64
    path: Path | None = None
    uri: str | None = None
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 0.0
    length: float = 0.0
    rgba: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class JointSpec:
    """A movable joint of the chain with its limits (SI units: rad or m, per s, s², s³)."""

    name: str
    type: JointType
    parent: str
    child: str
    axis: F64
    lower: float
    upper: float
    max_velocity: float
    max_acceleration: float
    max_jerk: float


#: The Cartesian speed of hand guiding (ISO 10218-1's reduced speed), m/s: a configuration
#: may lower it, and raise it only with ``hgcli guide --unsafe-speed``.
HAND_GUIDING_SPEED_M_S = 0.25

@dataclass(frozen=True)
class RobotModel:
    """A robot description reduced to the chain hgcli guides.

    ``segment_origins[i]`` (n, 4, 4) maps joint i's frame (before its motion) into segment i's
    parent segment frame. ``link_segment[link]`` is the segment a link rides on and
    ``link_offset[link]`` its link2segment transform. ``cache_key``: the content key of
    the description in the robot cache (:mod:`hgcli.robot.cache`), None when it was not
    loaded through it; ``memo`` holds what is derived from the robot once per process
    (its link geometry as arrays: :mod:`hgcli.robot.geometry`).
    """

    name: str
    urdf_path: Path
    base_link: str
    tip_link: str
    joints: tuple[JointSpec, ...]
    segment_origins: F64
    link_segment: dict[str, int]
    link_offset: dict[str, F64]
    visuals: dict[str, tuple[Geometry, ...]]
    collisions: dict[str, tuple[Geometry, ...]]
    cartesian_speed_limit: float = HAND_GUIDING_SPEED_M_S
    cache_key: str | None = field(default=None, compare=False)
    memo: dict[str, object] = field(default_factory=dict, init=False, repr=False,
                                    compare=False)
    _axes: F64 = field(init=False, repr=False)
    _prismatic: NDArray[np.bool_] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        axes = np.array([j.axis for j in self.joints], dtype=np.float64).reshape(-1, 3)
        object.__setattr__(self, "_axes", axes)
        object.__setattr__(
            self, "_prismatic", np.array([j.type == "prismatic" for j in self.joints], bool)
        )

    # ---- sizes and limits -------------------------------------------------------------
    @property
    def dof(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def link_names(self) -> tuple[str, ...]:
        """Every link, ordered from the base outwards along the chain."""
        return tuple(sorted(self.link_segment, key=lambda n: self.link_segment[n]))

    @property
    def lower(self) -> F64:
        return np.array([j.lower for j in self.joints])

    @property
    def upper(self) -> F64:
        return np.array([j.upper for j in self.joints])

    @property
    def max_velocity(self) -> F64:
        return np.array([j.max_velocity for j in self.joints])

    @property
    def max_acceleration(self) -> F64:
        return np.array([j.max_acceleration for j in self.joints])

    @property
    def max_jerk(self) -> F64:
        return np.array([j.max_jerk for j in self.joints])

    @property
    def axes(self) -> F64:
        """Joint axes (n, 3), each a unit vector in its joint's frame."""
        return self._axes.copy()

    @property
    def is_prismatic(self) -> NDArray[np.bool_]:
        return self._prismatic.copy()

    def check_joints(self, q: ArrayLike, *, what: str = "joint values") -> F64:
        """Coerce joint values to float64 (..., n), or raise naming the expected count."""
        qa = np.asarray(q, dtype=np.float64)
        if qa.ndim == 0 or qa.shape[-1] != self.dof:
            got = 1 if qa.ndim == 0 else qa.shape[-1]
            raise RobotError(
                f"{what}: robot {self.name!r} has {self.dof} joints "
                f"({', '.join(self.joint_names)}), got {got} values"
            )
        if not np.all(np.isfinite(qa)):
            raise RobotError(f"{what}: values must be finite numbers")
        return qa

    def within_limits(self, q: ArrayLike, tol: float = 1e-9) -> NDArray[np.bool_]:
        qa = np.asarray(q, dtype=np.float64)
        ok: NDArray[np.bool_] = np.all(
            (qa >= self.lower - tol) & (qa <= self.upper + tol), axis=-1
        )
        return ok

    # ---- kinematics -------------------------------------------------------------------
    def _motion(self, q: F64) -> F64:
        """Per-joint motion transforms (..., n, 4, 4) for joint values (..., n)."""
        k = self._axes
        theta = np.where(self._prismatic, 0.0, q)
        s, c = np.sin(theta)[..., None, None], np.cos(theta)[..., None, None]
        kx = np.zeros((self.dof, 3, 3))
        kx[:, 0, 1], kx[:, 0, 2] = -k[:, 2], k[:, 1]
        kx[:, 1, 0], kx[:, 1, 2] = k[:, 2], -k[:, 0]
        kx[:, 2, 0], kx[:, 2, 1] = -k[:, 1], k[:, 0]
        kk = kx @ kx
        m = np.zeros((*q.shape, 4, 4))
        m[..., :3, :3] = np.eye(3) + s * kx + (1.0 - c) * kk
        m[..., :3, 3] = np.where(self._prismatic[:, None], k, 0.0) * q[..., None]
        m[..., 3, 3] = 1.0
        return m

    def segment_frames(self, q: ArrayLike) -> F64:
        """segment2base (..., n + 1, 4, 4) for joint values (..., n)."""
        qa = self.check_joints(q)
        motion = self._motion(qa)
        out = np.empty((*qa.shape[:-1], self.dof + 1, 4, 4))
        out[..., 0, :, :] = np.eye(4)
        current = out[..., 0, :, :]
        for i in range(self.dof):
            current = current @ self.segment_origins[i] @ motion[..., i, :, :]
            out[..., i + 1, :, :] = current
        return out

    def joint_frames(self, q: ArrayLike) -> F64:
        """joint2base (..., n, 4, 4): each joint's frame (origin on the axis, before motion)."""
        seg = self.segment_frames(q)
        out: F64 = seg[..., :-1, :, :] @ self.segment_origins
        return out

    def link_pose(self, q: ArrayLike, link: str) -> F64:
        """link2base (..., 4, 4) for one link."""
        if link not in self.link_segment:
            raise RobotError(f"robot {self.name!r} has no link {link!r}")
        seg = self.segment_frames(q)
        out: F64 = seg[..., self.link_segment[link], :, :] @ self.link_offset[link]
        return out

    def link_poses(self, q: ArrayLike) -> dict[str, F64]:
        """link2base for every link, each (..., 4, 4)."""
        seg = self.segment_frames(q)
        return {
            name: seg[..., self.link_segment[name], :, :] @ self.link_offset[name]
            for name in self.link_names
        }

    def fk(self, q: ArrayLike) -> F64:
        """tip2base (..., 4, 4)."""
        return self.link_pose(q, self.tip_link)

    def joint_axes_world(self, q: ArrayLike) -> tuple[F64, F64]:
        """Joint axis origins and unit directions in the base frame, each (..., n, 3)."""
        jf = self.joint_frames(q)
        origins = jf[..., :3, 3]
        dirs = np.einsum("...nij,nj->...ni", jf[..., :3, :3], self._axes)
        return origins, dirs

    def jacobian(self, q: ArrayLike, point_in_link: ArrayLike | None = None,
                 link: str | None = None) -> F64:
        """Geometric Jacobian (..., 6, n) of a point fixed to ``link`` (default: the tip).

        Rows 0–2 are linear velocity, rows 3–5 angular velocity, in the base frame. Joints
        beyond the link's segment have zero columns.
        """
        link = link or self.tip_link
        qa = self.check_joints(q)
        pose = self.link_pose(qa, link)
        local = np.zeros(3) if point_in_link is None else np.asarray(point_in_link, float)
        p = pose[..., :3, :3] @ local + pose[..., :3, 3]
        origins, dirs = self.joint_axes_world(qa)
        active = np.arange(self.dof) < self.link_segment[link]
        rev = ~self._prismatic & active
        lin = np.where(
            rev[:, None], np.cross(dirs, p[..., None, :] - origins), 0.0
        ) + np.where((self._prismatic & active)[:, None], dirs, 0.0)
        ang = np.where(rev[:, None], dirs, 0.0)
        out: F64 = np.concatenate([np.swapaxes(lin, -1, -2), np.swapaxes(ang, -1, -2)], -2)
        return out

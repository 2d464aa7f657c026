"""Zones: the convex region around each link where a hand takes hold of it.

A link's zone is the convex hull of its collision mesh with every face plane pushed out by
the margin. It is computed once, as half-space inequalities ``A p <= b`` (unit normals), and
stored in the frame of the chain segment the link rides on (the link frame times a fixed
offset), so testing a point per frame costs one rigid transform and one small
matrix-vector product per link. Pushing the planes out is the mitred offset of the hull:
it holds every point within the margin of the hull, and reaches a little further at
sharp edges.

Overlap rule: where zones overlap (at every joint), the **most distal link wins**, so a
hand at the elbow takes the forearm rather than the upper arm. The base link (which no
joint moves) has no zone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hgcli.arrays import I64
from hgcli.errors import GuidanceError
from hgcli.guidance._jit import jit
from hgcli.robot.model import F64, RobotModel


@dataclass(frozen=True)
class ZoneSet:
    """The zones of a robot's links, ordered from the base outwards.

    ``link_names`` (L,), ``segment`` (L,) the chain segment each rides on; ``normals`` (M, 3)
    and ``offsets`` (M,) the hull planes of every zone in its segment frame, not inflated;
    zone ``l`` owns rows ``start[l]:start[l + 1]``; ``margin`` the inflation in m.
    ``check_points`` (P, 3) in segment frames, on segments ``check_segment`` (P,): the
    corners of each link hull's bounding box (in its link frame) and the tip; the speed of
    every point of a link is at most the fastest of its corners (speed is convex in the point).
    """

    link_names: tuple[str, ...]
    segment: I64
    normals: F64
    offsets: F64
    start: I64
    margin: float
    check_points: F64
    check_segment: I64

    def __len__(self) -> int:
        return len(self.link_names)

    def contains(self, seg_frames: ArrayLike, points: ArrayLike, extra: float = 0.0) -> I64:
        """The zone index holding each point (P,) base frame, or -1; most distal wins.

        ``seg_frames`` (n + 1, 4, 4) from ``RobotModel.segment_frames(q)``.
        """
        frames = np.asarray(seg_frames, dtype=np.float64)
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        out = np.full(len(pts), -1, np.int64)
        for zone in range(len(self)):  # base outwards: later (more distal) zones overwrite
            seg = frames[self.segment[zone]]
            local = (pts - seg[:3, 3]) @ seg[:3, :3]
            rows = slice(self.start[zone], self.start[zone + 1])
            inside = np.all(local @ self.normals[rows].T <= self.offsets[rows]
                            + self.margin + extra, axis=1)
            out[inside] = zone
        return out


    def inside(self, seg_frames: ArrayLike, point: ArrayLike, zone: int,
               extra: float = 0.0) -> bool:
        """Is base-frame ``point`` (3,) in zone ``zone`` (grown by ``extra`` m)?"""
        seg = np.asarray(seg_frames, dtype=np.float64)[self.segment[zone]]
        local = (np.asarray(point, dtype=np.float64) - seg[:3, 3]) @ seg[:3, :3]
        rows = slice(self.start[zone], self.start[zone + 1])
        return bool(np.all(self.normals[rows] @ local <= self.offsets[rows] + self.margin
                           + extra))


def _hull_planes(vertices: F64, faces: NDArray[np.int64], normals: F64) -> tuple[F64, F64]:
    """Unique face planes (unit normal, offset) of a convex hull."""
    offsets = np.einsum("ij,ij->i", normals, vertices[faces[:, 0]])
    planes = np.concatenate([normals, offsets[:, None]], axis=1)
    _, keep = np.unique(np.round(planes, 6), axis=0, return_index=True)
    keep.sort()
    return normals[keep], offsets[keep]


def build_zones(robot: RobotModel, margin: float) -> ZoneSet:
    """Zones for every link that has geometry and moves (segment > 0)."""
    from hgcli.robot.geometry import robot_geometry

    names: list[str] = []
    segments: list[int] = []
    normals: list[F64] = []
    offsets: list[F64] = []
    corners: list[F64] = []
    corner_seg: list[int] = []
    for name in robot.link_names:
        seg = robot.link_segment[name]
        if seg == 0:
            continue
        hull = robot_geometry(robot).hulls.get(name)
        if hull is None or hull.normals is None:
            continue
        n_l, d_l = _hull_planes(hull.vertices, hull.faces, hull.normals)
        off = robot.link_offset[name]
        # n·p_link <= d with p_link = R^T (p_seg - t)  ⇔  (R n)·p_seg <= d + (R n)·t
        n_s = n_l @ off[:3, :3].T
        d_s = d_l + n_s @ off[:3, 3]
        lo, hi = hull.bounds
        box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
        names.append(name)
        segments.append(seg)
        normals.append(n_s)
        offsets.append(d_s)
        corners.append(box @ off[:3, :3].T + off[:3, 3])
        corner_seg.extend([seg] * len(box))
    if not names:
        raise GuidanceError(f"robot {robot.name!r} has no link geometry to make zones from",
                            hint="give the moving links collision or visual geometry")
    tip = robot.link_offset[robot.tip_link][:3, 3]
    corners.append(tip[None, :])
    corner_seg.append(robot.link_segment[robot.tip_link])
    start = np.cumsum([0] + [len(n) for n in normals]).astype(np.int64)
    return ZoneSet(
        link_names=tuple(names),
        segment=np.array(segments, np.int64),
        normals=np.ascontiguousarray(np.concatenate(normals)),
        offsets=np.ascontiguousarray(np.concatenate(offsets)),
        start=start,
        margin=float(margin),
        check_points=np.ascontiguousarray(np.concatenate(corners)),
        check_segment=np.array(corner_seg, np.int64),
    )


@jit
def inside_zone(p: F64, zone: int, seg: F64, zsegment: I64, normals: F64, offsets: F64,
                start: I64, margin: float) -> bool:
    """Is base-frame point ``p`` (3,) in zone ``zone``, its planes pushed out by ``margin``?

    ``seg`` (n + 1, 4, 4) segment2base at the current joint values.
    """
    f = seg[zsegment[zone]]
    d0, d1, d2 = p[0] - f[0, 3], p[1] - f[1, 3], p[2] - f[2, 3]
    x = f[0, 0] * d0 + f[1, 0] * d1 + f[2, 0] * d2
    y = f[0, 1] * d0 + f[1, 1] * d1 + f[2, 1] * d2
    z = f[0, 2] * d0 + f[1, 2] * d1 + f[2, 2] * d2
    for r in range(start[zone], start[zone + 1]):
        if normals[r, 0] * x + normals[r, 1] * y + normals[r, 2] * z > offsets[r] + margin:
            return False
    return True


@jit
def zone_containing(p: F64, seg: F64, zsegment: I64, normals: F64, offsets: F64, start: I64,
                    margin: float) -> int:
    """The most distal zone holding base-frame point ``p`` (3,), or -1."""
    for zone in range(zsegment.shape[0] - 1, -1, -1):
        if inside_zone(p, zone, seg, zsegment, normals, offsets, start, margin):
            return zone
    return -1

"""The cell the robot must keep clear of: the scan's surface as a distance field.

:func:`environment_points` samples the registered spatial mesh (:func:`sample_mesh`),
removes what is the robot itself at the seed pose (and its tool) and the scan's floating
fragments (:func:`floating_fragments`), and keeps what lies within the robot's reach
(:func:`reach_radius`); :class:`DistanceField` turns the points into a one-byte distance
transform read as a rigorous lower bound. :mod:`hgcli.guidance.collision` explains the
method.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64
from hgcli.frames import invert, transform_points
from hgcli.guidance.config import CollisionConfig
from hgcli.robot.model import RobotModel

if TYPE_CHECKING:
    from hgcli.session.model import SpatialMesh

FIELD_UNIT = 0.002  # m; the distance field's step


class DistanceField:
    """A lower bound of the distance to a point set, on a voxel grid, fast to build and query.

    Every point is rounded to its nearest grid node (``spacing`` apart, over the points'
    bounds padded by ``pad``); a Euclidean distance transform gives each node its
    distance to the nearest occupied node, and minus the rounding (√3·spacing/2) that is
    a lower bound of its distance to the points. A query point takes the best bound its
    cell's eight corners give (corner bound minus the distance to the corner, since a
    distance changes no faster than the point moves): never above the true distance, and
    below it by at most 2√3·spacing (6.9 cm at 2 cm; about half that on average, and
    less near flat surfaces: see tests/guidance/test_collision.py).
    Outside the grid the bound is ``pad``. ``cover`` (m): how far a point of the surface the
    points sample can be from the nearest point; subtracted, the bound holds for the
    surface. Building is one distance transform (a second
    or two for a room); a query is a compiled loop, microseconds for thousands of spheres.
    """

    def __init__(self, points: F64, spacing: float = 0.02, pad: float = 0.3,
                 cover: float = 0.0) -> None:
        from hgcli.guidance.collision_kernels import bound_field, squared_edt

        pts = np.asarray(points, np.float64).reshape(-1, 3)
        self.points = pts
        self.spacing = spacing
        self.pad = pad
        self.cover = cover
        self.unit = FIELD_UNIT
        self.empty = len(pts) == 0
        if self.empty:
            self.origin = np.zeros(3)
            self.field = np.full((2, 2, 2), 255, np.uint8)
            return
        self.origin = pts.min(axis=0) - pad
        dims = np.ceil((pts.max(axis=0) + pad - self.origin) / spacing).astype(np.int64) + 2
        occupied = np.zeros(tuple(int(d) for d in dims), bool)
        idx = np.rint((pts - self.origin) / spacing).astype(np.int64)
        occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        # One byte a node (a quarter of float32's memory: the check is bound by cache
        # misses), rounded down to FIELD_UNIT, capped at 255 units (0.51 m): still a bound.
        # The transform is a compiled separable one (exact, as scipy.ndimage's, and about
        # seven times faster on a cell's grid).
        # Squared distances beyond the cap's all give 255: the transform may leave them out.
        slack = 0.5 * np.sqrt(3.0) * spacing + cover
        limit = ((255.0 * FIELD_UNIT + slack) / spacing) ** 2 + 1.0
        self.field = bound_field(squared_edt(occupied, limit), spacing, slack, FIELD_UNIT)

    def distance(self, x: F64) -> F64:
        """The lower bound (k,) of the distance from each point (k, 3) to the point set."""
        from hgcli.guidance.collision_kernels import field_gaps

        xa = np.ascontiguousarray(x, np.float64).reshape(-1, 3)
        out = np.empty(len(xa))
        field_gaps(xa, np.zeros(len(xa)), np.arange(len(xa)), self.field, self.unit,
                   self.origin, self.spacing, self.pad, out, np.inf)
        return out


def sample_mesh(vertices: F64, faces: NDArray[np.int64], spacing: float) -> F64:
    """Points (P, 3) on a triangle mesh (the faces' vertices included) such that every
    point of the surface lies within ``spacing / √3`` of one: each triangle is cut into a
    regular grid of similar triangles whose longest edge is at most ``spacing`` (and a
    triangle's points are all within its longest edge / √3 of a corner). Without faces,
    the vertices are the points."""
    verts = np.asarray(vertices, np.float64)
    if len(faces) == 0:
        return verts.copy()
    tri = verts[np.asarray(faces)]
    longest = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    per = np.ceil(longest / spacing).astype(np.int64)
    out = [verts[np.unique(np.asarray(faces))]]
    for m in np.unique(per[per > 1]):
        sel = tri[per == m]
        i, j = np.meshgrid(np.arange(m + 1), np.arange(m + 1), indexing="ij")
        keep = (i + j) <= m
        a, b = (i[keep] / m)[None, :, None], (j[keep] / m)[None, :, None]
        pts = sel[:, None, 0] + a * (sel[:, None, 1] - sel[:, None, 0]) \
            + b * (sel[:, None, 2] - sel[:, None, 0])
        out.append(pts.reshape(-1, 3))
    return np.concatenate(out)


def nearest(points: F64, queries: F64, radius: float) -> F64:
    """The distance (q,) from each query (q, 3) to the nearest of ``points`` (p, 3) when
    below ``radius``, else ``inf``."""
    from hgcli.guidance.collision_kernels import nearest_within

    out = np.empty(len(queries))
    nearest_within(np.ascontiguousarray(points, np.float64),
                   np.ascontiguousarray(queries, np.float64), float(radius), out, False)
    return out


def near_any(points: F64, queries: F64, radius: float) -> NDArray[np.bool_]:
    """Whether each query (q, 3) has one of ``points`` (p, 3) closer than ``radius``."""
    from hgcli.guidance.collision_kernels import nearest_within

    out = np.empty(len(queries))
    nearest_within(np.ascontiguousarray(points, np.float64),
                   np.ascontiguousarray(queries, np.float64), float(radius), out, True)
    found: NDArray[np.bool_] = np.isfinite(out)
    return found


def floating_fragments(vertices: F64, faces: NDArray[np.int64], max_area_m2: float, *,
                       weld_m: float = 0.001, clear_m: float = 0.03,
                       ignore: NDArray[np.bool_] | None = None) -> NDArray[np.bool_]:
    """Which faces (F,) lie on a floating fragment: a connected piece of the mesh (faces
    sharing a vertex; vertices that round to the same point of a ``weld_m`` grid count as
    one, since a headset delivers its mesh in chunks with their own vertices) whose whole
    surface is below ``max_area_m2`` and which keeps more than ``clear_m`` from every
    larger piece.

    A depth sensor's spurious returns become such specks, floating free in front of real
    surfaces. Real things are meshed into what they stand on or hang from, so they join a
    large piece; a small piece that only touches one (a chunk's sliver at a seam the
    weld missed, a fixture meshed apart from its table) is kept. What is small and
    floats clear of everything, the scan does not resolve as an object anyway.
    ``ignore`` (V,): vertices whose triangles do not count as larger pieces here (the
    robot and what it carries: a speck beside the arm's cables is not part of the cell).
    """
    from hgcli.guidance.collision_kernels import components

    f = np.asarray(faces, np.int64)
    if len(f) == 0 or max_area_m2 <= 0:
        return np.zeros(len(f), bool)
    verts = np.asarray(vertices, np.float64)
    cells = np.round(verts / weld_m).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1     # one int64 per cell: fits for scans up to 2 km across
    _, welded = np.unique((cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2],
                          return_inverse=True)
    fw = welded.reshape(-1)[f]
    count, label = components(int(fw.max()) + 1, np.concatenate([fw[:, 0], fw[:, 1]]),
                              np.concatenate([fw[:, 1], fw[:, 2]]))
    tri = verts[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    piece = label[fw[:, 0]]
    small: NDArray[np.bool_] = np.bincount(piece, weights=area, minlength=count)[piece] \
        < max_area_m2
    if not np.any(small):
        return small
    # The gap from each small piece to the rest, as a lower bound: the rest sampled so
    # that its surface is within spacing / √3 of a sample; each small triangle by its
    # corners, edge midpoints and centroid, every point of it within half its longest
    # edge of one of those.
    cover = clear_m / np.sqrt(3.0)
    tri_s = tri[small]
    probes = np.concatenate([tri_s, 0.5 * (tri_s + np.roll(tri_s, 1, axis=1)),
                             tri_s.mean(axis=1, keepdims=True)], axis=1)   # (S, 7, 3)
    # only the larger pieces' triangles that can come that close (a vertex within
    # clear_m plus their longest edge of a probe) are sampled
    large = ~small
    if ignore is not None:
        large &= ~np.any(np.asarray(ignore, bool)[f], axis=1)
    if not np.any(large):
        return small
    rest = f[large]
    longest = float(np.max(np.linalg.norm(tri[large] - np.roll(tri[large], 1, axis=1),
                                          axis=2)))
    reach = near_any(probes.reshape(-1, 3), verts, clear_m + longest)
    rest = rest[np.any(reach[rest], axis=1)]
    if len(rest) == 0:
        return small
    half = 0.5 * np.max(np.linalg.norm(tri_s - np.roll(tri_s, 1, axis=1), axis=2), axis=1)
    # beyond this a probe's gap decides nothing: its piece keeps clear of the rest
    enough = 2.0 * clear_m + cover + float(half.max())
    near = nearest(sample_mesh(verts, rest, clear_m), probes.reshape(-1, 3),
                   enough).reshape(len(tri_s), 7).min(axis=1)
    gap = np.full(count, np.inf)
    np.minimum.at(gap, piece[small], near - cover - half)
    # a small piece that comes within clear_m of a larger one is part of the cell
    out: NDArray[np.bool_] = small & (gap[piece] > clear_m)
    return out


def prismatic_strokes(robot: RobotModel) -> F64:
    """How far (m, (n,)) each joint can move its child segment along its axis: a prismatic
    joint's larger limit in magnitude, 0 for a revolute one."""
    stroke = np.maximum(np.abs(robot.lower), np.abs(robot.upper))
    out: F64 = np.where(robot.is_prismatic, stroke, 0.0)
    return out


def reach_radius(robot: RobotModel) -> float:
    """A bound (m) on how far from the base origin any point of any link can get: the
    chain's offsets end to end (prismatic strokes included) plus the farthest collision
    geometry from its segment."""
    from hgcli.robot.geometry import robot_geometry

    chain = float(np.sum(np.linalg.norm(robot.segment_origins[:, :3, 3], axis=1))
                  + np.sum(prismatic_strokes(robot)))
    extent = 0.0
    for name, mesh in robot_geometry(robot).collision.items():
        off = robot.link_offset[name]
        pts = np.asarray(mesh.vertices) @ off[:3, :3].T + off[:3, 3]
        extent = max(extent, float(np.linalg.norm(pts, axis=1).max()))
    return chain + extent


def environment_points(mesh: SpatialMesh, robot: RobotModel, base2world: F64,
                       q_seed: F64, cfg: CollisionConfig) -> F64:
    """The scanned cell without the robot: points (P, 3) in the robot's base frame, only
    those the robot could come within the slow-down band of (the rest cannot matter)."""
    from hgcli.robot.geometry import sample_surface

    to_base = invert(np.asarray(base2world, np.float64))
    reach = reach_radius(robot) + cfg.margin_m + cfg.slowdown_m + 0.05
    verts = transform_points(to_base, mesh.vertices)
    faces = np.asarray(mesh.faces)
    surf, _, _ = sample_surface(robot, q_seed, 40000, kind="collision", seed=0)
    tip = robot.fk(np.asarray(q_seed, np.float64))[:3, 3]
    # Vertices no face uses are points of the cell too (a mesh can carry a point cloud).
    loose = np.ones(len(verts), bool)
    loose[faces.reshape(-1)] = False
    pts = verts[loose]
    if len(faces):
        # Fragments are what floats free of the cell once the robot (and what it carries)
        # is out of it: a speck beside the arm's cables touches only the robot's piece.
        own = near_any(surf, verts, cfg.robot_clearance_m)
        own |= np.linalg.norm(verts - tip, axis=1) <= cfg.tool_clearance_m
        faces = faces[~floating_fragments(verts, faces, cfg.fragment_area_m2, ignore=own)]
        near = np.linalg.norm(verts, axis=1) <= reach + 0.5  # keep faces that reach in
        faces = faces[np.any(near[faces], axis=1)]
        if len(faces):
            pts = np.concatenate([pts, sample_mesh(verts, faces, cfg.env_spacing_m)])
    pts = pts[np.linalg.norm(pts, axis=1) <= reach]
    keep = ~near_any(surf, pts, cfg.robot_clearance_m) \
        & (np.linalg.norm(pts - tip, axis=1) > cfg.tool_clearance_m)
    return np.asarray(pts[keep], np.float64)

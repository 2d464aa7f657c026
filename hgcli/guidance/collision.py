"""Collision awareness: keep every link a margin away from the scanned cell and each other.

Precomputed once per session, so that a clearance is one compiled call (about 20 to 40 µs
for the KR 5 on this machine, near a table):

- **Link spheres.** Each link's collision surface is sampled densely and thinned to one
  sphere centre per ``sphere_spacing_m`` voxel; all spheres of a link share the radius that
  reaches every dense sample (about 2.8 cm at 3 cm spacing). The spheres contain the
  surface, so a gap measured from them is never larger than the true one. (Few large
  spheres per link would be cheaper but protrude up to 14 cm beyond the KR 5's boxy links.)
  They are grouped twice, in clusters of about 40 and those in sub-clusters of about 8,
  each with a bounding sphere: a level is opened only where its bounding sphere could
  hold a gap below the band and below the best gap so far, so most spheres are never
  placed.
- **Environment.** The registered spatial mesh is sampled on its surface (``env_spacing_m``:
  every surface point lies within ``env_spacing_m / √3`` of a sample, which the field
  subtracts) and every sample within ``robot_clearance_m`` of the robot's own surface at
  the seed configuration is removed, and so are floating fragments (pieces of the mesh
  joined to nothing, with less surface than ``fragment_area_m2``: the depth sensor's
  specks, which otherwise hang around the arm like obstacles): what is left is the table,
  the walls, the fixtures.
  The points go into a :class:`DistanceField` (a distance transform on a 2 cm grid, read
  as a rigorous lower bound) in the robot's base frame; only points within the robot's
  reach are kept.
- **Self-collision pairs.** Links on adjacent chain segments are never checked (they touch
  at their joint); neither are pairs already within the margin at the reference
  configurations (the seed and all-zero poses), the rule the MoveIt Setup Assistant uses
  for its "adjacent" and "default" disabled pairs.

Per frame, :meth:`CollisionChecker.check` takes the current and the next joint target: free
above ``margin_m + slowdown_m``; inside the band and closing in, a speed factor that falls
linearly from 1 to 0 across the band (``slow``); a step that would end below the margin is
cut back to end at it (``stop``), with at most two clearances (the secant of the gap, then
a step the joints' lever arms prove safe). Opening the gap is never slowed.

:class:`CollisionScaler` is the command generator's ``speed_scaler`` hook, and it is what
makes the margin a property of the commands: every controller cycle it keeps certified
lower bounds of the gaps at the commanded position, to the cell and per group of link
pairs (a fresh clearance, or the last one minus how far the joints' lever arms let any
sphere have moved since: for a link pair, only the joints between its two links), and a
bound on how far any sphere can still travel, by the same joints, if the robot takes one
more cycle and then brakes within its acceleration and jerk limits. When a bound minus
its reach would fall below the margin it sets the speed scale to 0 (the generator brakes
at once), so the commanded positions never bring a checked gap below the margin. Inside
the band and closing in it lets the links move at the gap's factor of the Cartesian
speed limit, so the robot slows before it has to brake. Events:
``collision_slowdown`` / ``collision_stop``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64
from hgcli.frames import invert, transform_points
from hgcli.guidance.config import CollisionConfig
from hgcli.robot.model import RobotModel

if TYPE_CHECKING:
    from hgcli.session.artifacts import Event
    from hgcli.session.model import SpatialMesh

Status = Literal["free", "slow", "stop"]
CRAWL = 0.01   # speed scale (of the joint velocity limits) when backing out from the margin
MIN_SCALE = 1e-3   # the command generator brakes below this speed scale
EPISODE_NS = 250_000_000   # free this long before a slow-down counts as a new episode
FIELD_UNIT = 0.002  # m; the distance field's step
MEMO = 8           # clearances remembered per checker family (by joint values)


@dataclass(frozen=True)
class LinkSpheres:
    """Small spheres covering the links: centres (S, 3) in their segment's frame, radii (S,),
    segment (S,) the chain segment each rides on, link (S,) its index into ``names``."""

    centers: F64
    radii: F64
    segment: NDArray[np.int64]
    link: NDArray[np.int64]
    names: tuple[str, ...]


@dataclass(frozen=True)
class Clearance:
    """The smallest gap (m) at one configuration, and between what: ``link`` and ``other``
    (another link's name, or ``environment``); ``environment`` and ``links`` (m) are the
    smallest gap to the cell and between links (``inf`` where nothing is checked), and
    ``groups`` the smallest per group of link pairs that the same joints move against
    each other (:attr:`CollisionChecker.group_masks`)."""

    distance: float
    link: str
    other: str
    environment: float = float("inf")
    links: float = float("inf")
    groups: tuple[float, ...] = ()   # per group of link pairs (CollisionChecker.group_masks)


@dataclass(frozen=True)
class Verdict:
    """What :meth:`CollisionChecker.check` allows: ``q`` (n,) the (possibly cut back) target,
    ``factor`` the speed factor (1 free … 0 stopped), ``status``, and the clearance at ``q``."""

    q: F64
    factor: float
    status: Status
    clearance: Clearance


def link_spheres(robot: RobotModel, spacing: float = 0.03, seed: int = 0) -> LinkSpheres:
    """Cover each link's collision surface with spheres about ``spacing`` apart.

    The surface is sampled densely (one sample per ~ (spacing / 6)²), the samples are
    thinned to one centre per ``spacing`` voxel, and every sphere of a link gets the radius
    that reaches the farthest dense sample from its nearest centre, plus the dense samples'
    spacing: the spheres contain the surface, and a gap measured from them is a lower
    bound of the true gap.
    """
    from scipy.spatial import cKDTree

    from hgcli.robot.meshes import link_meshes

    centers, radii, segs, links = [], [], [], []
    names = robot.link_names
    for name, mesh in link_meshes(robot, "collision").items():
        count = int(np.clip(mesh.area / (spacing / 6.0) ** 2, 2000, 60000))
        dense = np.concatenate([np.asarray(mesh.vertices, np.float64),
                                np.asarray(mesh.sample(count, seed=seed), np.float64)])
        cell = np.floor(dense / spacing).astype(np.int64)
        _, inverse = np.unique(cell, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        sums = np.zeros((int(inverse.max()) + 1, 3))
        np.add.at(sums, inverse, dense)
        cent = sums / np.bincount(inverse)[:, None]
        reach, _ = cKDTree(cent).query(dense, k=1)
        offset = robot.link_offset[name]
        centers.append(cent @ offset[:3, :3].T + offset[:3, 3])
        # Pad by the dense samples' spacing: surface between samples is covered too.
        pad = float(np.sqrt(mesh.area / count))
        radii.append(np.full(len(cent), float(reach.max()) + pad))
        segs.append(np.full(len(cent), robot.link_segment[name], np.int64))
        links.append(np.full(len(cent), names.index(name), np.int64))
    return LinkSpheres(np.concatenate(centers), np.concatenate(radii), np.concatenate(segs),
                       np.concatenate(links), names)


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
        from scipy import ndimage
        from scipy.spatial import cKDTree

        pts = np.asarray(points, np.float64).reshape(-1, 3)
        self.points = pts
        self.spacing = spacing
        self.pad = pad
        self.cover = cover
        self.unit = FIELD_UNIT
        self.tree = cKDTree(pts) if len(pts) else None
        if self.tree is None:
            self.origin = np.zeros(3)
            self.field = np.full((2, 2, 2), 255, np.uint8)
            return
        self.origin = pts.min(axis=0) - pad
        dims = np.ceil((pts.max(axis=0) + pad - self.origin) / spacing).astype(np.int64) + 2
        occupied = np.zeros(tuple(int(d) for d in dims), bool)
        idx = np.rint((pts - self.origin) / spacing).astype(np.int64)
        occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        edt = ndimage.distance_transform_edt(~occupied, sampling=spacing)
        bound = np.maximum(edt - 0.5 * np.sqrt(3.0) * spacing - cover, 0.0)
        # One byte a node (a quarter of float32's memory: the check is bound by cache
        # misses), rounded down to FIELD_UNIT, capped at 255 units (0.51 m): still a bound.
        self.field = np.minimum(np.floor(bound / FIELD_UNIT), 255).astype(np.uint8)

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
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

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
    n = int(fw.max()) + 1
    edges = coo_matrix((np.ones(2 * len(fw), np.int8),
                        (np.concatenate([fw[:, 0], fw[:, 1]]),
                         np.concatenate([fw[:, 1], fw[:, 2]]))), shape=(n, n))
    count, label = connected_components(edges, directed=False)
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
    reach = cKDTree(probes.reshape(-1, 3)).query(
        verts, k=1, distance_upper_bound=clear_m + longest)[0]
    rest = rest[np.any(np.isfinite(reach)[rest], axis=1)]
    if len(rest) == 0:
        return small
    tree = cKDTree(sample_mesh(verts, rest, clear_m))
    near = tree.query(probes.reshape(-1, 3), k=1)[0].reshape(len(tri_s), 7).min(axis=1)
    half = 0.5 * np.max(np.linalg.norm(tri_s - np.roll(tri_s, 1, axis=1), axis=2), axis=1)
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
    from hgcli.robot.meshes import link_meshes

    chain = float(np.sum(np.linalg.norm(robot.segment_origins[:, :3, 3], axis=1))
                  + np.sum(prismatic_strokes(robot)))
    extent = 0.0
    for name, mesh in link_meshes(robot, "collision").items():
        off = robot.link_offset[name]
        pts = np.asarray(mesh.vertices) @ off[:3, :3].T + off[:3, 3]
        extent = max(extent, float(np.linalg.norm(pts, axis=1).max()))
    return chain + extent


def environment_points(mesh: SpatialMesh, robot: RobotModel, base2world: F64,
                       q_seed: F64, cfg: CollisionConfig) -> F64:
    """The scanned cell without the robot: points (P, 3) in the robot's base frame, only
    those the robot could come within the slow-down band of (the rest cannot matter)."""
    from scipy.spatial import cKDTree

    from hgcli.robot.meshes import sample_surface

    to_base = invert(np.asarray(base2world, np.float64))
    reach = reach_radius(robot) + cfg.margin_m + cfg.slowdown_m + 0.05
    verts = transform_points(to_base, mesh.vertices)
    faces = np.asarray(mesh.faces)
    surf, _, _ = sample_surface(robot, q_seed, 40000, kind="collision", seed=0)
    robot_tree = cKDTree(surf)
    tip = robot.fk(np.asarray(q_seed, np.float64))[:3, 3]
    # Vertices no face uses are points of the cell too (a mesh can carry a point cloud).
    loose = np.ones(len(verts), bool)
    loose[faces.reshape(-1)] = False
    pts = verts[loose]
    if len(faces):
        # Fragments are what floats free of the cell once the robot (and what it carries)
        # is out of it: a speck beside the arm's cables touches only the robot's piece.
        own = np.isfinite(robot_tree.query(verts, k=1,
                                           distance_upper_bound=cfg.robot_clearance_m)[0])
        own |= np.linalg.norm(verts - tip, axis=1) <= cfg.tool_clearance_m
        faces = faces[~floating_fragments(verts, faces, cfg.fragment_area_m2, ignore=own)]
        near = np.linalg.norm(verts, axis=1) <= reach + 0.5  # keep faces that reach in
        faces = faces[np.any(near[faces], axis=1)]
        if len(faces):
            pts = np.concatenate([pts, sample_mesh(verts, faces, cfg.env_spacing_m)])
    pts = pts[np.linalg.norm(pts, axis=1) <= reach]
    gap, _ = robot_tree.query(pts, k=1, distance_upper_bound=cfg.robot_clearance_m)
    keep = ~np.isfinite(gap) & (np.linalg.norm(pts - tip, axis=1) > cfg.tool_clearance_m)
    return np.asarray(pts[keep], np.float64)


class CollisionChecker:
    """Clearance of a configuration to the environment and between links.

    ``env_points`` (P, 3) in the base frame (None or empty: self-collision only), sampling a
    surface to within ``env_cover`` (m) (0: the points are the environment);
    ``reference_q`` configurations (k, n) whose close link pairs are not checked.
    ``lever`` (n,): for each joint, how far (m) any sphere centre moves at most per radian
    (per metre, prismatic) of that joint, at any configuration.
    """

    def __init__(self, robot: RobotModel, cfg: CollisionConfig | None = None,
                 env_points: F64 | None = None, *, reference_q: F64 | None = None,
                 spheres: LinkSpheres | None = None, env_cover: float = 0.0) -> None:
        from hgcli.guidance import collision_kernels

        self._k = collision_kernels
        self.robot = robot
        self.cfg = cfg or CollisionConfig()
        self._origins = np.ascontiguousarray(robot.segment_origins)
        self._axes = np.ascontiguousarray(robot.axes)
        self._prismatic = np.ascontiguousarray(robot.is_prismatic)
        self._seg = np.zeros((robot.dof + 1, 4, 4))
        self._memo: dict[bytes, Clearance] = {}
        self._env_big: NDArray[np.int64] = np.zeros(0, np.int64)
        raw = spheres or link_spheres(robot, self.cfg.sphere_spacing_m)
        self.threshold = self.cfg.margin_m + self.cfg.slowdown_m
        pts = np.zeros((0, 3)) if env_points is None else np.asarray(env_points, np.float64)
        self.env = DistanceField(pts, self.cfg.field_spacing_m, pad=self.threshold + 0.1,
                                 cover=env_cover)
        self._build_hierarchy(raw)
        sp = self.spheres
        self.lever = self._lever_arms()
        refs = [np.zeros(robot.dof)]
        if reference_q is not None:
            refs += list(np.atleast_2d(np.asarray(reference_q, np.float64)))
        # each link's chain segment (the pair selection and the pair groups use it)
        self._seg_of = seg_of = {int(li): int(sp.segment[sp.link == li][0])
                                 for li in np.unique(sp.link)}
        candidates = [(a, b) for a in seg_of for b in seg_of
                      if a < b and abs(seg_of[a] - seg_of[b]) > 1]
        self.pairs: list[tuple[int, int]] = []
        env_big = self._env_big
        self._env_big = np.zeros(0, np.int64)     # pair selection: links only
        for pair in candidates:
            self._use_pairs([pair])
            if all(self._gaps(q)[2] >= self.cfg.margin_m for q in refs):
                self.pairs.append(pair)
        self._env_big = env_big if self.env.tree is not None else np.zeros(0, np.int64)
        self._use_pairs(self.pairs if self.cfg.self_collision else [])
        self.checked_pairs = [(sp.names[a], sp.names[b]) for a, b in self.pairs]
        self.clearance(np.zeros(robot.dof))  # compile the kernels now, not in a frame

    def _build_hierarchy(self, raw: LinkSpheres) -> None:
        """Clusters (k-means, ~40 spheres) per link, sub-clusters (~8) per cluster; the
        spheres reordered so that each sub-cluster, and each cluster, is one range."""
        from scipy.cluster.vq import kmeans2

        def groups(points: F64, size: int, most: int) -> NDArray[np.int64]:
            k = int(np.clip(len(points) // size, 1, most))
            if k == 1:
                return np.zeros(len(points), np.int64)
            return np.asarray(kmeans2(points, k, seed=0, minit="++")[1], np.int64)

        def bound(idx: NDArray[np.int64]) -> tuple[F64, float]:
            c = raw.centers[idx].mean(axis=0)
            return c, float(np.max(np.linalg.norm(raw.centers[idx] - c, axis=1)
                                   + raw.radii[idx]))

        order: list[int] = []
        sub_c, sub_r, sub_seg, sub_start = [], [], [], [0]
        big_c, big_r, big_seg, big_link, big_start = [], [], [], [], [0]
        for li in np.unique(raw.link):
            idx = np.flatnonzero(raw.link == li)
            label = groups(raw.centers[idx], 40, 16)
            for lab in np.unique(label):
                members = idx[label == lab]
                c, r = bound(members)
                big_c.append(c)
                big_r.append(r)
                big_seg.append(int(raw.segment[members[0]]))
                big_link.append(int(li))
                sub_label = groups(raw.centers[members], 8, 8)
                for sl in np.unique(sub_label):
                    sub = members[sub_label == sl]
                    c, r = bound(sub)
                    sub_c.append(c)
                    sub_r.append(r)
                    sub_seg.append(int(raw.segment[sub[0]]))
                    order.extend(sub.tolist())
                    sub_start.append(len(order))
                big_start.append(len(sub_c))
        o = np.array(order, np.int64)
        self.spheres = LinkSpheres(np.ascontiguousarray(raw.centers[o]), raw.radii[o].copy(),
                                   raw.segment[o].copy(), raw.link[o].copy(), raw.names)
        self._sub_c = np.array(sub_c)
        self._sub_r = np.array(sub_r)
        self._sub_seg = np.array(sub_seg, np.int64)
        self._sub_start = np.array(sub_start, np.int64)
        self._big_c = np.array(big_c)
        self._big_r = np.array(big_r)
        self._big_seg = np.array(big_seg, np.int64)
        self._big_link = np.array(big_link, np.int64)
        self._big_start = np.array(big_start, np.int64)
        # The base stands on the table and the first link turns in place above it: what
        # the scan saw around them at the seed pose is their own surroundings.
        self._env_big = np.flatnonzero(self._big_seg >= self.cfg.env_from_segment)
        self._x = np.zeros_like(self.spheres.centers)
        self._xs = np.zeros_like(self._sub_c)
        self._xb = np.zeros_like(self._big_c)
        self._stamp = np.zeros(len(self._sub_c), np.int64)

    def _lever_arms(self) -> F64:
        """For each joint k, the farthest any sphere centre riding on a segment after it can
        be from its axis, at any configuration. In the frame of the segment joint k moves
        (k + 1) its axis is fixed: a centre on that segment is its own distance from the
        axis; a centre farther out is at most the next joint's origin's distance from the
        axis, plus the offsets of the joints after that end to end and the strokes of the
        prismatic joints between, plus the centre's distance from its own segment's
        origin. (Measuring from the joint's origin instead
        of its axis gave the KR 5's A4, whose axis runs along the forearm to the wrist,
        0.73 m instead of 0.11: a spinning wrist then looked as fast as a swinging arm.)"""
        sp = self.spheres
        n = self.robot.dof
        shift = self._origins[:, :3, 3]
        offsets = np.linalg.norm(shift, axis=1)
        # a prismatic joint between lengthens the chain by its stroke
        stroke = prismatic_strokes(self.robot)
        offsets_after = offsets + stroke
        local = np.linalg.norm(sp.centers, axis=1)
        lever = np.zeros(n)
        for k in range(n):
            if self._prismatic[k]:
                lever[k] = 1.0
                continue
            axis = self._axes[k] / np.linalg.norm(self._axes[k])

            def off_axis(v: F64, a: F64 = axis) -> F64:
                return np.asarray(np.linalg.norm(v - np.outer(v @ a, a), axis=1))

            own = sp.segment == k + 1
            far = sp.segment > k + 1
            best = float(np.max(off_axis(sp.centers[own]))) if np.any(own) else 0.0
            if np.any(far) and k + 1 < n:
                start = float(off_axis(shift[k + 1][None])[0])
                between = np.array([offsets_after[k + 2:s].sum() + stroke[k + 1]
                                    for s in range(n + 1)])
                best = max(best, float(np.max(start + between[sp.segment[far]]
                                              + local[far])))
            lever[k] = best
        return lever

    def _use_pairs(self, pairs: list[tuple[int, int]]) -> None:
        """Check these link pairs; pairs between the same two chain segments' joints form
        a group (``group_masks`` (G, n): the joints that move its two links against each
        other, those from the nearer link's segment up to the farther's)."""
        pair_span = [tuple(sorted((self._seg_of[a], self._seg_of[b]))) for a, b in pairs]
        spans = sorted(set(pair_span))
        masks = np.zeros((len(spans), self.robot.dof), bool)
        for g, (lo, hi) in enumerate(spans):
            masks[g, lo:hi] = True
        pa, pb = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
        group = [np.zeros(0, np.int64)]
        for (la, lb), span in zip(pairs, pair_span, strict=True):
            ca = np.flatnonzero(self._big_link == la)
            cb = np.flatnonzero(self._big_link == lb)
            pa.append(np.repeat(ca, len(cb)))
            pb.append(np.tile(cb, len(ca)))
            group.append(np.full(len(ca) * len(cb), spans.index(span), np.int64))
        self._pa, self._pb = np.concatenate(pa), np.concatenate(pb)
        self._pair_group = np.concatenate(group)
        self.group_masks = masks
        self._group_best = np.zeros(len(spans))

    def _gaps(self, q: F64, upto: float | None = None) -> tuple[float, int, float, int, int]:
        """(environment gap, sphere, link gap, sphere, sphere) at ``q`` (n,); -1 for none.
        Gaps at or above ``upto`` (default the band's top) are bounds only."""
        sp, f = self.spheres, self.env
        return self._k.clearance_kernel(
            np.ascontiguousarray(q, dtype=np.float64), self._origins, self._axes,
            self._prismatic, self._seg, sp.centers, sp.radii, sp.segment,
            self._sub_c, self._sub_r, self._sub_seg, self._sub_start,
            self._big_c, self._big_r, self._big_seg, self._big_start,
            self._env_big, self._pa, self._pb, self._pair_group, self._group_best,
            f.field, f.unit, f.origin, f.spacing, f.pad,
            self.threshold if upto is None else upto, self._x, self._xs, self._xb,
            self._stamp)

    def centers(self, q: F64) -> F64:
        """Sphere centres (S, 3) in the base frame at ``q`` (n,), in ``spheres``' order."""
        out = np.zeros_like(self.spheres.centers)
        self._k.segments(np.ascontiguousarray(q, dtype=np.float64), self._origins, self._axes,
                         self._prismatic, self._seg)
        self._k.place(self._seg, self.spheres.centers, self.spheres.segment, out)
        return out

    def clearance(self, q: F64, upto: float | None = None) -> Clearance:
        """The smallest gap (m) between a link and the environment or another link; exact
        (to the spheres and the field) below ``upto`` (default ``margin_m + slowdown_m``),
        a lower bound above."""
        qa = np.ascontiguousarray(q, dtype=np.float64)
        key = qa.tobytes() + (b"" if upto is None else str(upto).encode())
        hit = self._memo.get(key)
        if hit is not None:
            return hit
        env, ke, links, ka, kb = self._gaps(qa, upto)
        groups = tuple(self._group_best.tolist())
        names, link = self.spheres.names, self.spheres.link
        if ka >= 0 and links < env:
            out = Clearance(float(links), names[link[ka]], names[link[kb]], float(env),
                            float(links), groups)
        elif ke >= 0:
            out = Clearance(float(env), names[link[ke]], "environment", float(env),
                            float(links), groups)
        else:
            out = Clearance(float("inf"), "", "", groups=groups)
        # The last few results, shared with the forks: the command loop asks for the
        # target the frame worker has just checked (dict operations are atomic).
        if len(self._memo) >= MEMO:
            self._memo.clear()
        self._memo[key] = out
        return out

    def fork(self) -> CollisionChecker:
        """The same checker with its own scratch buffers, for another thread (the frame
        worker and the command loop each check; the remembered clearances are shared)."""
        import copy

        twin = copy.copy(self)
        for name in ("_x", "_xs", "_xb", "_stamp", "_seg", "_group_best"):
            setattr(twin, name, np.zeros_like(getattr(self, name)))
        return twin

    @classmethod
    def for_session(cls, robot: RobotModel, mesh: SpatialMesh, base2world: F64, q_seed: F64,
                    cfg: CollisionConfig | None = None) -> CollisionChecker:
        """A checker for a session's registered spatial mesh, the robot's surface removed."""
        cfg = cfg or CollisionConfig()
        q = np.asarray(q_seed, np.float64)
        env = environment_points(mesh, robot, np.asarray(base2world, np.float64), q, cfg)
        cover = cfg.env_spacing_m / np.sqrt(3.0) if len(mesh.faces) else 0.0
        return cls(robot, cfg, env, reference_q=q[None], env_cover=float(cover))

    def factor(self, distance: float) -> float:
        """Speed factor at a clearance: 1 above the band, linear to 0 at the margin."""
        return float(np.clip((distance - self.cfg.margin_m) / self.cfg.slowdown_m, 0.0, 1.0))

    def moved(self, q_a: F64, q_b: F64) -> float:
        """A bound (m) on how far any sphere centre moves from ``q_a`` to ``q_b`` (n,)."""
        return float(self.lever @ np.abs(np.asarray(q_b, np.float64)
                                         - np.asarray(q_a, np.float64)))

    def check(self, q_now: F64, q_next: F64, now: Clearance | None = None) -> Verdict:
        """Allow, slow or cut back the step from ``q_now`` to ``q_next`` (each (n,)).

        None when ``now`` less how far the step can move any sphere (:meth:`moved`) is still
        at or above the margin: the step is allowed with that as its clearance (a lower
        bound, like a fresh one; ``slow`` with its factor inside the band). Otherwise at
        most two clearances besides ``now``'s: at ``q_next``, and when that is below the
        margin at the secant of the gap; if that is below too, the step is cut to where
        the lever arms prove every gap stays above the margin."""
        qn, qx = np.asarray(q_now, np.float64), np.asarray(q_next, np.float64)
        now = now or self.clearance(qn)
        m = self.cfg.margin_m
        moved = self.moved(qn, qx)
        carried = now.distance - moved
        if carried >= m:
            cl = Clearance(carried, now.link, now.other, now.environment - moved,
                           now.links - moved)
            if carried >= self.threshold:
                return Verdict(qx, 1.0, "free", cl)
            return Verdict(qx, self.factor(carried), "slow", cl)
        nxt = self.clearance(qx)
        if nxt.distance >= now.distance - 1e-12 or nxt.distance >= m + self.cfg.slowdown_m:
            return Verdict(qx, 1.0, "free", nxt)
        if nxt.distance >= m:
            return Verdict(qx, self.factor(nxt.distance), "slow", nxt)
        if now.distance < m:
            return Verdict(qn.copy(), 0.0, "stop", now)
        # The gap along the step is close to linear over one frame: aim at the margin by
        # the secant; if the field's steps make that miss, take the proven part of the step.
        s_try = (now.distance - m) / max(now.distance - nxt.distance, 1e-12)
        cl = self.clearance(qn + s_try * (qx - qn))
        if cl.distance >= m:
            return Verdict(qn + s_try * (qx - qn), 0.0, "stop", cl)
        # Links move at most 2 x moved() apart, or moved() against the cell.
        spare_env = now.environment - m
        spare_links = (now.links - m) / 2.0
        s_safe = min(spare_env, spare_links) / max(self.moved(qn, qx), 1e-12)
        s_safe = float(np.clip(s_safe, 0.0, s_try))
        q_cut = qn + s_safe * (qx - qn)
        return Verdict(q_cut, 0.0, "stop", self.clearance(q_cut) if s_safe > 0 else now)


class CollisionScaler:
    """The ``speed_scaler`` hook of the command generator:
    ``(t_ns, q, dq, ddq=None, target=None) -> factor`` in [0, 1] for the next cycle.

    Called every controller cycle with the commanded position ``q``, velocity ``dq`` and,
    where the driver has them, the acceleration ``ddq`` and the generator's target (all
    (n,)). It keeps **certified gaps** at the commanded position, to the cell and for
    each group of link pairs: the larger of a fresh clearance and the last certified gap
    minus how far the lever arms let any sphere have moved since (between two links only
    the joints between them move one against the other, so a pair's gap is charged only
    their motion). They never exceed the true gaps. Fresh clearances are taken every
    ``recheck_s`` inside the band and whenever the certified gaps alone would stop the
    robot; far from everything not until a certified gap could have reached the band.

    ``reach`` (:func:`~hgcli.guidance.collision_kernels.motion_bounds`) bounds how far any
    sphere can travel in one more cycle plus a brake from the state after it, within
    ``max_acceleration`` and ``max_jerk`` (n,), by the same joints per gap. **Stop
    rule**: when a certified gap minus its reach is below the margin (closing in: below
    the margin plus ``hold_m``), the factor is 0 and the generator brakes. So no commanded
    position brings a certified gap below the margin: the cycle that chose not to brake
    proved the brake after it safe (by induction from the start, if that is outside the
    margin). Without ``ddq`` the acceleration is bounded from the last two velocities
    (plus the jerk limit over a cycle; the limit itself after a gap in the calls).

    Closing in or not: toward a target that is nearer to everything; without a target,
    any motion in the band counts as closing in (so backing out from a stop goes by short
    crawls from rest: drivers should pass the target). Inside the band and closing in, the
    factor lets the fastest link point move at most the gap's factor
    (:meth:`CollisionChecker.factor`) of the Cartesian limit (measured at
    ``speed_points``; in steps of 2^(1/8), since a new factor is a new plan). An
    approach so stops at ``hold_m`` (5 mm) above the margin; moving away from there goes
    at a crawl (``CRAWL`` of the speed limits), whose brake that distance covers, until
    the gap has grown.
    ``events`` collects ``collision_slowdown`` and ``collision_stop`` (one each per
    episode); ``min_clearance`` the smallest certified gap at a commanded position,
    ``where`` between what.
    """

    def __init__(self, checker: CollisionChecker, *, max_velocity: F64,
                 max_acceleration: F64, max_jerk: F64, cycle_s: float,
                 cartesian_limit_m_s: float = 0.25, recheck_s: float = 0.012,
                 hold_m: float = 0.005,
                 speed_points: tuple[F64, NDArray[np.int64]] | None = None) -> None:
        self.checker = checker
        self.vmax = np.asarray(max_velocity, np.float64)
        self.cartesian_limit = float(cartesian_limit_m_s)
        # Points (P, 3) in their segments' frames (P,) whose speed bounds every link
        # point's (ZoneSet.check_points): the slow-down measures the links' speed by them,
        # else by the lever arms (two to three times the real speed of a guided arm).
        self._speed_pts = None if speed_points is None else (
            np.ascontiguousarray(speed_points[0], np.float64),
            np.ascontiguousarray(speed_points[1], np.int64))
        self.amax = np.asarray(max_acceleration, np.float64)
        self.jmax = np.asarray(max_jerk, np.float64)
        self.dt = float(cycle_s)
        self.recheck_ns = int(recheck_s * 1e9)
        self.hold = hold_m
        self._upto = checker.threshold + 0.05
        self.events: list[Event] = []
        self.min_clearance = np.inf
        self.where = ("", "")
        self.checks = 0
        self.brakes = 0
        # Certified gaps at the last commanded position: to the cell (row 0, all joints
        # move it) and per group of link pairs (only the joints between them do).
        self._masks = np.vstack([np.ones((1, len(self.amax)), bool), checker.group_masks])
        self._gaps = np.full(len(self._masks), -np.inf)
        self._moved = np.zeros(len(self._masks))
        self._reach = np.zeros(len(self._masks))
        self._where_env = ("", "environment")
        self._where_links = ("", "")
        self._q_prev: F64 | None = None
        self._v_prev = np.zeros(len(self.amax))
        self._t_prev = -1
        self._fresh_ns = -(1 << 62)
        self._fresh = np.inf      # the last fresh clearance
        self._state: Status = "free"
        self._free_ns = -(1 << 62)
        self._episode = {"slow": False, "stop": False}
        self._target_gap: tuple[list[float], float] | None = None
        n = len(self.amax)
        self._zero = np.zeros(n)
        # load the compiled bound now, not in the first controller cycle
        checker._k.scaler_bounds(self._zero, self._zero, self._zero, False, 0.0,
                                 np.zeros(n), np.zeros(n), checker.lever, self.vmax,
                                 self.amax, self.jmax, self.dt, self._masks,
                                 np.zeros(len(self._masks)), np.zeros(len(self._masks)))
        self.link_speed(self._zero, self._zero + 1e-3)

    @property
    def _env(self) -> float:
        return float(self._gaps[0])

    @property
    def _links(self) -> float:
        return float(self._gaps[1:].min()) if len(self._gaps) > 1 else float("inf")

    @classmethod
    def for_guide(cls, checker: CollisionChecker, robot: RobotModel, *,
                  velocity_scale: float, acceleration_scale: float, jerk_scale: float,
                  cycle_ns: int, cartesian_limit_m_s: float = 0.25,
                  speed_points: tuple[F64, NDArray[np.int64]] | None = None
                  ) -> CollisionScaler:
        """A scaler for a command generator with the robot's limits times the scales."""
        return cls(checker, max_velocity=robot.max_velocity * velocity_scale,
                   cartesian_limit_m_s=cartesian_limit_m_s,
                   max_acceleration=robot.max_acceleration * acceleration_scale,
                   max_jerk=robot.max_jerk * jerk_scale, cycle_s=cycle_ns * 1e-9,
                   speed_points=speed_points)

    def link_speed(self, q: F64, dq: F64) -> float:
        """The fastest link point's speed (m/s) at ``q`` moving at ``dq`` (n,); without
        speed points the lever arms' bound on it."""
        if self._speed_pts is None:
            return float(self.checker.lever @ np.abs(dq))
        from hgcli.guidance.speed import max_point_speeds

        ch = self.checker
        return float(max_point_speeds(q[None], dq[None], ch._origins, ch._axes,
                                      ch._prismatic, *self._speed_pts)[0])

    def _refresh(self, t_ns: int, q: F64) -> None:
        self.checks += 1
        # exact a little above the band: a bound at its edge would hold a motion whose
        # reach is large at full speed
        cl = self.checker.clearance(q, self._upto)
        self._fresh = cl.distance
        self._fresh_ns = t_ns
        if cl.environment >= self._env:
            self._gaps[0] = cl.environment
            if cl.other == "environment":
                self._where_env = (cl.link, cl.other)
        if cl.links >= self._links and cl.other != "environment":
            self._where_links = (cl.link, cl.other)
        if len(cl.groups):
            np.maximum(self._gaps[1:], cl.groups, out=self._gaps[1:])

    def _target_opens(self, q: F64, target: F64 | None) -> bool:
        """Whether the target is farther from everything than ``q`` (one clearance per
        new target)."""
        if target is None:
            return False
        tl = np.asarray(target, np.float64).tolist()
        if self._target_gap is None or self._target_gap[0] != tl:
            self._target_gap = (tl, self.checker.clearance(np.asarray(tl)).distance)
        return self._target_gap[1] > self._fresh + 1e-6

    def __call__(self, t_ns: int, q: F64, dq: F64, ddq: F64 | None = None,
                 target: F64 | None = None) -> float:
        ch = self.checker
        m = ch.cfg.margin_m
        qa = np.ascontiguousarray(q, np.float64)
        va = np.ascontiguousarray(dq, np.float64)
        if self._q_prev is None:
            self._q_prev = qa.copy()
        if self._t_prev >= 0:
            span = (t_ns - self._t_prev) * 1e-9
        else:
            # The generator starts at rest: from rest (velocity 0 = the zeros it had) the
            # acceleration bound is the jerk over one cycle; moving, the limit.
            span = 0.0 if np.any(va) else self.dt
        ratio, at_rest = ch._k.scaler_bounds(
            qa, va, self._zero if ddq is None else np.ascontiguousarray(ddq, np.float64),
            ddq is not None, span if 0.0 < span <= 1.5 * self.dt else 0.0, self._q_prev,
            self._v_prev, ch.lever, self.vmax, self.amax, self.jmax, self.dt, self._masks,
            self._moved, self._reach)
        self._t_prev = t_ns
        self._gaps -= self._moved
        gap = float(self._gaps.min())
        spare = float((self._gaps - self._reach).min())
        hold = m + self.hold
        if spare < ch.threshold and (spare < hold or t_ns - self._fresh_ns >= self.recheck_ns):
            self._refresh(t_ns, qa)
            gap = float(self._gaps.min())
            spare = float((self._gaps - self._reach).min())
        if gap < self.min_clearance:
            self.min_clearance = gap
            self.where = self._where_env if self._env <= self._links else self._where_links
        # Without a target any motion in the band may close in (the field's reading steps
        # by millimetres between cells, too much to tell a direction by); from rest it may
        # start (the reach of one cycle from rest is below a micrometre).
        closing = (not self._target_opens(qa, target) if target is not None
                   else not at_rest)
        if spare < (hold if closing else m):
            if gap < m and not closing and self._fresh_ns == t_ns:
                # Started inside the margin (nothing else gets there): only backing out.
                self._set(t_ns, "slow", gap)
                return CRAWL
            self.brakes += 1
            self._set(t_ns, "stop", gap)
            return 0.0
        if spare < hold:
            # Moving away from where an approach stopped (``hold_m`` above the margin): at
            # a crawl, whose brake the hold distance covers, until the gap has grown.
            self._set(t_ns, "slow", gap)
            return CRAWL
        if gap >= ch.threshold or not closing or at_rest:
            self._set(t_ns, "free", gap)
            return 1.0
        # Closing in inside the band, the links may move at most the gap's factor of the
        # Cartesian limit. The scale multiplies the joint velocity limits, which that limit
        # keeps far above the speeds guiding uses: find the share of them at which the
        # motion's direction (the fastest joint at ``ratio`` of its limit) reaches that
        # speed. A fixed share would not do: one joint's share means 1.6 m/s of link speed
        # for the KR 5's A1 and 0.1 m/s for its wrist.
        speed = self.link_speed(qa, va)
        allowed = ch.factor(gap) * self.cartesian_limit
        share = ratio * allowed / speed if speed > 0.0 else 1.0
        scale = min(share, 1.0)
        if scale >= MIN_SCALE:  # steps of 2^(1/8): a new scale is a new plan, not every cycle
            scale = 2.0 ** (math.floor(8.0 * math.log2(scale)) / 8.0)
        # below the generator's smallest scale it brakes: that is a stop
        self._set(t_ns, "stop" if scale < MIN_SCALE else "slow", gap)
        return scale

    def _set(self, t_ns: int, state: Status, gap: float) -> None:
        """Track the state; one ``collision_slowdown`` and at most one ``collision_stop``
        per episode (an episode ends after ``EPISODE_NS`` free: held at the margin the
        robot brakes and moves off again many times)."""
        from hgcli.session.artifacts import Event

        if state == self._state:
            return
        was = self._state
        self._state = state
        if state == "free":
            self._free_ns = t_ns
            return
        if was == "free" and t_ns - self._free_ns >= EPISODE_NS:
            self._episode = {"slow": False, "stop": False}
        if self._episode[state]:
            return
        self._episode[state] = True
        link, other = self._where_env if self._env <= self._links else self._where_links
        kind = "collision_stop" if state == "stop" else "collision_slowdown"
        self.events.append(Event(t_ns, kind, -1, link, f"{gap * 1e3:.0f} mm from {other}"))

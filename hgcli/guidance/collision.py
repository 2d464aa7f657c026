"""Collision awareness: keep every link a margin away from the scanned cell and each other.

Precomputed once per session, so that the per-frame check is two compiled loops (about
0.1 ms for the KR 5 on this machine):

- **Link spheres.** Each link's collision surface is sampled densely and thinned to one
  sphere centre per ``sphere_spacing_m`` voxel; all spheres of a link share the radius that
  reaches every dense sample (about 2.5 cm at 3 cm spacing). The spheres contain the
  surface, so a gap measured from them is never larger than the true one. (Few large
  spheres per link would be cheaper but protrude up to 14 cm beyond the KR 5's boxy links.)
- **Environment.** The registered spatial mesh is sampled on its surface (``env_spacing_m``)
  and every sample within ``robot_clearance_m`` of the robot's own surface at the seed
  configuration is removed: what is left is the table, the walls, the fixtures. The points
  go into a :class:`DistanceField` (a distance transform on a 2 cm grid, read as a
  rigorous lower bound) in the robot's base frame; only points within the robot's reach
  are kept.
- **Self-collision pairs.** Links on adjacent chain segments are never checked (they touch
  at their joint); neither are pairs already within the margin at the reference
  configurations (the seed and all-zero poses), the rule the MoveIt Setup Assistant uses
  for its "adjacent" and "default" disabled pairs. Spheres are grouped in clusters with
  bounding spheres; only cluster pairs within the band are compared sphere by sphere.

Per step, :meth:`CollisionChecker.check` takes the current and the next joint target. The
clearance (smallest sphere-to-environment or sphere-to-sphere gap) decides: free above
``margin_m + slowdown_m``; inside the band and closing in, a speed factor falls linearly
from 1 to 0 across the band (``slow``); a step that would end below the margin is cut back
(the secant of the gap, halved until it holds) to end at the margin (``stop``). Motion
that opens the gap is never slowed, so the user can always back out.

:class:`CollisionScaler` is the command generator's ``speed_scaler`` hook: every controller
cycle it multiplies the velocity limits by that factor when the commanded motion closes
in (so the robot really slows, within its acceleration and jerk limits), and records
``collision_slowdown`` / ``collision_stop`` events. Far from everything it skips cycles: a
gap can shrink at most by twice the Cartesian speed limit per second.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from hgcli.errors import ConfigError
from hgcli.frames import invert, transform_points
from hgcli.robot.model import RobotModel

if TYPE_CHECKING:
    from hgcli.session.artifacts import Event
    from hgcli.session.model import SpatialMesh

F64 = NDArray[np.float64]
Status = Literal["free", "slow", "stop"]


@dataclass(frozen=True)
class CollisionConfig:
    """The ``[guide.collision]`` keys (metres); off unless ``enabled`` (``--collision``).

    ``margin_m``: the closest a link may come to the cell or another link;
    ``slowdown_m``: the band above the margin in which motion is slowed;
    ``robot_clearance_m``: mesh within this distance of the robot at the seed pose is the
    robot itself (with the cables on it); ``tool_clearance_m``: mesh within this distance
    of the tip at the seed pose is a tool the URDF lacks (a torch, a gripper) and is
    removed too (better: put the tool in the URDF);
    ``env_spacing_m``: sampling step of the spatial mesh;
    ``sphere_spacing_m``: spacing of the small spheres that cover each link's surface;
    ``field_spacing_m``: voxel size of the distance fields;
    ``env_from_segment``: links on chain segments below this are not checked against the
    environment (default 2: the base and the first link, the KR 5's turntable, which only
    turns in place above its own footprint).
    """

    enabled: bool = False
    margin_m: float = 0.05
    slowdown_m: float = 0.10
    robot_clearance_m: float = 0.12
    tool_clearance_m: float = 0.25
    env_spacing_m: float = 0.02
    sphere_spacing_m: float = 0.03
    field_spacing_m: float = 0.02
    self_collision: bool = True
    env_from_segment: int = 2
    bisection_steps: int = 6

    def validate(self) -> None:
        if self.tool_clearance_m < 0:
            raise ConfigError("[guide] collision.tool_clearance_m must not be negative")
        for key in ("margin_m", "slowdown_m", "robot_clearance_m", "env_spacing_m",
                    "sphere_spacing_m", "field_spacing_m"):
            value = getattr(self, key)
            if not value > 0:
                raise ConfigError(f"[guide] collision.{key} must be positive, got {value}")
        if self.bisection_steps < 1:
            raise ConfigError("[guide] collision.bisection_steps must be at least 1")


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
    (another link's name, or ``environment``)."""

    distance: float
    link: str
    other: str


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
    Outside the grid the bound is ``pad``. Building is one distance transform (a second
    or two for a room); a query is a compiled loop, microseconds for thousands of spheres.
    """

    def __init__(self, points: F64, spacing: float = 0.02, pad: float = 0.3) -> None:
        from scipy import ndimage
        from scipy.spatial import cKDTree

        pts = np.asarray(points, np.float64).reshape(-1, 3)
        self.points = pts
        self.spacing = spacing
        self.pad = pad
        self.tree = cKDTree(pts) if len(pts) else None
        if self.tree is None:
            self.origin = np.zeros(3)
            self.field = np.full((2, 2, 2), np.inf, np.float32)
            return
        self.origin = pts.min(axis=0) - pad
        dims = np.ceil((pts.max(axis=0) + pad - self.origin) / spacing).astype(np.int64) + 2
        occupied = np.zeros(tuple(int(d) for d in dims), bool)
        idx = np.rint((pts - self.origin) / spacing).astype(np.int64)
        occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        edt = ndimage.distance_transform_edt(~occupied, sampling=spacing)
        self.field = np.maximum(edt - 0.5 * np.sqrt(3.0) * spacing, 0.0).astype(np.float32)

    def distance(self, x: F64) -> F64:
        """The lower bound (k,) of the distance from each point (k, 3) to the point set."""
        from hgcli.guidance.collision_kernels import field_gaps

        xa = np.ascontiguousarray(x, np.float64).reshape(-1, 3)
        out = np.empty(len(xa))
        field_gaps(xa, np.zeros(len(xa)), np.arange(len(xa)), self.field, self.origin,
                   self.spacing, self.pad, out, np.inf)
        return out


def sample_mesh(vertices: F64, faces: NDArray[np.int64], spacing: float) -> F64:
    """Points (P, 3) on a triangle mesh about ``spacing`` apart (vertices included)."""
    verts = np.asarray(vertices, np.float64)
    if len(faces) == 0:
        return verts.copy()
    tri = verts[np.asarray(faces)]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    # Enough samples per triangle for the spacing: a regular barycentric grid.
    per = np.ceil(np.sqrt(2.0 * area) / spacing).astype(np.int64)
    out = [verts]
    for m in np.unique(per[per > 1]):
        sel = tri[per == m]
        i, j = np.meshgrid(np.arange(m + 1), np.arange(m + 1), indexing="ij")
        keep = (i + j) <= m
        a, b = (i[keep] / m)[None, :, None], (j[keep] / m)[None, :, None]
        pts = sel[:, None, 0] + a * (sel[:, None, 1] - sel[:, None, 0]) \
            + b * (sel[:, None, 2] - sel[:, None, 0])
        out.append(pts.reshape(-1, 3))
    return np.concatenate(out)


def reach_radius(robot: RobotModel) -> float:
    """A bound (m) on how far from the base origin any point of any link can get: the
    chain's offsets end to end plus the farthest collision geometry from its segment."""
    from hgcli.robot.meshes import link_meshes

    chain = float(np.sum(np.linalg.norm(robot.segment_origins[:, :3, 3], axis=1)))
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
    if len(faces):
        near = np.linalg.norm(verts, axis=1) <= reach + 0.5  # keep faces that reach in
        faces = faces[np.any(near[faces], axis=1)]
    pts = sample_mesh(verts, faces, cfg.env_spacing_m) if len(faces) else verts
    pts = pts[np.linalg.norm(pts, axis=1) <= reach]
    surf, _, _ = sample_surface(robot, q_seed, 40000, kind="collision", seed=0)
    gap, _ = cKDTree(surf).query(pts, k=1, distance_upper_bound=cfg.robot_clearance_m)
    tip = robot.fk(np.asarray(q_seed, np.float64))[:3, 3]
    keep = ~np.isfinite(gap) & (np.linalg.norm(pts - tip, axis=1) > cfg.tool_clearance_m)
    return np.asarray(pts[keep], np.float64)


class CollisionChecker:
    """Clearance of a configuration to the environment and between links.

    ``env_points`` (P, 3) in the base frame (None or empty: self-collision only);
    ``reference_q`` configurations (k, n) whose close link pairs are not checked.

    The environment test runs over every sphere (a compiled field lookup, microseconds).
    For self-collision the spheres of each link are grouped into clusters (k-means,
    about 40 spheres each) with a bounding sphere; only cluster pairs that come within the
    band are compared sphere by sphere.
    """

    def __init__(self, robot: RobotModel, cfg: CollisionConfig | None = None,
                 env_points: F64 | None = None, *, reference_q: F64 | None = None,
                 spheres: LinkSpheres | None = None) -> None:
        from scipy.cluster.vq import kmeans2

        from hgcli.guidance import collision_kernels

        self._k = collision_kernels
        self.robot = robot
        self.cfg = cfg or CollisionConfig()
        self._origins = np.ascontiguousarray(robot.segment_origins)
        self._axes = np.ascontiguousarray(robot.axes)
        self._prismatic = np.ascontiguousarray(robot.is_prismatic)
        self._seg = np.zeros((robot.dof + 1, 4, 4))
        self.spheres = spheres or link_spheres(robot, self.cfg.sphere_spacing_m)
        sp = self.spheres
        self.threshold = self.cfg.margin_m + self.cfg.slowdown_m
        pts = np.zeros((0, 3)) if env_points is None else np.asarray(env_points, np.float64)
        self.env = DistanceField(pts, self.cfg.field_spacing_m, pad=self.threshold + 0.1)
        # The base stands on the table and the first link turns in place above it: what
        # the scan saw around them at the seed pose is their own surroundings.
        self._env_idx = np.flatnonzero(sp.segment >= self.cfg.env_from_segment)
        self._x = np.zeros_like(sp.centers)
        self._lb = np.zeros(len(self._env_idx))
        cl_c, cl_r, cl_seg, cl_link, order, starts = [], [], [], [], [], [0]
        for li in np.unique(sp.link):
            idx = np.flatnonzero(sp.link == li)
            k = int(np.clip(len(idx) // 40, 1, 16))
            label = (np.zeros(len(idx), np.int64) if k == 1
                     else kmeans2(sp.centers[idx], k, seed=0, minit="++")[1])
            for lab in np.unique(label):
                sub = idx[label == lab]
                c = sp.centers[sub].mean(axis=0)
                cl_c.append(c)
                cl_r.append(float(np.max(np.linalg.norm(sp.centers[sub] - c, axis=1)
                                         + sp.radii[sub])))
                cl_seg.append(int(sp.segment[sub[0]]))
                cl_link.append(int(li))
                order.extend(sub.tolist())
                starts.append(len(order))
        self._cl_c = np.array(cl_c)
        self._cl_r = np.array(cl_r)
        self._cl_seg = np.array(cl_seg, np.int64)
        self._cl_link = np.array(cl_link, np.int64)
        self._order = np.array(order, np.int64)
        self._starts = np.array(starts, np.int64)
        self._cw = np.zeros_like(self._cl_c)
        self._cl_env = np.flatnonzero(self._cl_seg >= self.cfg.env_from_segment)
        refs = [np.zeros(robot.dof)]
        if reference_q is not None:
            refs += list(np.atleast_2d(np.asarray(reference_q, np.float64)))
        seg_of = {int(li): int(sp.segment[sp.link == li][0]) for li in np.unique(sp.link)}
        candidates = [(a, b) for a in seg_of for b in seg_of
                      if a < b and abs(seg_of[a] - seg_of[b]) > 1]
        self.pairs: list[tuple[int, int]] = []
        for pair in candidates:
            self._use_pairs([pair])
            if all(self._self_gap(q)[0] >= self.cfg.margin_m for q in refs):
                self.pairs.append(pair)
        self._use_pairs(self.pairs)
        self.checked_pairs = [(sp.names[a], sp.names[b]) for a, b in self.pairs]
        self.clearance(np.zeros(robot.dof))  # compile the kernels now, not in a frame

    def _use_pairs(self, pairs: list[tuple[int, int]]) -> None:
        pa, pb = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
        for la, lb in pairs:
            ca = np.flatnonzero(self._cl_link == la)
            cb = np.flatnonzero(self._cl_link == lb)
            pa.append(np.repeat(ca, len(cb)))
            pb.append(np.tile(cb, len(ca)))
        self._pa, self._pb = np.concatenate(pa), np.concatenate(pb)

    def _segments(self, q: F64) -> F64:
        self._k.segments(np.ascontiguousarray(q, dtype=np.float64), self._origins, self._axes,
                         self._prismatic, self._seg)
        return self._seg

    def _self_gap(self, q: F64, seg: F64 | None = None) -> tuple[float, int, int]:
        seg = self._segments(q) if seg is None else seg
        sp = self.spheres
        self._k.place(seg, sp.centers, sp.segment, self._x)
        self._k.place(seg, self._cl_c, self._cl_seg, self._cw)
        g, a, b = self._k.self_min(self._x, sp.radii, self._cw, self._cl_r, self._pa, self._pb,
                                   self._starts, self._order, self.threshold)
        return float(g), int(a), int(b)

    def centers(self, q: F64) -> F64:
        """Sphere centres (S, 3) in the base frame at ``q`` (n,)."""
        out = np.zeros_like(self.spheres.centers)
        self._k.place(self._segments(q), self.spheres.centers, self.spheres.segment, out)
        return out

    def clearance(self, q: F64) -> Clearance:
        """The smallest gap (m) between a link and the environment or another link; exact
        (to the spheres) below ``margin_m + slowdown_m``, a lower bound above."""
        seg = self._segments(q)
        sp = self.spheres
        names = sp.names
        best, link, other = np.inf, "", ""
        if self.cfg.self_collision and len(self._pa):
            g, a, b = self._self_gap(q, seg)
            if a >= 0:
                best, link, other = g, names[self._cl_link[a]], names[self._cl_link[b]]
        else:
            self._k.place(seg, sp.centers, sp.segment, self._x)
            self._k.place(seg, self._cl_c, self._cl_seg, self._cw)
        field = self.env
        if field.tree is not None and len(self._env_idx):
            g, k = self._k.env_min_clustered(
                self._x, sp.radii, self._cw, self._cl_r, self._cl_env, self._starts,
                self._order, field.field, field.origin, field.spacing, field.pad,
                self.threshold)
            if k >= 0 and g < best:
                best, link, other = float(g), names[sp.link[k]], "environment"
        return Clearance(best, link, other)

    def fork(self) -> CollisionChecker:
        """The same checker with its own scratch buffers, for another thread (the frame
        worker and the command loop each check at once; the compiled loops release the
        interpreter lock)."""
        import copy

        twin = copy.copy(self)
        twin._x = np.zeros_like(self._x)
        twin._cw = np.zeros_like(self._cw)
        twin._seg = np.zeros_like(self._seg)
        twin._lb = np.zeros_like(self._lb)
        return twin

    @classmethod
    def for_session(cls, robot: RobotModel, mesh: SpatialMesh, base2world: F64, q_seed: F64,
                    cfg: CollisionConfig | None = None) -> CollisionChecker:
        """A checker for a session's registered spatial mesh, the robot's surface removed."""
        cfg = cfg or CollisionConfig()
        q = np.asarray(q_seed, np.float64)
        env = environment_points(mesh, robot, np.asarray(base2world, np.float64), q, cfg)
        return cls(robot, cfg, env, reference_q=q[None])

    def factor(self, distance: float) -> float:
        """Speed factor at a clearance: 1 above the band, linear to 0 at the margin."""
        return float(np.clip((distance - self.cfg.margin_m) / self.cfg.slowdown_m, 0.0, 1.0))

    def check(self, q_now: F64, q_next: F64, now: Clearance | None = None) -> Verdict:
        """Allow, slow or cut back the step from ``q_now`` to ``q_next`` (each (n,))."""
        qn, qx = np.asarray(q_now, np.float64), np.asarray(q_next, np.float64)
        now = now or self.clearance(qn)
        nxt = self.clearance(qx)
        m = self.cfg.margin_m
        if nxt.distance >= now.distance - 1e-12 or nxt.distance >= m + self.cfg.slowdown_m:
            return Verdict(qx, 1.0, "free", nxt)
        if nxt.distance >= m:
            return Verdict(qx, self.factor(nxt.distance), "slow", nxt)
        if now.distance < m:
            return Verdict(qn.copy(), 0.0, "stop", now)
        # The gap along the step is close to linear over one frame: aim at the margin by
        # the secant, then back off by halves until the check holds (usually at once).
        s_try = (now.distance - m) / max(now.distance - nxt.distance, 1e-12)
        lo, best = 0.0, now
        for _ in range(self.cfg.bisection_steps):
            cl = self.clearance(qn + s_try * (qx - qn))
            if cl.distance >= m:
                lo, best = s_try, cl
                break
            s_try *= 0.5
        return Verdict(qn + lo * (qx - qn), 0.0, "stop", best)


class CollisionScaler:
    """The ``speed_scaler`` hook of the command generator: ``(t_ns, q, dq) -> factor``.

    Whether the motion closes in is told by the gap against the last check's. Inside the
    band the clearance is computed every ``recheck_s`` (12 ms, three cycles at 250 Hz);
    cycles in between use the worst case since (the last gap minus the closing speed times
    the time), so the factor is never higher than a check would give.
    ``closing_speed_m_s``: the fastest any gap can shrink (two links each
    at the Cartesian limit); far from everything the check is skipped until the gap could
    have reached the band. ``events`` collects ``collision_slowdown`` and
    ``collision_stop`` (one per episode); ``min_clearance`` the smallest gap seen.
    """

    def __init__(self, checker: CollisionChecker, *, closing_speed_m_s: float = 0.5,
                 recheck_s: float = 0.012) -> None:
        self.checker = checker
        self.closing = closing_speed_m_s
        self.events: list[Event] = []
        self.min_clearance = np.inf
        self.where = ("", "")
        self.checks = 0
        self._skip_until = -1
        self.recheck_ns = int(recheck_s * 1e9)
        self._recheck_ns = -1
        self._checked_ns = 0
        self._last_factor = 1.0
        self._previous = np.inf
        self._state: Status = "free"

    def __call__(self, t_ns: int, q: F64, dq: F64) -> float:
        if t_ns < self._skip_until:
            return 1.0
        ch = self.checker
        if t_ns < self._recheck_ns and self._last_factor > 0.0:
            # Between checks, the gap can have shrunk at most at the closing speed: use
            # that worst case (never a higher factor than the truth allows).
            worst = self._previous - self.closing * (t_ns - self._checked_ns) * 1e-9
            return min(self._last_factor, ch.factor(worst))
        self.checks += 1
        now = ch.clearance(q)
        self._checked_ns = t_ns
        self._recheck_ns = t_ns + self.recheck_ns
        if now.distance < self.min_clearance:
            self.min_clearance, self.where = now.distance, (now.link, now.other)
        if now.distance >= ch.threshold:
            self._previous = now.distance
            spare = now.distance - ch.threshold
            self._skip_until = t_ns + int(spare / self.closing * 1e9)
            self._set(t_ns, "free", now)
            return 1.0
        dqa = np.asarray(dq, np.float64)
        previous, self._previous = self._previous, now.distance
        if not np.any(dqa) or now.distance >= previous:
            # At rest, or the gap opened since the last cycle: not closing in.
            self._set(t_ns, "free", now)
            self._last_factor = 1.0
            return 1.0
        f = ch.factor(now.distance)
        self._set(t_ns, "stop" if f == 0.0 else "slow", now)
        self._last_factor = f
        return f

    def _set(self, t_ns: int, state: Status, cl: Clearance) -> None:
        from hgcli.session.artifacts import Event

        if state == self._state:
            return
        if state == "slow" and self._state == "free":
            self.events.append(Event(t_ns, "collision_slowdown", -1, cl.link,
                                     f"{cl.distance * 1e3:.0f} mm from {cl.other}"))
        elif state == "stop":
            self.events.append(Event(t_ns, "collision_stop", -1, cl.link,
                                     f"{cl.distance * 1e3:.0f} mm from {cl.other}"))
        self._state = state

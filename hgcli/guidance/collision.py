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

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64
from hgcli.guidance.collision_scene import (
    DistanceField,
    environment_points,
    prismatic_strokes,
)
from hgcli.guidance.config import CollisionConfig
from hgcli.robot.model import RobotModel

if TYPE_CHECKING:
    from hgcli.session.model import SpatialMesh

Status = Literal["free", "slow", "stop"]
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
    bound of the true gap. Kept in the robot cache beside a robot loaded through it.
    """
    from hgcli.robot.cache import derived

    names = robot.link_names

    def sound(a: dict[str, NDArray[Any]]) -> bool:
        c, r, s, k = (a.get(n) for n in ("centers", "radii", "segment", "link"))
        return (c is not None and r is not None and s is not None and k is not None
                and c.dtype == np.float64 and c.ndim == 2 and c.shape[1] == 3
                and len(c) > 0 and r.dtype == np.float64 and s.dtype == np.int64
                and k.dtype == np.int64 and r.shape == s.shape == k.shape == (len(c),)
                and bool(np.all(np.isfinite(c)) and np.all(r > 0) and np.all(np.isfinite(r))
                         and s.min() >= 0 and s.max() <= robot.dof and k.min() >= 0
                         and k.max() < len(names)))

    a = derived(robot, "link_spheres", {"spacing": spacing, "seed": seed}, [Path(__file__)],
                lambda: _link_spheres(robot, spacing, seed), sound)
    return LinkSpheres(a["centers"], a["radii"], a["segment"], a["link"], names)


def _link_spheres(robot: RobotModel, spacing: float, seed: int) -> dict[str, NDArray[Any]]:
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
    return {"centers": np.concatenate(centers), "radii": np.concatenate(radii),
            "segment": np.concatenate(segs), "link": np.concatenate(links)}


def sphere_hierarchy(raw: LinkSpheres) -> dict[str, NDArray[Any]]:
    """The two levels of bounding spheres over a link's spheres: clusters (k-means, ~40
    spheres) per link, sub-clusters (~8) per cluster. ``order`` (S,) lists the spheres so
    that each sub-cluster (``sub_start`` (U + 1) its ranges) and each cluster
    (``big_start`` (C + 1), ranges of sub-clusters) is one range; ``sub_c``/``big_c``
    centres (U, 3)/(C, 3), ``sub_r``/``big_r`` radii, ``sub_seg``/``big_seg`` segments,
    ``big_link`` each cluster's link index."""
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
    return {"order": np.array(order, np.int64), "sub_c": np.array(sub_c),
            "sub_r": np.array(sub_r), "sub_seg": np.array(sub_seg, np.int64),
            "sub_start": np.array(sub_start, np.int64), "big_c": np.array(big_c),
            "big_r": np.array(big_r), "big_seg": np.array(big_seg, np.int64),
            "big_link": np.array(big_link, np.int64),
            "big_start": np.array(big_start, np.int64)}


def _hierarchy_sound(raw: LinkSpheres) -> Callable[[dict[str, NDArray[Any]]], bool]:
    """A check of a cached :func:`sphere_hierarchy` of ``raw``: every array there, with its
    type and shape, the order a permutation, the ranges nested and increasing, every
    bounding sphere containing its members (the kernels' pruning relies on that)."""
    count = len(raw.radii)

    def sound(a: dict[str, NDArray[Any]]) -> bool:
        ints = ("order", "sub_seg", "sub_start", "big_seg", "big_link", "big_start")
        floats = ("sub_c", "sub_r", "big_c", "big_r")
        if any(a.get(k) is None or a[k].dtype != np.int64 or a[k].ndim != 1 for k in ints) \
                or any(a.get(k) is None or a[k].dtype != np.float64 for k in floats):
            return False
        order, sub_start, big_start = a["order"], a["sub_start"], a["big_start"]
        u, c = len(a["sub_r"]), len(a["big_r"])
        shapes_ok = (a["sub_c"].shape == (u, 3) and a["big_c"].shape == (c, 3)
                     and a["sub_seg"].shape == (u,) and sub_start.shape == (u + 1,)
                     and a["big_seg"].shape == a["big_link"].shape == (c,)
                     and big_start.shape == (c + 1,) and u > 0 and c > 0)
        if not shapes_ok or not np.array_equal(np.sort(order), np.arange(count)):
            return False
        if not (sub_start[0] == 0 and sub_start[-1] == count and big_start[0] == 0
                and big_start[-1] == u and np.all(np.diff(sub_start) > 0)
                and np.all(np.diff(big_start) > 0)):
            return False
        centers, radii = raw.centers[order], raw.radii[order]
        sub_of = np.repeat(np.arange(u), np.diff(sub_start))
        big_of = np.repeat(np.arange(c), np.diff(big_start))
        tol = 1e-9
        in_sub = (np.linalg.norm(centers - a["sub_c"][sub_of], axis=1) + radii
                  <= a["sub_r"][sub_of] + tol)
        in_big = (np.linalg.norm(centers - a["big_c"][big_of[sub_of]], axis=1) + radii
                  <= a["big_r"][big_of[sub_of]] + tol)
        same = (np.all(raw.segment[order] == a["sub_seg"][sub_of])
                and np.all(a["sub_seg"] == a["big_seg"][big_of])
                and np.all(raw.link[order] == a["big_link"][big_of[sub_of]]))
        return bool(np.all(np.isfinite(a["sub_c"])) and np.all(np.isfinite(a["big_c"]))
                    and np.all(in_sub) and np.all(in_big) and same)

    return sound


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
        self._build_hierarchy(raw, cached=spheres is None)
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
        self._env_big = env_big if not self.env.empty else np.zeros(0, np.int64)
        self._use_pairs(self.pairs if self.cfg.self_collision else [])
        self.checked_pairs = [(sp.names[a], sp.names[b]) for a, b in self.pairs]
        self.clearance(np.zeros(robot.dof))  # compile the kernels now, not in a frame

    def _build_hierarchy(self, raw: LinkSpheres, cached: bool) -> None:
        """Clusters (k-means, ~40 spheres) per link, sub-clusters (~8) per cluster; the
        spheres reordered so that each sub-cluster, and each cluster, is one range. The
        robot's own spheres' hierarchy is kept in the robot cache (``cached``)."""
        if cached:
            from hgcli.robot.cache import derived

            a = derived(self.robot, "sphere_hierarchy",
                        {"spacing": self.cfg.sphere_spacing_m, "seed": 0}, [Path(__file__)],
                        lambda: sphere_hierarchy(raw), _hierarchy_sound(raw))
        else:
            a = sphere_hierarchy(raw)
        o = a["order"]
        self.spheres = LinkSpheres(np.ascontiguousarray(raw.centers[o]), raw.radii[o].copy(),
                                   raw.segment[o].copy(), raw.link[o].copy(), raw.names)
        self._sub_c, self._sub_r = a["sub_c"], a["sub_r"]
        self._sub_seg, self._sub_start = a["sub_seg"], a["sub_start"]
        self._big_c, self._big_r = a["big_c"], a["big_r"]
        self._big_seg, self._big_link = a["big_seg"], a["big_link"]
        self._big_start = a["big_start"]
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

"""A robot's link geometry as plain arrays, for code that needs its shape but not trimesh.

Per link that has geometry: its collision and its visual mesh in the link frame (each
falling back on the other, as :func:`hgcli.robot.meshes.link_mesh` does) and the convex
hull of the collision mesh. :func:`build_geometry` makes them once with trimesh; a robot
loaded from the robot cache (:mod:`hgcli.robot.cache`) carries them already, read from
disk without importing trimesh. :func:`robot_geometry` returns whichever the robot has.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hgcli.arrays import F64, I32, I64
from hgcli.errors import RobotError
from hgcli.robot.model import RobotModel

MeshKind = Literal["visual", "collision"]
MEMO_KEY = "geometry"


@dataclass(frozen=True)
class TriangleMesh:
    """Vertices (V, 3) in metres and faces (F, 3) indexing them; for a convex hull also
    ``normals`` (F, 3), the faces' outward unit normals."""

    vertices: F64
    faces: I64
    normals: F64 | None = None

    @property
    def triangles(self) -> F64:
        """The faces' corners (F, 3, 3)."""
        out: F64 = self.vertices[self.faces]
        return out

    @property
    def bounds(self) -> F64:
        """Lowest and highest corner (2, 3) of the vertices' axis-aligned box."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])


@dataclass(frozen=True)
class RobotGeometry:
    """Link name → mesh in the link frame, for the links that have geometry (in the
    order of ``RobotModel.link_names``): ``collision``, ``visual`` and ``hulls`` (the
    collision meshes' convex hulls)."""

    collision: dict[str, TriangleMesh]
    visual: dict[str, TriangleMesh]
    hulls: dict[str, TriangleMesh]

    def meshes(self, kind: MeshKind) -> dict[str, TriangleMesh]:
        return self.collision if kind == "collision" else self.visual


def build_geometry(robot: RobotModel) -> RobotGeometry:
    """Every link's meshes and collision hull, loaded and computed with trimesh."""
    from hgcli.robot.meshes import link_mesh

    tables: dict[str, dict[str, TriangleMesh]] = {"collision": {}, "visual": {},
                                                  "hulls": {}}
    for name in robot.link_names:
        for kind in ("collision", "visual"):
            mesh = link_mesh(robot, name, kind)
            if mesh is None:
                continue
            tables[kind][name] = TriangleMesh(np.array(mesh.vertices, np.float64),
                                              np.array(mesh.faces, np.int64))
            if kind == "collision":
                hull = mesh.convex_hull
                tables["hulls"][name] = TriangleMesh(
                    np.array(hull.vertices, np.float64), np.array(hull.faces, np.int64),
                    np.array(hull.face_normals, np.float64))
    return RobotGeometry(tables["collision"], tables["visual"], tables["hulls"])


def robot_geometry(robot: RobotModel) -> RobotGeometry:
    """The robot's link geometry: carried from the robot cache, else built (once per
    robot) with trimesh."""
    held = robot.memo.get(MEMO_KEY)
    if isinstance(held, RobotGeometry):
        return held
    built = build_geometry(robot)
    robot.memo[MEMO_KEY] = built
    return built


def _transform(points: F64, a2b: F64) -> F64:
    out: F64 = points @ a2b[:3, :3].T + a2b[:3, 3]
    return out


def posed_meshes(robot: RobotModel, q: ArrayLike, base2world: ArrayLike | None = None,
                 kind: MeshKind = "collision") -> dict[str, TriangleMesh]:
    """Link meshes placed at configuration ``q`` (n,), in world (or base) coordinates:
    :func:`hgcli.robot.meshes.posed_meshes` as arrays (``vertices``, ``faces``,
    ``triangles``), without trimesh."""
    poses = robot.link_poses(robot.check_joints(q))
    b2w = np.eye(4) if base2world is None else np.asarray(base2world, np.float64)
    return {name: TriangleMesh(_transform(mesh.vertices, b2w @ poses[name]), mesh.faces)
            for name, mesh in robot_geometry(robot).meshes(kind).items()}


def posed_triangles(robot: RobotModel, q: ArrayLike, base2world: ArrayLike | None = None,
                    kind: MeshKind = "collision") -> tuple[F64, I32]:
    """Every link's triangles (T, 3, 3) at configuration ``q`` (n,), in world (or base)
    coordinates, and each triangle's link index into ``robot.link_names`` (T,)."""
    names = list(robot.link_names)
    tris, owner = [], []
    for name, mesh in posed_meshes(robot, q, base2world, kind).items():
        tris.append(mesh.triangles)
        owner.append(np.full(len(mesh.faces), names.index(name), np.int32))
    if not tris:
        return np.zeros((0, 3, 3)), np.zeros(0, np.int32)
    return np.concatenate(tris), np.concatenate(owner)


def sample_surface(robot: RobotModel, q: ArrayLike, count: int, *,
                   base2world: ArrayLike | None = None, kind: MeshKind = "visual",
                   seed: int = 0) -> tuple[F64, F64, NDArray[np.int32]]:
    """Points, normals (count, 3) and link indices (into ``robot.link_names``) spread by
    area over the robot's surface at ``q`` (seeded): the draw of
    :func:`hgcli.robot.meshes.sample_surface`, from the arrays."""
    from hgcli.robot.meshes import sample_triangles

    tri, owner = posed_triangles(robot, q, base2world, kind)
    if len(tri) == 0 or count <= 0:
        raise RobotError(f"robot {robot.name!r}: nothing to sample (no geometry or count 0)")
    points, normals, face = sample_triangles(tri, count, np.random.default_rng(seed))
    return points, normals, owner[face]

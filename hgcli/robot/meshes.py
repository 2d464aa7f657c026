"""Link meshes of a robot: loaded once, posed at a configuration, sampled on the surface."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hgcli.errors import RobotError
from hgcli.robot.model import F64, Geometry, RobotModel

if TYPE_CHECKING:
    import trimesh

MeshKind = Literal["visual", "collision"]


@lru_cache(maxsize=256)
def _load_mesh_file(path: Path) -> trimesh.Trimesh:
    import trimesh

    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as err:  # trimesh raises many types on bad files
        raise RobotError(f"mesh {path}: cannot read: {err}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise RobotError(f"mesh {path}: holds no triangles")
    return loaded


def geometry_mesh(geom: Geometry) -> trimesh.Trimesh:
    """One URDF geometry element as a triangle mesh in its link's frame."""
    import trimesh

    if geom.kind == "mesh":
        assert geom.path is not None
        mesh = _load_mesh_file(geom.path).copy()
        mesh.apply_scale(geom.scale)
    elif geom.kind == "box":
        mesh = trimesh.creation.box(extents=geom.size)
    elif geom.kind == "cylinder":
        mesh = trimesh.creation.cylinder(radius=geom.radius, height=geom.length, sections=32)
    else:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=geom.radius)
    mesh.apply_transform(geom.origin)
    return mesh


def link_mesh(robot: RobotModel, link: str, kind: MeshKind = "collision") -> trimesh.Trimesh | None:
    """A link's geometry merged into one mesh in the link frame, or None when it has none.

    Falls back to the visual geometry when a link has no collision geometry, and back.
    """
    import trimesh

    table = robot.collisions if kind == "collision" else robot.visuals
    other = robot.visuals if kind == "collision" else robot.collisions
    geoms = table.get(link) or other.get(link) or ()
    if not geoms:
        return None
    meshes = [geometry_mesh(g) for g in geoms]
    return meshes[0] if len(meshes) == 1 else trimesh.util.concatenate(meshes)


def link_meshes(robot: RobotModel, kind: MeshKind = "collision") -> dict[str, trimesh.Trimesh]:
    """Every link that has geometry, mapped to its mesh in its own link frame."""
    out = {}
    for name in robot.link_names:
        mesh = link_mesh(robot, name, kind)
        if mesh is not None:
            out[name] = mesh
    return out


def posed_meshes(robot: RobotModel, q: ArrayLike, base2world: ArrayLike | None = None,
                 kind: MeshKind = "collision") -> dict[str, trimesh.Trimesh]:
    """Link meshes placed at configuration ``q`` (n,), in world (or base) coordinates."""
    poses = robot.link_poses(robot.check_joints(q))
    b2w = np.eye(4) if base2world is None else np.asarray(base2world, float)
    out = {}
    for name, mesh in link_meshes(robot, kind).items():
        m = mesh.copy()
        m.apply_transform(b2w @ poses[name])
        out[name] = m
    return out


def robot_mesh(robot: RobotModel, q: ArrayLike, base2world: ArrayLike | None = None,
               kind: MeshKind = "collision") -> trimesh.Trimesh:
    """All link meshes at ``q`` merged into one mesh."""
    import trimesh

    meshes = list(posed_meshes(robot, q, base2world, kind).values())
    if not meshes:
        raise RobotError(f"robot {robot.name!r} has no geometry to build a mesh from")
    return trimesh.util.concatenate(meshes)


def sample_surface(
    robot: RobotModel,
    q: ArrayLike,
    count: int,
    *,
    base2world: ArrayLike | None = None,
    kind: MeshKind = "visual",
    seed: int = 0,
    drop_down_facing: bool = False,
) -> tuple[F64, F64, NDArray[np.int32]]:
    """Points, normals (count, 3) and link indices (into ``robot.link_names``) on the surface.

    Points are spread by area across all links (seeded, so reproducible). With
    ``drop_down_facing`` faces whose normal points at the floor are left out: a headset
    walking around the robot never sees them.
    """
    meshes = posed_meshes(robot, q, base2world, kind)
    if not meshes or count <= 0:
        raise RobotError(f"robot {robot.name!r}: nothing to sample (no geometry or count 0)")
    names = list(robot.link_names)
    tris, owner = [], []
    for name, mesh in meshes.items():
        tri = np.asarray(mesh.triangles, dtype=np.float64)
        if drop_down_facing:
            normals = np.asarray(mesh.face_normals)
            tri = tri[normals[:, 2] > -0.7]
        tris.append(tri)
        owner.append(np.full(len(tri), names.index(name), np.int32))
    points, normals, face = sample_triangles(np.concatenate(tris), count,
                                             np.random.default_rng(seed))
    return points, normals, np.concatenate(owner)[face]


def sample_triangles(tri: NDArray[np.floating], count: int, rng: np.random.Generator, *,
                     min_area: float = 0.0) -> tuple[F64, F64, NDArray[np.intp]]:
    """``count`` points spread by area over triangles (T, 3, 3) with area above
    ``min_area`` (m²): points and the faces' unit normals (count, 3), and the index of each
    point's triangle in ``tri`` (count,)."""
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    kept = np.flatnonzero(area > min_area)
    face = kept[rng.choice(len(kept), size=count, p=area[kept] / area[kept].sum())]
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    t = tri[face]
    points = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    normals = cross[face] / (2.0 * area[face][:, None])
    return points, normals, face

"""Point clouds from meshes: the spatial mesh (the scene) and the robot model.

The scene cloud is drawn area-uniformly from the headset's spatial mesh (the paper's
"samples per mesh": 256,000 for ``big``, 16,000 for ``small``). The model cloud is the robot
at the joint state recorded when the seed was placed, keeping only surfaces a headset can
see: faces that point at the floor and faces buried inside the base or another link (where
links overlap at the joints) are dropped, because the spatial mesh cannot contain them and
would pull the fit towards their absence.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hgcli.arrays import I32
from hgcli.errors import RegistrationError
from hgcli.frames import F64
from hgcli.registration.config import MeshKind

if TYPE_CHECKING:
    from hgcli.robot.model import RobotModel
    from hgcli.session.model import SpatialMesh


# A point counts as hidden when a spot this far outside its face lies inside another solid.
_HIDDEN_PROBE_M = 0.003
# Faces whose normal has a z component below this point at the floor (about 45 deg down).
_DOWN_FACING_Z = -0.7


@dataclass(frozen=True)
class Cloud:
    """Points (N, 3) with unit normals (N, 3) or None, and per point a link index (N,) or None."""

    points: F64
    normals: F64 | None = None
    link: I32 | None = None

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def select(self, mask: NDArray[np.bool_] | NDArray[np.intp]) -> Cloud:
        """The subset of points picked by a boolean mask or an index array."""
        return Cloud(self.points[mask],
                     None if self.normals is None else self.normals[mask],
                     None if self.link is None else self.link[mask])


def _sample_triangles(tri: NDArray[np.floating], cross: NDArray[np.floating], count: int,
                      rng: np.random.Generator) -> tuple[F64, F64]:
    """``count`` points area-uniformly on triangles (T, 3, 3) whose edge cross products
    (T, 3) are given, with the faces' unit normals."""
    double_area = np.sqrt(np.einsum("ij,ij->i", cross, cross))
    cdf = np.cumsum(double_area, dtype=np.float64)
    # sorted draws make the search cache-friendly; the order of points does not matter
    draws = np.sort(rng.random(count)) * cdf[-1]
    face = np.minimum(np.searchsorted(cdf, draws, side="right"), len(tri) - 1)
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    t = tri[face].astype(np.float64)
    points = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    normals = cross[face].astype(np.float64) / double_area[face, None]
    return points, normals


def sample_mesh(mesh: SpatialMesh, count: int, *, seed: int = 0,
                center: ArrayLike | None = None, radius: float | None = None) -> Cloud:
    """``count`` points drawn area-uniformly from a spatial mesh, with face normals.

    With ``center`` (3,) and ``radius`` only the faces touching that sphere are sampled:
    like the paper, which extracted the mesh around the seed hologram and then drew its
    samples per (extracted) mesh. Faces with a non-finite vertex or no area are skipped (a
    headset export can hold them); a mesh with none left is an error. Returns an empty
    cloud when no face is near ``center``.
    """
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if count <= 0:
        raise RegistrationError(f"cannot draw {count} samples from the spatial mesh",
                                hint="use --density big|small or --samples N with N > 0")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise RegistrationError("the spatial mesh has no triangles")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise RegistrationError("the spatial mesh has faces that refer to missing vertices")
    if center is not None and radius is not None:
        # crop on vertices first (cheap), with a margin for faces that straddle the sphere
        c = np.asarray(center, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            inside = np.einsum("ij,ij->i", vertices - c, vertices - c) <= (radius + 0.1) ** 2
        faces = faces[inside[faces].any(axis=1)]
    # float32 is exact to 0.1 um at room scale and halves the memory traffic
    tri = vertices.astype(np.float32)[faces]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    cross = np.empty_like(e1)
    cross[:, 0] = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
    cross[:, 1] = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
    cross[:, 2] = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    with np.errstate(invalid="ignore"):
        good = np.einsum("ij,ij->i", cross, cross) > 1e-20  # NaN faces fail this too
    tri, cross = tri[good], cross[good]
    if len(tri) == 0:
        if center is not None:
            return Cloud(np.zeros((0, 3)), np.zeros((0, 3)))
        raise RegistrationError("the spatial mesh has no finite triangle with an area",
                                hint="check the recording: its vertices are NaN or collapsed")
    points, normals = _sample_triangles(tri, cross, count, np.random.default_rng(seed))
    return Cloud(points, normals)


def crop_mesh(mesh: SpatialMesh, center: ArrayLike, radius: float) -> SpatialMesh:
    """The faces with a vertex within ``radius`` (m) of ``center`` (vertices kept as they are)."""
    from hgcli.session.model import SpatialMesh

    v = np.asarray(mesh.vertices)
    c = np.asarray(center, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        inside = np.einsum("ij,ij->i", v - c, v - c) <= radius * radius
    faces = np.asarray(mesh.faces)
    return SpatialMesh(v, faces[inside[faces].any(axis=1)])


def _hidden_mask(meshes: list[tuple[int, object]], points: F64, normals: F64,
                 owner: I32) -> NDArray[np.bool_]:
    """True where a point's outward probe lies inside another link's solid (or its own)."""
    from hgcli.registration.occupancy import inside_mesh

    # float32 as the probes open3d's ray casting was given (the mask is unchanged by it)
    probe = (points + _HIDDEN_PROBE_M * normals).astype(np.float32).astype(np.float64)
    hidden = np.zeros(len(points), dtype=bool)
    for index, mesh in meshes:
        others = np.flatnonzero(owner != index)
        if len(others) == 0:
            continue
        vertices = np.asarray(mesh.vertices, np.float32).astype(np.float64)  # type: ignore[attr-defined]
        inside = inside_mesh(vertices, np.asarray(mesh.faces), probe[others])  # type: ignore[attr-defined]
        hidden[others[inside]] = True
    return hidden


_MODEL_CACHE: dict[tuple[object, ...], Cloud] = {}


def model_cloud(
    robot: RobotModel,
    joints: ArrayLike,
    count: int,
    *,
    kind: MeshKind = "visual",
    drop_down_facing: bool = True,
    drop_hidden: bool = True,
    seed: int = 0,
) -> Cloud:
    """The robot's visible surface at ``joints``, in the base frame: ``count`` points or fewer.

    Points carry their link index (into ``robot.link_names``) and outward normals. Faces
    pointing down (normal z < -0.7) are dropped with ``drop_down_facing``; points whose
    surface lies inside another link's solid with ``drop_hidden`` (both only remove points,
    so fewer than ``count`` may come back). Results are cached per robot, joints and options.
    """
    from hgcli.robot.geometry import posed_meshes

    q = robot.check_joints(joints, what="joints at seed")
    key = (str(robot.urdf_path), robot.name, tuple(np.round(q, 9)), count, kind,
           drop_down_facing, drop_hidden, seed)
    cached = _MODEL_CACHE.get(key)
    if cached is not None:
        return cached
    meshes = posed_meshes(robot, q, None, kind)
    if not meshes:
        raise RegistrationError(f"robot {robot.name!r} has no {kind} geometry to register",
                                hint="use a URDF with meshes or primitives on its links")
    names = list(robot.link_names)
    tris, owners = [], []
    indexed: list[tuple[int, object]] = []
    for name, mesh in meshes.items():
        tri = np.asarray(mesh.triangles, dtype=np.float64)
        tris.append(tri)
        owners.append(np.full(len(tri), names.index(name), np.int32))
        indexed.append((names.index(name), mesh))
    tri_all = np.concatenate(tris)
    owner_all = np.concatenate(owners)
    cross = np.cross(tri_all[:, 1] - tri_all[:, 0], tri_all[:, 2] - tri_all[:, 0])
    area2 = np.linalg.norm(cross, axis=1)
    keep = area2 > 1e-14
    if drop_down_facing:
        keep &= cross[:, 2] > _DOWN_FACING_Z * area2
    tri_all, owner_all = tri_all[keep], owner_all[keep]
    if len(tri_all) == 0:
        raise RegistrationError(f"robot {robot.name!r}: no visible surface to register")
    rng = np.random.default_rng(seed)
    cross = np.cross(tri_all[:, 1] - tri_all[:, 0], tri_all[:, 2] - tri_all[:, 0])
    area2 = np.linalg.norm(cross, axis=1)
    cdf = np.cumsum(area2)
    face = np.minimum(np.searchsorted(cdf, rng.random(count) * cdf[-1], side="right"),
                      len(tri_all) - 1)
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    t = tri_all[face]
    points = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    normals = cross[face] / area2[face][:, None]
    owner = owner_all[face]
    cloud = Cloud(points, normals, owner)
    if drop_hidden:
        hidden = _hidden_mask(indexed, points, normals, owner)
        cloud = cloud.select(~hidden)
    if len(cloud) < 50:
        raise RegistrationError(f"robot {robot.name!r}: only {len(cloud)} visible model points")
    if len(_MODEL_CACHE) > 32:
        _MODEL_CACHE.clear()
    _MODEL_CACHE[key] = cloud
    return cloud


def robot_extent(model: Cloud) -> float:
    """The largest distance (m) of a model point from the base origin (the reach at seed)."""
    return float(np.max(np.linalg.norm(model.points, axis=1)))

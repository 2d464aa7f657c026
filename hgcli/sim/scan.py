"""A spatial mesh as a headset makes it: re-meshed, noisy, holed where unseen, with outliers.

The cell's solids are fused into one signed-distance field on a regular grid (the union of
the solids: where the robot and a table come closer than about a grid cell, their surfaces
merge as they do in a real spatial-mapping mesh), and scikit-image's marching cubes turns
it back into triangles, block by block (32³ cells, skipping blocks no surface crosses, as
headsets mesh space in blocks too; vertices on block seams are not welded). Then:

1. occlusion: a triangle survives only when some scan viewpoint (head height, along an arc
   around the robot) sees it: a ray reaches it unobstructed, from its front, within the
   depth camera's range;
2. vertex noise: Gaussian, ``vertex_noise_m`` per axis;
3. outliers: ``outlier_fraction`` of the triangle count as small floating triangles 5 to
   30 cm off the surface.

The robot's field comes from its visual meshes: open3d's (fast) occupancy on the grid, a
Euclidean distance transform for the far field, and exact distances in the band of
2.5 cells around the surface, where marching cubes reads them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64
from hgcli.errors import SimulationError
from hgcli.frames import xyz_yaw_to_transform
from hgcli.robot import RobotModel, load_robot
from hgcli.session.model import SpatialMesh
from hgcli.sim.cell import FLOOR, LABELS, ROBOT, WALL, Box, Cell, build_cell
from hgcli.sim.config import SimulateConfig
from hgcli.sim.stations import add_floating_outliers, scan_viewpoints

BLOCK = 32  # cells per block side


@dataclass(frozen=True)
class SimScan:
    """A simulated headset scan of a cell, without hands.

    ``mesh`` the spatial mesh (world frame); ``face_labels`` (F,) uint8 index into
    ``label_names`` saying what each triangle came from; ``robot_base2world`` the true base
    pose and ``seed_base2world`` the perturbed one a user would have placed (both 4x4);
    ``joints`` (n,) the joint state at seed time (rad or m); ``viewpoints`` (V, 3) the scan
    path's head positions; ``samples`` the preset's points per mesh for registration;
    ``cell`` the true cell (solids and posed robot meshes) for tests and pictures.
    """

    mesh: SpatialMesh
    face_labels: NDArray[np.uint8]
    robot_base2world: F64
    seed_base2world: F64
    joints: F64
    joint_names: tuple[str, ...]
    robot: str
    voxel_m: float
    triangles_per_m3: float
    samples: int
    viewpoints: F64
    cell: Cell
    label_names: tuple[str, ...] = LABELS
    stats: dict[str, Any] = field(default_factory=dict)


def _tensor(array: Any) -> Any:
    """An open3d tensor sharing a numpy array's data (typed loosely: open3d's stubs are)."""
    import open3d as o3d

    tensor: Any = o3d.core.Tensor
    return tensor(np.ascontiguousarray(array))


def rng_for(cfg: SimulateConfig, stream: int, *extra: int) -> np.random.Generator:
    """An independent, reproducible random stream per purpose (and per chunk)."""
    return np.random.default_rng([cfg.seed_rng, stream, *extra])


def seed_pose(cfg: SimulateConfig, base2world: F64, rng: np.random.Generator) -> F64:
    """The seed hologram's pose: ``seed_error`` m off in a random horizontal direction and
    turned by ``seed_error`` degrees (random sign) about the vertical: a hologram dropped at
    the base and turned roughly to the front."""
    dist, deg = cfg.seed_error
    ang = rng.uniform(-np.pi, np.pi)
    sign = 1.0 if rng.random() < 0.5 else -1.0
    turn = xyz_yaw_to_transform(0.0, 0.0, 0.0, sign * float(np.radians(deg)))
    out: F64 = base2world @ turn
    out[:2, 3] += dist * np.array([np.cos(ang), np.sin(ang)])
    return out


# ---- the signed-distance field ------------------------------------------------------------
@dataclass
class _RobotField:
    """The robot's signed distance on a sub-grid aligned with the scan grid."""

    origin_index: NDArray[np.int64]  # (3,) index of sub-grid sample 0 in the scan grid
    sdf: NDArray[np.float32]         # (nx, ny, nz)


def _robot_field(cell: Cell, origin: F64, h: float) -> _RobotField:
    import open3d as o3d
    from scipy import ndimage

    meshes = cell.robot_meshes
    lo = np.min([m.bounds[0] for m in meshes.values()], axis=0) - 3 * h
    hi = np.max([m.bounds[1] for m in meshes.values()], axis=0) + 3 * h
    i0 = np.floor((lo - origin) / h).astype(np.int64)
    i1 = np.ceil((hi - origin) / h).astype(np.int64)
    shape = tuple(int(v) for v in i1 - i0 + 1)
    occ = np.zeros(shape, bool)
    all_v, all_f, off = [], [], 0
    for mesh in meshes.values():
        v = np.asarray(mesh.vertices, np.float32)
        f = np.asarray(mesh.faces, np.uint32)
        all_v.append(v)
        all_f.append(f + off)
        off += len(v)
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(_tensor(v), _tensor(f))
        j0 = np.clip(np.floor((mesh.bounds[0] - origin) / h).astype(np.int64) - i0, 0, None)
        j1 = np.minimum(np.ceil((mesh.bounds[1] - origin) / h).astype(np.int64) - i0 + 1,
                        np.array(shape))
        axes = [np.arange(j0[k], j1[k]) for k in range(3)]
        idx = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        pts = (origin + (idx + i0) * h).astype(np.float32)
        inside = scene.compute_occupancy(_tensor(pts)).numpy() > 0.5
        sub = occ[j0[0]:j1[0], j0[1]:j1[1], j0[2]:j1[2]]
        sub |= inside.reshape(sub.shape)
    d_out = ndimage.distance_transform_edt(~occ) * h - 0.5 * h
    d_in = ndimage.distance_transform_edt(occ) * h - 0.5 * h
    sdf = np.where(occ, -d_in, d_out).astype(np.float32)
    band = np.abs(sdf) <= 2.5 * h
    idx = np.argwhere(band)
    pts = (origin + (idx + i0) * h).astype(np.float32)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(_tensor(np.concatenate(all_v)),
                        _tensor(np.concatenate(all_f)))
    dist = scene.compute_distance(_tensor(pts)).numpy()
    sdf[band] = np.where(occ[band], -dist, dist)
    return _RobotField(i0, sdf)


def _robot_values(robot: _RobotField, idx: NDArray[np.int64]) -> F64:
    """Robot signed distance at scan-grid indices (N, 3); +inf outside its sub-grid."""
    rel = idx - robot.origin_index
    inside = np.all((rel >= 0) & (rel < np.array(robot.sdf.shape)), axis=1)
    out = np.full(len(idx), np.inf)
    r = rel[inside]
    out[inside] = robot.sdf[r[:, 0], r[:, 1], r[:, 2]]
    return out


def _block_sdf(cell: Cell, robot: _RobotField, pts: F64, idx: NDArray[np.int64],
               solids: list[int]) -> F64:
    best = _robot_values(robot, idx)
    for k in solids:
        np.minimum(best, cell.solids[k].sdf(pts), out=best)
    return best


def _labels(cell: Cell, robot: _RobotField, cen: F64, origin: F64, h: float,
            solids: list[int]) -> NDArray[np.uint8]:
    """What each triangle (centroids (F, 3)) came from: the solid nearest to it."""
    best = np.abs(_robot_values(robot, np.rint((cen - origin) / h).astype(np.int64)))
    label = np.full(len(cen), ROBOT, np.uint8)
    for k in solids:
        d = np.abs(cell.solids[k].sdf(cen))
        closer = d < best
        best[closer] = d[closer]
        label[closer] = cell.solids[k].label
    return label


def _remesh(cell: Cell, lo: F64, hi: F64, h: float) -> tuple[
        F64, NDArray[np.int64], NDArray[np.uint8], dict[str, Any]]:
    """Marching cubes of the cell's union field over the box [lo, hi], block by block.

    Returns vertices (V, 3), faces (F, 3), face labels (F,) and statistics.
    """
    from skimage.measure import marching_cubes

    # Offsets keep planes such as the floor (z = 0) off the grid samples.
    origin = lo - np.array([0.37, 0.29, 0.43]) * h
    n_cells = np.ceil((hi - origin) / h).astype(np.int64)
    n_blocks = -(-n_cells // BLOCK)
    robot = _robot_field(cell, origin, h)
    r_block = np.sqrt(3.0) * BLOCK * h / 2.0 + h
    bi = np.stack(np.meshgrid(*[np.arange(n) for n in n_blocks], indexing="ij"), -1)
    bi = bi.reshape(-1, 3)
    centres = origin + (bi + 0.5) * BLOCK * h
    per_solid = np.stack([s.sdf(centres) for s in cell.solids], axis=1)
    near = np.abs(per_solid) <= r_block
    union = per_solid.min(axis=1)
    r_lo = robot.origin_index // BLOCK
    r_hi = (robot.origin_index + np.array(robot.sdf.shape)) // BLOCK
    robot_block = np.all((bi >= r_lo) & (bi <= r_hi), axis=1)
    active = (robot_block | (np.abs(union) <= r_block)) & ~(union < -r_block)
    grid = np.stack(np.meshgrid(*[np.arange(BLOCK + 1)] * 3, indexing="ij"), -1).reshape(-1, 3)
    verts_all, faces_all, labels_all, n_v = [], [], [], 0
    for b in np.flatnonzero(active):
        idx = bi[b] * BLOCK + grid
        pts = origin + idx * h
        solids = [int(k) for k in np.flatnonzero(near[b])]
        vol = _block_sdf(cell, robot, pts, idx, solids).reshape((BLOCK + 1,) * 3)
        if not (vol.min() < 0.0 < vol.max()):
            continue
        v, f, _, _ = marching_cubes(vol.astype(np.float32), 0.0, spacing=(h, h, h))
        v = v.astype(np.float64) + origin + bi[b] * BLOCK * h
        f = f.astype(np.int64)
        tri = v[f]
        area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        f = f[area2 > 1e-12 * h * h]
        verts_all.append(v)
        faces_all.append(f + n_v)
        labels_all.append(_labels(cell, robot, v[f].mean(axis=1), origin, h, solids))
        n_v += len(v)
    if not faces_all:
        raise SimulationError("the simulated cell produced no surface",
                              hint="check base_pose and the cell settings")
    stats = {"blocks_active": int(active.sum()), "blocks_total": len(bi),
             "robot_grid_cells": int(robot.sdf.size)}
    verts, faces = _weld_seams(np.concatenate(verts_all), np.concatenate(faces_all),
                               origin, h)
    return verts, faces, np.concatenate(labels_all), stats


def _weld_seams(verts: F64, faces: NDArray[np.int64], origin: F64,
                h: float) -> tuple[F64, NDArray[np.int64]]:
    """Merge the copies of vertices on block seams (blocks are meshed one by one)."""
    cell = (verts - origin) / (BLOCK * h)
    on_seam = np.any(np.abs(cell - np.rint(cell)) < 1e-6, axis=1)
    idx = np.flatnonzero(on_seam)
    if len(idx) == 0:
        return verts, faces
    key = np.rint((verts[idx] - origin) / (h * 1e-3)).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    remap = np.arange(len(verts))
    remap[idx] = idx[first[inverse.reshape(-1)]]
    return verts, remap[faces]


# ---- what the headset saw -----------------------------------------------------------------
def visible_faces(verts: F64, faces: NDArray[np.int64], viewpoints: F64, depth_range: float,
                  cluster: float) -> NDArray[np.bool_]:
    """(F,) whether any viewpoint sees each triangle.

    Triangles are grouped into cells of ``cluster`` metres with similar normals; one ray
    from every viewpoint to each group's mean point decides for the group: seen when the
    ray is not blocked before it (with a tolerance of a cluster), arrives from the front
    and is within ``depth_range``.
    """
    import open3d as o3d

    v32 = verts.astype(np.float32)
    a, b, c = v32[faces[:, 0]], v32[faces[:, 1]], v32[faces[:, 2]]
    cen = (a + b + c) / 3.0
    nrm = np.cross(b - a, c - a)
    del a, b, c
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-15)
    # Groups: spatial cell plus the dominant normal direction (6 bins), so the two sides
    # of a thin part are judged apart.
    cellkey = np.floor(cen / cluster).astype(np.int64)
    dom = np.argmax(np.abs(nrm), axis=1) * 2 + (nrm[np.arange(len(nrm)), np.argmax(
        np.abs(nrm), axis=1)] > 0)
    cellkey -= cellkey.min(axis=0)
    dims = cellkey.max(axis=0) + 1
    key = ((cellkey[:, 0] * dims[1] + cellkey[:, 1]) * dims[2] + cellkey[:, 2]) * 6 + dom
    _, inverse = np.unique(key, return_inverse=True)
    inverse = inverse.reshape(-1)
    n_groups = int(inverse.max()) + 1
    counts = np.bincount(inverse, minlength=n_groups).astype(np.float64)
    gp = np.stack([np.bincount(inverse, cen[:, k], n_groups) for k in range(3)], 1) \
        / counts[:, None]
    gn = np.stack([np.bincount(inverse, nrm[:, k], n_groups) for k in range(3)], 1).astype(float)
    gn /= np.maximum(np.linalg.norm(gn, axis=1, keepdims=True), 1e-15)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(_tensor(v32), _tensor(faces.astype(np.uint32)))
    seen = np.zeros(n_groups, bool)
    for vp in viewpoints:
        ray = gp - vp
        dist = np.linalg.norm(ray, axis=1)
        dirs = ray / np.maximum(dist[:, None], 1e-12)
        facing = np.einsum("ij,ij->i", gn, -dirs) > 0.05
        cand = np.flatnonzero(facing & (dist < depth_range) & ~seen)
        if len(cand) == 0:
            continue
        rays = np.concatenate([np.broadcast_to(vp, (len(cand), 3)), dirs[cand]], axis=1)
        hit = scene.cast_rays(_tensor(rays.astype(np.float32)))["t_hit"].numpy()
        seen[cand[hit >= dist[cand] - 1.5 * cluster]] = True
    out: NDArray[np.bool_] = seen[inverse]
    return out


def scan_cell(cfg: SimulateConfig, cell: Cell, rng: np.random.Generator) -> tuple[
        SpatialMesh, NDArray[np.uint8], F64, dict[str, Any]]:
    """The spatial mesh of a cell: (mesh, face labels (F,), viewpoints (V, 3), stats)."""
    h = cfg.effective_voxel_m
    t0 = time.perf_counter()
    floor = next(s for s in cell.solids if isinstance(s, Box) and s.label == FLOOR)
    assert isinstance(floor, Box)
    fc, fh = floor.box2world[:3, 3], floor.half
    top = max(float(cell.robot_bounds[1, 2]) + 0.3,
              cfg.head_height_m + 0.8 if cfg.walls else 0.0)
    lo = np.array([fc[0] - fh[0], fc[1] - fh[1], -0.06])
    hi = np.array([fc[0] + fh[0], fc[1] + fh[1], top])
    verts, faces, labels, stats = _remesh(cell, lo, hi, h)
    t1 = time.perf_counter()
    viewpoints = scan_viewpoints(cfg, cell)
    if cfg.occlusion:
        seen = visible_faces(verts, faces, viewpoints, cfg.depth_range_m,
                             cluster=max(1.5 * h, 0.03))
        # Walls beyond the depth range still show up in a real room scan as one walks in;
        # keep them, so the room stays a room.
        seen |= labels == WALL
        faces, labels = faces[seen], labels[seen]
    t2 = time.perf_counter()
    used, inverse = np.unique(faces.reshape(-1), return_inverse=True)
    verts = verts[used]
    faces = inverse.reshape(-1, 3).astype(np.int64)
    if cfg.vertex_noise_m > 0:
        verts = verts + rng.normal(0.0, cfg.vertex_noise_m, verts.shape)
    surface_faces = len(faces)
    verts, faces, labels = add_floating_outliers(verts, faces, labels, cfg.outlier_fraction,
                                                 h, rng)
    n_out = len(faces) - surface_faces
    t3 = time.perf_counter()
    tri = verts[faces]
    area = float(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                                      axis=1).sum())
    stats.update({
        "voxel_m": h,
        "triangles": len(faces),
        "vertices": len(verts),
        "triangles_per_m2": len(faces) / max(area, 1e-12),
        "robot_triangles": int(np.sum(labels == ROBOT)),
        "outliers": n_out,
        "time_remesh_s": t1 - t0,
        "time_occlusion_s": t2 - t1,
        "time_noise_s": t3 - t2,
    })
    return SpatialMesh(verts, faces), labels, viewpoints, stats


def make_scan(cfg: SimulateConfig, *, robot: RobotModel | None = None) -> SimScan:
    """A headset-like scan of the cell ``cfg`` describes, at the scenario's seed joints.

    Deterministic under ``cfg.seed_rng``. Raises SimulationError when the cell cannot be
    built (for example joints outside the limits).
    """
    from hgcli.sim.scenarios import seed_joints

    model = robot or load_robot(cfg.robot)
    joints = seed_joints(cfg, model)
    if not np.all(model.within_limits(joints)):
        raise SimulationError(f"joints at seed {np.degrees(joints).round(1).tolist()} deg are "
                              f"outside the limits of robot {model.name!r}",
                              hint="change --joints-deg")
    cell = build_cell(cfg, model, joints, rng_for(cfg, 1))
    if cfg.scan_model == "tsdf":
        from hgcli.sim.tsdf_scan import tsdf_scan_cell

        mesh, labels, viewpoints, stats = tsdf_scan_cell(cfg, cell, rng_for(cfg, 2))
    else:
        mesh, labels, viewpoints, stats = scan_cell(cfg, cell, rng_for(cfg, 2))
    seed = seed_pose(cfg, cell.robot_base2world, rng_for(cfg, 3))
    return SimScan(
        mesh=mesh, face_labels=labels, robot_base2world=cell.robot_base2world,
        seed_base2world=seed, joints=joints, joint_names=model.joint_names, robot=cfg.robot,
        voxel_m=cfg.tsdf_voxel_m if cfg.scan_model == "tsdf" else cfg.effective_voxel_m,
        triangles_per_m3=cfg.effective_triangles_per_m3,
        samples=cfg.effective_samples, viewpoints=viewpoints, cell=cell, stats=stats,
    )

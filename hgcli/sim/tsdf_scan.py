"""The second scan model: depth frames from a walking headset, fused in a TSDF volume.

HoloLens spatial mapping does not re-mesh the true surfaces: it integrates time-of-flight
depth frames into a truncated signed-distance volume and meshes that. This model does the
same, so that registration can be calibrated on one scan model (``scan.py``'s SDF
re-mesh) and reported on this one, held out:

1. head poses along a walking path: the scan arc of ``scan_viewpoints`` stations, walked
   in ``FRAMES_PER_STATION`` frames each, the head bobbing, looking at the robot with
   a wandering gaze (so the floor, the table and the walls come into view too);
2. per frame a depth image raycast (open3d's RaycastingScene) through the cell's true
   meshes, with a time-of-flight noise model (:class:`TofNoise`): range noise growing
   with the square of the range, flying pixels (mixed foreground and background depth)
   at depth edges, dropouts at random, at grazing incidence and on dark links;
3. fusion with open3d's ``VoxelBlockGrid`` (a TSDF in 8³ blocks) at ``tsdf_voxel_m``
   (1–2 cm), marching cubes out of it, and quadric decimation down to the preset's triangle density
   (``small``: about 1,000 triangles per m² of surface; ``big`` keeps the volume's own);
4. ``outlier_fraction`` floating triangles, as in the first model (headset meshes keep
   stray fragments that no later frame carves away).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64
from hgcli.errors import SimulationError
from hgcli.session.model import SpatialMesh
from hgcli.sim.cell import ROBOT, ROBOT_EXTRA, Cell
from hgcli.sim.config import SimulateConfig
from hgcli.sim.stations import add_floating_outliers, scan_viewpoints

#: Frames per scan station: the head walks from one station to the next in this many.
FRAMES_PER_STATION = 3


@dataclass(frozen=True)
class DepthCamera:
    """A pinhole depth camera (HoloLens 2 long-throw class: 320 x 288, about 75 deg)."""

    width: int = 320
    height: int = 288
    fov_deg: float = 75.0   # horizontal field of view
    min_range_m: float = 0.25

    def intrinsic(self) -> F64:
        """The 3 x 3 pinhole matrix (square pixels, principal point at the centre).

        Pixel (u, v) spans [u, u + 1) x [v, v + 1): its centre is at u + 0.5, which is
        how open3d's TSDF integration reads a projected voxel (it truncates).
        """
        f = 0.5 * self.width / np.tan(np.radians(self.fov_deg) / 2.0)
        return np.array([[f, 0.0, self.width / 2.0],
                         [0.0, f, self.height / 2.0],
                         [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class TofNoise:
    """Time-of-flight depth errors (ranges in m).

    Range noise sigma(r) = ``sigma0_m`` + ``sigma_per_m2`` r²: a phase-based sensor's noise
    grows with the square of the range as the returned light falls off. Flying pixels:
    where neighbouring depths jump by more than ``edge_jump_m``, a share ``flying_fraction``
    of the edge pixels report a mix of the two depths. Dropouts: ``dropout`` of all pixels,
    every pixel seen at more than ``grazing_deg`` incidence, and ``dark_dropout`` of
    pixels on dark (low-albedo) links.
    """

    sigma0_m: float = 0.001
    sigma_per_m2: float = 0.0012
    edge_jump_m: float = 0.04
    flying_fraction: float = 0.5
    dropout: float = 0.02
    grazing_deg: float = 80.0
    dark_dropout: float = 0.3

    def sigma(self, range_m: F64) -> F64:
        """Standard deviation (m) of the range at ``range_m`` (any shape)."""
        out: F64 = self.sigma0_m + self.sigma_per_m2 * np.asarray(range_m) ** 2
        return out


@dataclass(frozen=True)
class RaycastCell:
    """The cell's true meshes in one raycasting scene; per geometry id its label and
    whether its surface is dark."""

    scene: Any
    labels: NDArray[np.uint8]
    dark: NDArray[np.bool_]
    vertices: F64
    faces: NDArray[np.int64]


def _tensor(array: Any) -> Any:
    import open3d as o3d

    tensor: Any = o3d.core.Tensor
    return tensor(np.ascontiguousarray(array))


def raycast_cell(cell: Cell) -> RaycastCell:
    """The scene of every solid and every posed robot link, ready for rays."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    labels: list[int] = []
    dark: list[bool] = []
    verts: list[F64] = []
    faces: list[NDArray[np.int64]] = []
    n = 0
    parts = [(label, mesh, label == ROBOT_EXTRA) for label, mesh in cell.environment_meshes()]
    parts += [(ROBOT, mesh, name in cell.dark_links) for name, mesh in cell.robot_meshes.items()]
    for label, mesh, is_dark in parts:
        v = np.asarray(mesh.vertices, np.float64)
        f = np.asarray(mesh.faces, np.int64)
        gid = scene.add_triangles(_tensor(v.astype(np.float32)), _tensor(f.astype(np.uint32)))
        assert gid == len(labels)
        labels.append(label)
        dark.append(is_dark)
        verts.append(v)
        faces.append(f + n)
        n += len(v)
    return RaycastCell(scene, np.array(labels, np.uint8), np.array(dark, bool),
                       np.concatenate(verts), np.concatenate(faces))


def look_at(eye: F64, target: F64) -> F64:
    """camera2world (4, 4) at ``eye`` looking at ``target``: z forward, y down (OpenCV)."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    out = np.eye(4)
    out[:3, :3] = np.column_stack([x, y, z])
    out[:3, 3] = eye
    return out


def walking_path(stations: F64, target: F64, rng: np.random.Generator) -> list[F64]:
    """camera2world poses (4, 4) walking through ``stations`` (V, 3), gazing about ``target``."""
    if len(stations) == 1:
        eyes = np.repeat(stations, FRAMES_PER_STATION, axis=0)
    else:
        t = np.linspace(0.0, len(stations) - 1.0, FRAMES_PER_STATION * (len(stations) - 1) + 1)
        i = np.minimum(np.floor(t).astype(int), len(stations) - 2)
        a = (t - i)[:, None]
        eyes = (1.0 - a) * stations[i] + a * stations[i + 1]
    poses = []
    for k, eye in enumerate(eyes):
        bob = np.array([0.0, 0.0, 0.03 * np.sin(2.0 * np.pi * k / 4.0)])
        gaze = target + rng.normal(0.0, [0.35, 0.35, 0.3])
        poses.append(look_at(eye + bob, gaze))
    return poses


def depth_frame(cell: RaycastCell, camera2world: F64, camera: DepthCamera, noise: TofNoise,
                max_range: float, rng: np.random.Generator) -> tuple[NDArray[np.float32],
                                                                     dict[str, int]]:
    """A noisy depth image (H, W) in metres along the optical axis (0 = no return)."""
    k = camera.intrinsic()
    u, v = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
    d_cam = np.stack([(u + 0.5 - k[0, 2]) / k[0, 0], (v + 0.5 - k[1, 2]) / k[1, 1],
                      np.ones_like(u, float)], axis=-1).reshape(-1, 3)
    cos_axis = 1.0 / np.linalg.norm(d_cam, axis=1)
    d_world = (d_cam * cos_axis[:, None]) @ camera2world[:3, :3].T
    rays = np.concatenate([np.broadcast_to(camera2world[:3, 3], d_world.shape), d_world], 1)
    hit = cell.scene.cast_rays(_tensor(rays.astype(np.float32)))
    rng_t = hit["t_hit"].numpy().astype(np.float64)
    gid = hit["geometry_ids"].numpy().astype(np.int64)
    nrm = hit["primitive_normals"].numpy().astype(np.float64)
    valid = np.isfinite(rng_t) & (rng_t < max_range) & (rng_t > camera.min_range_m)
    gid = np.where(valid, gid, 0)
    incidence = np.abs(np.einsum("ij,ij->i", nrm, d_world))
    # range noise along the ray, then the range read as depth along the optical axis
    r = np.where(valid, rng_t + rng.normal(0.0, 1.0, len(rng_t)) * noise.sigma(
        np.where(valid, rng_t, 0.0)), 0.0)
    depth = (r * cos_axis).reshape(camera.height, camera.width)
    clean = np.where(valid, rng_t * cos_axis, 0.0).reshape(depth.shape)
    # flying pixels: a pixel across a depth edge sees both surfaces and reports a mix
    jump = np.zeros(depth.shape, bool)
    other = np.zeros(depth.shape)
    for axis in (0, 1):
        for shift in (1, -1):
            nb = np.roll(clean, shift, axis=axis)
            edge = (np.abs(nb - clean) > noise.edge_jump_m) & (clean > 0) & (nb > 0)
            edge &= ~jump
            other[edge] = nb[edge]
            jump |= edge
    flying = jump & (rng.random(depth.shape) < noise.flying_fraction)
    mix = rng.uniform(0.2, 0.8, depth.shape)
    depth[flying] = ((1.0 - mix) * depth + mix * other)[flying]
    # dropouts: at random, at grazing incidence, more on dark surfaces
    drop = rng.random(len(r)) < noise.dropout
    drop |= incidence < np.cos(np.radians(noise.grazing_deg))
    drop |= cell.dark[gid] & valid & (rng.random(len(r)) < noise.dark_dropout)
    depth.reshape(-1)[drop | ~valid] = 0.0
    stats = {"valid": int(valid.sum()), "flying": int(flying.sum()), "dropped": int(
        (drop & valid).sum())}
    return depth.astype(np.float32), stats


def _labels(cell: RaycastCell, centroids: F64) -> NDArray[np.uint8]:
    """Per face centroid (F, 3) the label of the nearest true surface."""
    near = cell.scene.compute_closest_points(_tensor(centroids.astype(np.float32)))
    out: NDArray[np.uint8] = cell.labels[near["geometry_ids"].numpy().astype(np.int64)]
    return out


def _canonical(mesh: Any) -> Any:
    """The same surface with its vertices and triangles in one order, whatever the fusion's.

    The volume's blocks are allocated by parallel hash-map insertion, so their order, and
    with it the order of the extracted vertices and triangles, changes from run to run
    (the vertex set does not), and a vertex on a block's face can come out twice.
    Decimation breaks ties by order: with the vertices welded and both lists sorted, the
    same seed gives the same bytes.
    """
    import open3d as o3d

    verts, inverse = np.unique(np.asarray(mesh.vertices), axis=0, return_inverse=True)
    tri = inverse.reshape(-1)[np.asarray(mesh.triangles)]
    # each triangle starts at its smallest vertex (a rotation keeps its orientation)
    tri = np.take_along_axis(tri, (np.argmin(tri, axis=1)[:, None] + np.arange(3)) % 3, axis=1)
    tri = np.unique(tri, axis=0)
    utility: Any = o3d.utility
    return o3d.geometry.TriangleMesh(utility.Vector3dVector(verts),
                                     utility.Vector3iVector(tri.astype(np.int32)))


def tsdf_scan_cell(cfg: SimulateConfig, cell: Cell, rng: np.random.Generator, *,
                   camera: DepthCamera | None = None, noise: TofNoise | None = None) -> tuple[
                       SpatialMesh, NDArray[np.uint8], F64, dict[str, Any]]:
    """The TSDF spatial mesh of a cell: (mesh, face labels (F,), head positions (V, 3), stats)."""
    import open3d as o3d


    camera = camera or DepthCamera()
    noise = noise or TofNoise()
    t0 = time.perf_counter()
    rc = raycast_cell(cell)
    stations = scan_viewpoints(cfg, cell)
    lo, hi = cell.robot_bounds
    target = 0.5 * (lo + hi)
    poses = walking_path(stations, target, rng)
    h = cfg.tsdf_voxel_m
    core: Any = o3d.core
    # 8-voxel blocks: a room's few tens of m² of surface fill a few thousand of them
    grid_type: Any = o3d.t.geometry.VoxelBlockGrid
    grid = grid_type(
        attr_names=("tsdf", "weight"), attr_dtypes=(core.float32, core.float32),
        attr_channels=((1), (1)), voxel_size=h, block_resolution=8,
        block_count=int(np.clip(60_000 * (0.01 / h) ** 2, 4000, 200_000)),
        device=core.Device("CPU:0"))
    intrinsic = core.Tensor(camera.intrinsic())
    totals = {"valid": 0, "flying": 0, "dropped": 0}
    for c2w in poses:
        depth, st = depth_frame(rc, c2w, camera, noise, cfg.depth_range_m, rng)
        for key, value in st.items():
            totals[key] += value
        image = o3d.t.geometry.Image(core.Tensor(depth))
        extrinsic = core.Tensor(np.linalg.inv(c2w))
        blocks = grid.compute_unique_block_coordinates(
            image, intrinsic, extrinsic, 1.0, cfg.depth_range_m, trunc_voxel_multiplier=4.0)
        grid.integrate(blocks, image, intrinsic, extrinsic, 1.0, cfg.depth_range_m,
                       trunc_voxel_multiplier=4.0)
    t1 = time.perf_counter()
    # a voxel counts once a frame has seen it (the default 3 frames drops the sides
    # that only a few frames of the walk saw)
    mesh = _canonical(grid.extract_triangle_mesh(weight_threshold=1.0).to_legacy())
    mesh.remove_degenerate_triangles()
    mesh.remove_unreferenced_vertices()
    if len(mesh.triangles) == 0:
        raise SimulationError("the simulated depth frames fused into no surface",
                              hint="check base_pose, scan_radius_m and depth_range_m")
    area = float(mesh.get_surface_area())
    target_faces = int(area * cfg.effective_triangles_per_m3)
    fused = len(mesh.triangles)
    if target_faces < fused:
        if target_faces < fused // 8:
            # quadric decimation of a million triangles takes a minute: cluster vertices at
            # half the target's triangle size first (seconds), then decimate the rest
            mesh = mesh.simplify_vertex_clustering(
                0.5 * np.sqrt(2.0 / cfg.effective_triangles_per_m3))
        mesh = mesh.simplify_quadric_decimation(max(target_faces, 4))
        mesh.remove_unreferenced_vertices()
    t2 = time.perf_counter()
    verts = np.asarray(mesh.vertices, np.float64)
    faces = np.asarray(mesh.triangles, np.int64)
    labels = _labels(rc, verts[faces].mean(axis=1))
    surface_faces = len(faces)
    verts, faces, labels = add_floating_outliers(verts, faces, labels, cfg.outlier_fraction,
                                                 h, rng)
    n_out = len(faces) - surface_faces
    t3 = time.perf_counter()
    stats: dict[str, Any] = {
        "scan_model": "tsdf", "voxel_m": h, "frames": len(poses),
        "image_px": [camera.width, camera.height], "fused_triangles": fused,
        "triangles": len(faces), "vertices": len(verts),
        "triangles_per_m2": len(faces) / max(area, 1e-12),
        "robot_triangles": int(np.sum(labels == ROBOT)), "outliers": n_out,
        "depth_pixels_valid": totals["valid"], "depth_pixels_flying": totals["flying"],
        "depth_pixels_dropped": totals["dropped"],
        "time_integrate_s": t1 - t0, "time_extract_s": t2 - t1, "time_labels_s": t3 - t2,
    }
    eyes = np.array([p[:3, 3] for p in poses])
    return SpatialMesh(verts, faces), labels, eyes, stats

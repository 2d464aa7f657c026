"""Cleaning the scene cloud before registration: crop, voxel grid, outliers, floor, normals.

Each step takes and returns a :class:`~hgcli.registration.sampling.Cloud`; which steps run,
and with which parameters, is the ``[register]`` config's business (pipeline.py).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hgcli.errors import RegistrationError
from hgcli.frames import F64
from hgcli.registration.sampling import Cloud


def crop_sphere(cloud: Cloud, center: ArrayLike, radius: float) -> Cloud:
    """The points within ``radius`` (m) of ``center`` (3,)."""
    c = np.asarray(center, dtype=np.float64)
    d2 = np.einsum("ij,ij->i", cloud.points - c, cloud.points - c)
    return cloud.select(d2 <= radius * radius)


def voxel_downsample(cloud: Cloud, size: float) -> Cloud:
    """One point per ``size`` (m) voxel: the mean of its points (normals averaged, unit).

    open3d's ``voxel_down_sample`` in numpy: the voxels are counted from the cloud's
    minimum less half a voxel, and each voxel's sums run in the points' order, so the means
    are open3d's to the last bit; the voxels come out in the order of their keys (open3d's
    follow its hash map). Without open3d the process does not pay its 0.6 s import.
    """
    if len(cloud) == 0:
        return cloud
    pts = cloud.points
    lower = pts.min(axis=0) - 0.5 * size
    ijk = np.floor((pts - lower) / size).astype(np.int64)
    span = ijk.max(axis=0) + 1
    keys = (ijk[:, 0] * span[1] + ijk[:, 1]) * span[2] + ijk[:, 2]
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    n = len(counts)

    def means(values: F64) -> F64:
        return np.stack([np.bincount(inverse, values[:, i], n) for i in range(3)],
                        axis=1) / counts[:, None]

    normals = None
    if cloud.normals is not None:
        normals = means(cloud.normals)
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    return Cloud(means(pts), normals)


def remove_statistical_outliers(cloud: Cloud, neighbors: int, std_ratio: float) -> Cloud:
    """Drop points whose mean distance to ``neighbors`` nearest is > mean + ratio * std
    (the rule of PCL's and open3d's StatisticalOutlierRemoval)."""
    if len(cloud) <= neighbors:
        return cloud
    _, d2 = knn(cloud.points, neighbors + 1)
    return cloud.select(outlier_mask(d2, neighbors, std_ratio))


def knn(points: F64, k: int) -> tuple[NDArray[np.int64], F64]:
    """The ``k`` nearest neighbours of every point (itself first): indices and squared
    distances, each (N, k). small_gicp's KD-tree (nanoflann): about twice as fast here as
    scipy's, and one query serves both the outlier filter and the normals."""
    import small_gicp

    pc = small_gicp.PointCloud(points)
    tree = small_gicp.KdTree(pc, num_threads=1)
    idx, d2 = tree.batch_knn_search(points, min(k, len(points)), num_threads=1)
    return np.asarray(idx, dtype=np.int64), np.asarray(d2, dtype=np.float64)


def outlier_mask(d2: F64, neighbors: int, std_ratio: float) -> NDArray[np.bool_]:
    """Statistical outlier rule (PCL, open3d) from kNN squared distances (N, >= k + 1):
    True for points whose mean distance to ``neighbors`` nearest is <= mean + ratio * std."""
    mean = np.sqrt(d2[:, 1:neighbors + 1]).mean(axis=1)
    keep: NDArray[np.bool_] = mean <= mean.mean() + std_ratio * mean.std()
    return keep


def pca_normals(points: F64, idx: NDArray[np.int64], valid: NDArray[np.bool_],
                hint: F64 | None = None) -> F64:
    """Unit normals (N, 3): the smallest principal axis of each point's neighbours
    ``idx`` (N, k), skipping neighbours that are not ``valid`` (N,); oriented like ``hint``."""
    w = valid[idx].astype(np.float64)
    nb = points[idx]
    count = np.maximum(w.sum(axis=1), 1.0)
    mean = np.einsum("nk,nkj->nj", w, nb) / count[:, None]
    d = nb - mean[:, None, :]
    cov = np.einsum("nk,nki,nkj->nij", w, d, d) / count[:, None, None]
    _, vecs = np.linalg.eigh(cov)
    normals: F64 = vecs[:, :, 0]
    if hint is not None:
        flip = np.einsum("ij,ij->i", normals, hint) < 0
        normals[flip] *= -1.0
    return normals


def estimate_normals(cloud: Cloud, radius: float, max_nn: int) -> Cloud:
    """Normals from local PCA; oriented like the cloud's previous normals where it had them."""
    import open3d as o3d

    if len(cloud) < 3:
        return cloud
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn))
    normals = np.asarray(pc.normals, dtype=np.float64)
    if cloud.normals is not None:
        # PCA normals have no sign: take the side the mesh faces said was outside
        flip = np.einsum("ij,ij->i", normals, cloud.normals) < 0
        normals[flip] *= -1.0
    return Cloud(cloud.points, normals, cloud.link)


# open3d refits the winning plane to its inliers once; refitting until the inliers settle
# (a few rounds) lands on the floor's top face more often where a thick floor shows its
# underside too, whichever three points won the draw (measured on the test cells)
_REFITS = 5


def fit_plane(points: F64, distance: float, *, iterations: int = 200, seed: int = 0,
              max_points: int = 5000) -> tuple[F64, NDArray[np.bool_]]:
    """RANSAC plane (a, b, c, d) with unit normal, and the inlier mask (N,) of ``points``.

    open3d's ``segment_plane`` in numpy: ``iterations`` planes through three random points,
    the one with the most points closer than ``distance`` wins (ties: the lower RMSE), and
    the answer is the least-squares plane of its inliers, refitted to its own inliers a few
    times (open3d refits once). RANSAC runs on at most
    ``max_points`` random points (a plane is as well defined by a few thousand as by all);
    the inliers are then every point within ``distance``. The draws are numpy's, seeded,
    so the same points give the same plane (open3d's parallel draws did not).
    """
    rng = np.random.default_rng(seed)
    probe = points
    if len(points) > max_points:
        probe = points[rng.choice(len(points), max_points, replace=False)]
    if len(probe) < 3:
        raise RegistrationError(f"a plane needs at least three points, got {len(probe)}")
    tri = probe[rng.integers(0, len(probe), size=(iterations, 3))]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normal, axis=1)
    usable = length > 0
    normal = normal[usable] / length[usable, None]
    offset = -np.einsum("ij,ij->i", normal, tri[usable, 0])
    if len(normal) == 0:
        plane = np.array([0.0, 0.0, 1.0, -float(np.mean(probe[:, 2]))])
    else:
        dist = np.abs(probe @ normal.T + offset)  # (P, planes)
        close = dist < distance
        count = np.count_nonzero(close, axis=0)
        tied = np.flatnonzero(count == count.max())
        best = int(tied[0])
        if len(tied) > 1:  # among the most inliers, the lowest RMSE (the first of equals)
            sq = np.where(close[:, tied], dist[:, tied] ** 2, 0.0).sum(axis=0)
            best = int(tied[np.argmin(sq)])
        plane = np.append(normal[best], offset[best])
        for _ in range(_REFITS):
            inliers = probe[np.abs(probe @ plane[:3] + plane[3]) < distance]
            if len(inliers) < 3:
                break
            centre = inliers.mean(axis=0)
            d = inliers - centre
            _, vecs = np.linalg.eigh(d.T @ d)
            n = vecs[:, 0]
            plane = np.append(n, -float(n @ centre))
    plane = np.asarray(plane, dtype=np.float64)
    plane /= np.linalg.norm(plane[:3])
    mask: NDArray[np.bool_] = np.abs(points @ plane[:3] + plane[3]) <= distance
    return plane, mask


def find_floor(cloud: Cloud, base_z: float, distance: float, *, max_tilt_deg: float = 10.0,
               max_offset_m: float = 0.2, seed: int = 0) -> F64 | None:
    """The floor plane (a, b, c, d; normal up) near height ``base_z``, or None.

    Only points lower than the seed base + 15 cm are searched: the floor is the large
    horizontal plane under the robot, not a table top beside it.
    """
    low = cloud.points[cloud.points[:, 2] < base_z + 0.15]
    if len(low) < 100:
        return None
    plane, mask = fit_plane(low, distance, seed=seed)
    if plane[2] < 0:
        plane = -plane
    tilt = np.degrees(np.arccos(np.clip(plane[2], -1.0, 1.0)))
    height = -plane[3] / plane[2]
    if tilt > max_tilt_deg or abs(height - base_z) > max_offset_m or mask.sum() < 0.1 * len(low):
        return None
    return plane


def remove_plane(cloud: Cloud, plane: ArrayLike, distance: float) -> Cloud:
    """Drop the points within ``distance`` (m) of the plane or below it (a, b, c, d)."""
    pl = np.asarray(plane, dtype=np.float64)
    signed = cloud.points @ pl[:3] + pl[3]
    return cloud.select(signed > distance)

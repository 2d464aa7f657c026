"""Global registration: find the robot with no seed, or with a seed that is far off.

1. Remove the supporting planes (the floor went in cleaning; here table tops and walls:
   RANSAC planes that are large, not just a flat face of the robot), so that a table 2 cm
   from the robot no longer joins it.
2. Segment the rest into Euclidean clusters (DBSCAN) and keep those of about the robot's
   size, nearest to the seed first when there is one.
3. Hypotheses per cluster: the upright robot at the cluster, turned through a full circle of
   yaws (robots stand on their base), and FPFH + RANSAC matches (open3d), which need no
   upright assumption.
4. Every hypothesis goes through the same coarse-to-fine ICP as seeded registration and is
   scored by fitness on the whole cleaned scene; the best wins, and how close the best
   distinct rival comes is the ambiguity the verdict reports ("cannot decide").
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from hgcli.errors import RegistrationError
from hgcli.frames import F64
from hgcli.registration.cleaning import fit_plane, voxel_downsample
from hgcli.registration.config import RegisterConfig
from hgcli.registration.sampling import Cloud
from hgcli.registration.seeded import Candidate, build_levels, refine, yaw_about

if TYPE_CHECKING:
    from hgcli.registration.prepared import Prepared, Timer


def remove_supporting_planes(cloud: Cloud, cfg: RegisterConfig, *,
                             min_extent_m: float = 0.6) -> tuple[Cloud, list[F64]]:
    """Drop large planes (table tops, walls) from a cloud; returns the rest and the planes.

    A plane counts when it holds at least ``plane_min_fraction`` of the points and its
    inliers spread over ``min_extent_m`` in two directions: the robot's own flat faces are
    smaller than that.
    """
    planes: list[F64] = []
    rest = cloud
    for i in range(cfg.planes_max):
        if len(rest) < 200:
            break
        plane, mask = fit_plane(rest.points, cfg.plane_distance_m, iterations=300,
                                seed=cfg.rng_seed + i)
        if mask.sum() < cfg.plane_min_fraction * len(cloud):
            break
        inl = rest.points[mask]
        centred = inl - inl.mean(axis=0)
        _, _, vt = np.linalg.svd(centred[:: max(1, len(inl) // 3000)], full_matrices=False)
        proj = centred @ vt[:2].T
        extent = np.percentile(proj, 98, axis=0) - np.percentile(proj, 2, axis=0)
        if np.min(extent) < min_extent_m:
            break
        planes.append(plane)
        rest = rest.select(~mask)
    return rest, planes


def clusters(cloud: Cloud, eps: float, min_points: int) -> list[np.ndarray]:
    """Index arrays of the DBSCAN clusters of a cloud, largest first."""
    import open3d as o3d

    if len(cloud) == 0:
        return []
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points))
    labels = np.asarray(pc.cluster_dbscan(eps=eps, min_points=min_points))
    out = [np.flatnonzero(labels == k) for k in range(labels.max() + 1)] if labels.size else []
    return sorted(out, key=len, reverse=True)


def _fpfh(cloud: Cloud, voxel: float) -> tuple[Any, Any]:
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points))
    if cloud.normals is not None:
        pc.normals = o3d.utility.Vector3dVector(cloud.normals)
    else:
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * voxel, max_nn=30))
    reg: Any = o3d.pipelines.registration
    feat = reg.compute_fpfh_feature(
        pc, o3d.geometry.KDTreeSearchParamHybrid(radius=5.0 * voxel, max_nn=100))
    return pc, feat


def fpfh_hypotheses(model: Cloud, region: Cloud, voxel: float, cfg: RegisterConfig) -> list[F64]:
    """FPFH + RANSAC model2world hypotheses (one per RANSAC run, seeded)."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    # open3d prints a warning per run when few features match; the scores say it better
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    src, src_f = _fpfh(model, voxel)
    tgt, tgt_f = _fpfh(region, voxel)
    out = []
    for k in range(cfg.ransac_hypotheses):
        o3d.utility.random.seed(cfg.rng_seed + 101 * k)
        result = reg.registration_ransac_based_on_feature_matching(
            src, tgt, src_f, tgt_f, True, 1.5 * voxel,
            reg.TransformationEstimationPointToPoint(False), 3,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
             reg.CorrespondenceCheckerBasedOnDistance(1.5 * voxel)],
            reg.RANSACConvergenceCriteria(cfg.ransac_iterations, 0.999))
        if result.fitness > 0:
            out.append(np.asarray(result.transformation, dtype=np.float64))
    return out


def upright_hypotheses(model: Cloud, region: Cloud, up: F64, steps: int) -> list[F64]:
    """The robot standing upright (base z along ``up``) under the region, at ``steps`` yaws.

    Each yaw places the model's centroid (turned) over the region's centroid, and its
    lowest point on the region's lowest point.
    """
    z = up / np.linalg.norm(up)
    x = np.cross([0.0, 1.0, 0.0], z)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    base = np.eye(4)
    base[:3, :3] = np.stack([x, y, z], axis=1)
    m_c = model.points.mean(axis=0)
    r_c = region.points.mean(axis=0)
    out = []
    for k in range(steps):
        pose = yaw_about(base, 360.0 * k / steps)
        rot = pose[:3, :3]
        # horizontal: centroid over centroid; vertical: lowest over lowest
        t = r_c - rot @ m_c
        height = np.min(region.points @ z) - np.min((model.points @ rot.T) @ z)
        t = t - (t @ z) * z + height * z
        pose[:3, 3] = t
        out.append(pose)
    return out


def register_global(prep: Prepared, seed_base2world: F64 | None, cfg: RegisterConfig,
                    timer: Timer) -> list[Candidate]:
    """Candidates from global hypotheses on a (coarse) prepared scan, best first."""
    with timer.step("segment"):
        coarse = voxel_downsample(prep.scene, max(cfg.global_voxel_m, prep.spacing))
        rest, _planes = remove_supporting_planes(coarse, cfg)
        # a sparse (small-density) cloud needs a wider neighbourhood to stay connected
        eps = max(cfg.cluster_eps_m, 4.0 * prep.spacing, 2.0 * cfg.global_voxel_m)
        groups = clusters(rest, eps, cfg.cluster_min_points)
        m_diag = float(np.linalg.norm(np.ptp(prep.model.points, axis=0)))
        picked: list[Cloud] = []
        for idx in groups:
            c = rest.select(idx)
            diag = float(np.linalg.norm(np.ptp(c.points, axis=0)))
            if 0.15 * m_diag <= diag <= 2.5 * m_diag and len(idx) >= 0.03 * len(rest):
                picked.append(c)
        if seed_base2world is not None:
            s = seed_base2world[:3, 3]
            picked.sort(key=lambda c: float(np.linalg.norm(c.points.mean(axis=0) - s)))
        picked = picked[:3]
        if not picked:
            raise RegistrationError("no cluster of the robot's size in the scene",
                                    hint="is the robot in the spatial mesh? check the "
                                         "recording covers it")
    up = prep.floor[:3] if prep.floor is not None else np.array([0.0, 0.0, 1.0])
    model_c = voxel_downsample(prep.model, cfg.global_voxel_m)
    starts: list[F64] = []
    with timer.step("hypotheses"):
        for region in picked:
            starts += upright_hypotheses(model_c, region, up, cfg.global_yaw_steps)
            if cfg.ransac_hypotheses > 0:
                starts += fpfh_hypotheses(model_c, region, cfg.global_voxel_m, cfg)
    with timer.step("levels"):
        voxels = sorted({v for v in cfg.levels_m if v > prep.spacing} | {prep.spacing},
                        reverse=True)
        levels = build_levels(prep.scene, prep.model, voxels, cfg, fine_scene=prep.scene,
                              spacing=prep.spacing)
    with timer.step("register"):
        return refine(levels, starts, cfg, first_gate=min(cfg.first_correspondence_m, 0.15),
                      keep=max(cfg.keep_starts, 4))

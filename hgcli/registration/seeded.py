"""Seeded registration: coarse-to-fine ICP from a roughly placed seed hologram.

The model (source, base frame) is moved onto the scene (target, world): the result is
``robot_base2world``. A seed is only roughly right (up to 30 cm and 60 deg off), so the
first, coarsest level starts from several yaws about the seed's vertical axis, with a wide
correspondence gate and a robust kernel; the best few starts (by fitness) go on through the
finer levels, and the best at the finest level wins.

Backends: open3d (point-to-point, point-to-plane, GICP; robust kernels Tukey, Huber,
Cauchy) and small_gicp (point-to-point, point-to-plane, GICP; no robust kernels). open3d's
point-to-plane ICP runs as its numpy reproduction (``plane_icp``, the same poses to 1e-15,
tested against open3d), so a seeded registration does not load open3d for it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hgcli.frames import F64, invert, rotation_angle_deg, transform_points
from hgcli.registration.cleaning import estimate_normals, voxel_downsample
from hgcli.registration.config import Backend, IcpMethod, Kernel, RegisterConfig
from hgcli.registration.neighbours import NearestTree
from hgcli.registration.plane_icp import point_to_plane_icp
from hgcli.registration.quality import surface_fitness
from hgcli.registration.sampling import Cloud


@dataclass
class Level:
    """One resolution of the scene and the model, prepared for both backends (lazily)."""

    voxel: float
    scene: Cloud
    model: Cloud
    spacing: float
    _cache: dict[str, Any] = field(default_factory=dict)

    def o3d_scene(self, method: IcpMethod) -> Any:
        return self._o3d("scene", self.scene, method)

    def o3d_model(self, method: IcpMethod) -> Any:
        return self._o3d("model", self.model, method)

    def _o3d(self, which: str, cloud: Cloud, method: IcpMethod) -> Any:
        import open3d as o3d

        key = f"o3d_{which}_{'cov' if method == 'gicp' else 'n'}"
        if key not in self._cache:
            pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points))
            if cloud.normals is not None:
                pc.normals = o3d.utility.Vector3dVector(cloud.normals)
            if method == "gicp":
                pc.estimate_covariances(o3d.geometry.KDTreeSearchParamKNN(20))
            self._cache[key] = pc
        return self._cache[key]

    def sg_scene(self, method: IcpMethod) -> tuple[Any, Any]:
        import small_gicp

        key = f"sg_scene_{method}"
        if key not in self._cache:
            pc = small_gicp.PointCloud(self.scene.points)
            tree = small_gicp.KdTree(pc, num_threads=1)
            if method == "gicp":
                small_gicp.estimate_covariances(pc, tree, num_neighbors=20, num_threads=1)
            elif method == "point_to_plane":
                small_gicp.estimate_normals(pc, tree, num_neighbors=20, num_threads=1)
            self._cache[key] = (pc, tree)
        return self._cache[key]  # type: ignore[no-any-return]

    def sg_model(self, method: IcpMethod) -> Any:
        import small_gicp

        key = f"sg_model_{method}"
        if key not in self._cache:
            pc = small_gicp.PointCloud(self.model.points)
            if method == "gicp":
                tree = small_gicp.KdTree(pc, num_threads=1)
                small_gicp.estimate_covariances(pc, tree, num_neighbors=20, num_threads=1)
            self._cache[key] = pc
        return self._cache[key]

    def scene_tree(self) -> NearestTree:
        if "tree" not in self._cache:
            self._cache["tree"] = NearestTree(self.scene.points)
        tree: NearestTree = self._cache["tree"]
        return tree


def build_levels(scene: Cloud, model: Cloud, voxels: Sequence[float], cfg: RegisterConfig,
                 fine_scene: Cloud | None = None, spacing: float = 0.0) -> list[Level]:
    """Scene and model clouds per voxel size (coarse first), each with normals.

    ``fine_scene`` (already cleaned, with normals) is used as is for a level whose voxel
    equals the cleaning voxel, so the finest level does not pay twice. ``spacing`` is the
    cleaned scene's point spacing: a level is never finer than that.
    """
    levels = []
    for voxel in voxels:
        if fine_scene is not None and abs(voxel - cfg.voxel_size_m) < 1e-9:
            s = fine_scene
        else:
            # averaging the fine normals per voxel is as good as re-estimating, and cheaper
            s = voxel_downsample(fine_scene if fine_scene is not None else scene, voxel)
            if s.normals is None:
                s = estimate_normals(s, max(0.02, 2.5 * voxel),
                                     cfg.normals_max_nn)
        m = voxel_downsample(model, voxel) if voxel > 0.004 else model
        m = Cloud(m.points, m.normals)
        levels.append(Level(voxel, s, m, max(voxel, spacing)))
    return levels


def _kernel(kind: Kernel, scale: float) -> Any:
    import open3d as o3d

    reg = o3d.pipelines.registration
    if kind == "tukey":
        return reg.TukeyLoss(k=scale)
    if kind == "huber":
        return reg.HuberLoss(k=scale)
    if kind == "cauchy":
        return reg.CauchyLoss(k=scale)
    return reg.L2Loss()


def icp(level: Level, init: F64, *, method: IcpMethod, backend: Backend, kernel: Kernel,
        kernel_scale: float, max_correspondence: float, iterations: int) -> F64:
    """One ICP run at a level from ``init`` (model2world); returns the refined model2world."""
    if len(level.scene) < 10 or len(level.model) < 10:
        return init
    if backend == "small_gicp":
        import small_gicp

        target, tree = level.sg_scene(method)
        kind = {"point_to_point": "ICP", "point_to_plane": "PLANE_ICP", "gicp": "GICP"}[method]
        result = small_gicp.align(target, level.sg_model(method), tree, init_T_target_source=init,
                                  registration_type=kind,
                                  max_correspondence_distance=max_correspondence,
                                  num_threads=1, max_iterations=iterations)
        return np.asarray(result.T_target_source, dtype=np.float64)
    if method == "point_to_plane" and level.scene.normals is not None:
        # open3d's algorithm, reproduced: the process need not load open3d (0.6 s) for it
        return point_to_plane_icp(level.scene_tree(), level.scene.points, level.scene.normals,
                                  level.model.points, init,
                                  max_correspondence=max_correspondence, kernel=kernel,
                                  kernel_k=kernel_scale * max_correspondence,
                                  iterations=iterations)
    import open3d as o3d

    reg = o3d.pipelines.registration
    loss = _kernel(kernel, kernel_scale * max_correspondence)
    criteria = reg.ICPConvergenceCriteria(relative_fitness=1e-7, relative_rmse=1e-7,
                                          max_iteration=iterations)
    estimation: Any
    if method == "point_to_plane":
        estimation = reg.TransformationEstimationPointToPlane(loss)
    elif method == "gicp":
        estimation = reg.TransformationEstimationForGeneralizedICP(loss)
    else:
        estimation = reg.TransformationEstimationPointToPoint()
    source = level.o3d_model(method)
    target = level.o3d_scene(method)
    if method == "gicp":
        result = reg.registration_generalized_icp(source, target, max_correspondence, init,
                                                  estimation, criteria)
    else:
        result = reg.registration_icp(source, target, max_correspondence, init, estimation,
                                      criteria)
    return np.asarray(result.transformation, dtype=np.float64)


def fitness(level: Level, model2world: F64, threshold: float) -> tuple[float, float]:
    """Fraction of model points on the scene surface within ``threshold``, and their RMSE.

    Point-to-plane: a model point counts when a scene point lies within 2 scene spacings
    and the scene surface there passes within ``threshold`` of it, so a sparse scene (the
    paper's ``small`` density) is not penalised for its spacing.
    """
    pts = transform_points(model2world, level.model.points)
    return surface_fitness(level.scene, level.scene_tree(), pts,
                           max(threshold, 2.0 * level.spacing), threshold)


def yaw_about(pose: F64, yaw_deg: float) -> F64:
    """``pose`` turned by ``yaw_deg`` about its own z axis (the robot's A1 axis at the base)."""
    a = np.radians(yaw_deg)
    rz = np.eye(4)
    rz[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    out: F64 = pose @ rz
    return out


def distinct(a: F64, b: F64, translation_m: float, rotation_deg: float) -> bool:
    """True when two poses differ by more than the given translation or rotation."""
    d = invert(a) @ b
    return bool(np.linalg.norm(d[:3, 3]) > translation_m
                or rotation_angle_deg(a, b) > rotation_deg)


@dataclass(frozen=True)
class Candidate:
    """A pose with its fitness (at the fitness threshold) and inlier RMSE at the finest level."""

    pose: F64
    fitness: float
    rmse: float

    @property
    def score(self) -> float:
        # fitness first; among equal fitness a tighter fit wins (rmse is in metres, tiny)
        return self.fitness - 2.0 * self.rmse


def refine(levels: Sequence[Level], starts: Sequence[F64], cfg: RegisterConfig, *,
           first_gate: float | None = None, keep: int | None = None) -> list[Candidate]:
    """Coarse-to-fine ICP from each start; the candidates at the finest level, best first.

    At the first level every start runs; only the ``keep`` best distinct ones go finer.
    """
    keep = keep or cfg.keep_starts
    poses = list(starts)
    for li, level in enumerate(levels):
        if li == 0:
            gate = first_gate if first_gate is not None else cfg.first_correspondence_m
        else:
            gate = cfg.max_correspondence_m or max(2.5 * level.voxel, 2.0 * level.spacing)
        backend = cfg.coarse_backend if li == 0 else cfg.icp_backend
        poses = [icp(level, p, method=cfg.icp_method, backend=backend,
                     kernel=cfg.kernel, kernel_scale=cfg.kernel_scale,
                     max_correspondence=gate, iterations=cfg.max_iterations) for p in poses]
        if li == 0 and len(poses) > keep:
            threshold = max(cfg.fitness_threshold_m, level.voxel)
            scored = sorted(((fitness(level, p, threshold)[0], i) for i, p in
                             enumerate(poses)), reverse=True)
            chosen: list[F64] = []
            for fit, i in scored:
                if chosen and fit < cfg.keep_ratio * scored[0][0]:
                    break  # clearly worse than the best already at the coarse level
                if all(distinct(poses[i], c, cfg.distinct_translation_m / 2,
                                cfg.distinct_rotation_deg / 2) for c in chosen):
                    chosen.append(poses[i])
                if len(chosen) >= keep:
                    break
            poses = chosen
    finest = levels[-1]
    cands = []
    for p in poses:
        fit, rmse = fitness(finest, p, cfg.fitness_threshold_m)
        cands.append(Candidate(p, fit, rmse))
    return sorted(cands, key=lambda c: c.score, reverse=True)


def seeded_starts(seed_base2world: F64, yaws_deg: Sequence[float]) -> list[F64]:
    """The seed pose turned by each yaw offset about its own vertical axis."""
    return [yaw_about(seed_base2world, y) for y in yaws_deg]

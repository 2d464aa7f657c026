"""The register stage: spatial mesh + robot model + seed → ``robot_base2world``, scored.

Steps (each timed, each optional per the ``[register]`` config): sample the spatial mesh,
sample the model at the seed joints, crop around the seed, voxel grid, statistical outliers,
MLS, floor removal, normals; then seeded coarse-to-fine ICP (``seeded``), global search
(``global``) or seeded with a global fallback when the seeded verdict fails (``auto``); then
the quality assessment.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from hgcli.config import config_to_dict
from hgcli.errors import RegistrationError
from hgcli.frames import F64, check_transform
from hgcli.registration import cleaning
from hgcli.registration.config import RegisterConfig
from hgcli.registration.prepared import Prepared, Timer
from hgcli.registration.quality import Quality, assess, ground_truth_error, judge
from hgcli.registration.sampling import (
    Cloud,
    crop_mesh,
    model_cloud,
    robot_extent,
    sample_mesh,
)
from hgcli.registration.seeded import Candidate, build_levels, distinct, refine, seeded_starts
from hgcli.session.artifacts import Registration

if TYPE_CHECKING:
    from hgcli.robot.model import RobotModel
    from hgcli.session.model import SpatialMesh


def prepare(mesh: SpatialMesh, robot: RobotModel, joints: ArrayLike,
            seed_base2world: F64 | None, cfg: RegisterConfig, timer: Timer, *,
            extra_margin: float = 0.0) -> Prepared:
    """Sample, crop and clean the scene; sample the model (steps per config).

    The crop is a sphere around the seed of the robot's extent at the seed joints plus
    ``crop_margin_m`` (+ ``extra_margin``: global registration looks further, the seed may
    be far off). Without a seed the whole mesh is used.
    """
    model = timer.run("model", lambda: model_cloud(
        robot, joints, cfg.model_samples, kind=cfg.model_kind,
        drop_down_facing=cfg.model_drop_down_facing, drop_hidden=cfg.model_drop_hidden,
        seed=cfg.rng_seed))
    radius = (cfg.crop_radius_m or robot_extent(model) + cfg.crop_margin_m) + extra_margin
    cropping = cfg.crop and seed_base2world is not None
    center = seed_base2world[:3, 3].copy() if seed_base2world is not None else None
    raw = timer.run("sample", lambda: sample_mesh(
        mesh, cfg.sample_count, seed=cfg.rng_seed, center=center if cropping else None,
        radius=radius))
    scene = raw
    with timer.step("clean"):
        if cropping:
            assert center is not None
            scene = cleaning.crop_sphere(scene, center, radius)
            if len(scene) < 50:
                raise RegistrationError(
                    f"only {len(scene)} scene points within {radius:.2f} m of the seed at "
                    f"({center[0]:.2f}, {center[1]:.2f}, {center[2]:.2f})",
                    hint="the seed is far from the scanned surface: check the seed pose, or "
                         "use --method global")
        if center is None:
            center = np.median(raw.points, axis=0)
        floor = None
        if cfg.remove_floor:
            # the floor is most of a crop: drop it first, every later step gets cheaper
            base_z = float(center[2]) if seed_base2world is not None else float(
                np.percentile(scene.points[:, 2], 2))
            floor = cleaning.find_floor(scene, base_z, cfg.floor_distance_m, seed=cfg.rng_seed)
            if floor is not None:
                scene = cleaning.remove_plane(scene, floor, cfg.floor_distance_m)
        if cfg.voxel:
            scene = cleaning.voxel_downsample(scene, cfg.voxel_size_m)
        if len(scene) < 50:
            raise RegistrationError(f"only {len(scene)} scene points are left after cleaning",
                                    hint="the mesh holds nothing but floor near the seed")
        # one neighbour query serves the outlier filter, the spacing and the normals
        # (MLS brings its own normals: then only the outlier filter needs neighbours)
        k = cfg.outlier_neighbors if cfg.mls else max(cfg.outlier_neighbors, cfg.normals_max_nn)
        idx, d2 = cleaning.knn(scene.points, k + 1)
        keep = (cleaning.outlier_mask(d2, cfg.outlier_neighbors, cfg.outlier_std_ratio)
                if cfg.outliers else np.ones(len(scene), dtype=bool))
        spacing = float(np.median(np.sqrt(d2[keep, 1])))
    if cfg.mls:
        from hgcli.registration.mls import mls_resample

        radius_mls = max(cfg.mls_radius_m, 2.0 * spacing)
        kept = scene.select(keep)
        scene = timer.run("mls", lambda: mls_resample(kept, radius_mls, order=cfg.mls_order,
                                                      min_neighbors=cfg.mls_min_neighbors))
    else:
        with timer.step("normals"):
            normals = cleaning.pca_normals(scene.points, idx[:, :cfg.normals_max_nn + 1],
                                           keep, scene.normals)
            scene = Cloud(scene.points, normals).select(keep)
    if len(scene) < 50:
        raise RegistrationError(f"only {len(scene)} scene points are left after cleaning",
                                hint="the mesh holds nothing but floor near the seed")
    return Prepared(scene, model, center, radius, floor, spacing)


def _levels(prep: Prepared, cfg: RegisterConfig) -> list[Any]:
    voxels = sorted(set(cfg.levels_m), reverse=True)
    return build_levels(prep.scene, prep.model, voxels, cfg, fine_scene=prep.scene,
                        spacing=prep.spacing)


def _ambiguity(best: Candidate, others: list[Candidate], cfg: RegisterConfig) -> float:
    """The best distinct rival's score over the best score (0 when there is none)."""
    rivals = [c.score for c in others
              if distinct(best.pose, c.pose, cfg.distinct_translation_m,
                          cfg.distinct_rotation_deg)]
    if not rivals or best.score <= 0:
        return 0.0
    return float(max(0.0, *rivals) / best.score)


def register_seeded(prep: Prepared, seed_base2world: F64, cfg: RegisterConfig,
                    timer: Timer) -> tuple[Candidate, float]:
    """Coarse-to-fine ICP from yaw starts around the seed; the best candidate and ambiguity."""
    with timer.step("levels"):
        levels = _levels(prep, cfg)
    with timer.step("register"):
        cands = refine(levels, seeded_starts(seed_base2world, cfg.yaw_starts_deg), cfg)
    return cands[0], _ambiguity(cands[0], cands[1:], cfg)


def register_global_refined(mesh: SpatialMesh, robot: RobotModel, joints: ArrayLike,
                            seed_base2world: F64 | None, cfg: RegisterConfig,
                            timer: Timer) -> tuple[Candidate, float, Prepared]:
    """Global search on a coarse, wide scan; then the seeded refinement at full density.

    The search needs neither the full density nor the fine normals: it runs on a cloud
    cleaned at ``global_voxel_m`` from a quarter of the samples, over the seed's crop grown
    by ``global_crop_margin_m`` (everything without a seed). The best and the best distinct
    rival are then refined on the normal crop around the best; the ambiguity is their
    score ratio there.
    """
    from hgcli.registration.global_ import register_global

    if seed_base2world is not None and cfg.crop:
        # both scans below lie in this crop: cut the mesh once
        model = model_cloud(robot, joints, cfg.model_samples, kind=cfg.model_kind,
                            drop_down_facing=cfg.model_drop_down_facing,
                            drop_hidden=cfg.model_drop_hidden, seed=cfg.rng_seed)
        reach = cfg.crop_radius_m or robot_extent(model) + cfg.crop_margin_m
        with timer.step("sample"):
            mesh = crop_mesh(mesh, seed_base2world[:3, 3],
                             reach + cfg.global_crop_margin_m + 0.1)
    coarse_cfg = dataclasses.replace(
        cfg, voxel_size_m=max(cfg.global_voxel_m, cfg.voxel_size_m), mls=False,
        samples=max(cfg.sample_count // 4, min(cfg.sample_count, 16_000)))
    sub = Timer()
    coarse = prepare(mesh, robot, joints, seed_base2world, coarse_cfg, sub,
                     extra_margin=cfg.global_crop_margin_m)
    cands = register_global(coarse, seed_base2world, cfg, sub)
    for key, value in sub.times.items():
        timer.times[f"global_{key}"] = timer.times.get(f"global_{key}", 0.0) + value
    best = cands[0]
    rivals = [c for c in cands[1:] if distinct(best.pose, c.pose, cfg.distinct_translation_m,
                                               cfg.distinct_rotation_deg)]
    fine = prepare(mesh, robot, joints, best.pose, cfg, timer)
    with timer.step("levels"):
        levels = [lv for lv in _levels(fine, cfg) if lv.voxel <= 0.02] or _levels(fine, cfg)
    with timer.step("register"):
        starts = [best.pose] + [r.pose for r in rivals[:1]]
        refined = refine(levels, starts, cfg, first_gate=0.05, keep=2)
    return refined[0], _ambiguity(refined[0], refined[1:], cfg), fine


def register_scan(mesh: SpatialMesh, robot: RobotModel, joints: ArrayLike,
                  seed_base2world: ArrayLike | None, cfg: RegisterConfig, *,
                  true_base2world: ArrayLike | None = None) -> Registration:
    """Register ``robot`` (at ``joints``) in a spatial mesh; the result is never saved here.

    ``seed_base2world`` (4, 4) is the user's seed hologram (None: no seed, global only).
    ``true_base2world`` adds the ground-truth error when known (simulated sessions).
    """
    timer = Timer()
    t0 = time.perf_counter()
    c0 = time.process_time()
    seed = None if seed_base2world is None else check_transform(seed_base2world,
                                                                "seed_base2world")
    method: str = cfg.method
    scored: Quality | None = None
    if seed is None:
        if method == "seeded":
            raise RegistrationError("seeded registration needs a seed pose",
                                    hint="use --method global")
        method = "global"
    if method == "global":
        best, amb, prep = register_global_refined(mesh, robot, joints, seed, cfg, timer)
    else:
        assert seed is not None
        prep = prepare(mesh, robot, joints, seed, cfg, timer)
        best, amb = register_seeded(prep, seed, cfg, timer)
        if method == "auto":
            # the caller's gates do not send the search elsewhere: only a pose in doubt does
            ungated = dataclasses.replace(cfg, max_rms_m=None, min_fitness=None)
            with timer.step("score"):
                q = assess(prep.scene, prep.model, best.pose, robot.link_names, ungated,
                           ambiguity=amb, spacing=prep.spacing)
            method = "seeded"
            if not q.verdict["ok"]:
                # the seed was too far off: search globally, keep the better of the two
                gbest, gamb, gprep = register_global_refined(mesh, robot, joints, seed, cfg,
                                                             timer)
                if gbest.score > best.score:
                    best, amb, prep, method = gbest, gamb, gprep, "auto-global"
            if method == "seeded":
                # the same pose on the same scene: only the caller's gates judge it again
                scored = Quality(q.metrics, judge(q.metrics, cfg), q.link_offsets)
    if scored is None:
        with timer.step("score"):
            scored = assess(prep.scene, prep.model, best.pose, robot.link_names, cfg,
                            ambiguity=amb, spacing=prep.spacing)
    q = scored
    timer.times["total"] = time.perf_counter() - t0
    # CPU seconds of this process (all threads): on a shared machine a steadier cost figure
    timer.times["cpu_total"] = time.process_time() - c0
    gt = None if true_base2world is None else ground_truth_error(
        best.pose, check_transform(true_base2world, "true_base2world"))
    verdict = dict(q.verdict)
    verdict["link_offsets_m"] = q.link_offsets
    return Registration(robot_base2world=best.pose, method=method, success=bool(q.verdict["ok"]),
                        metrics=q.metrics, verdict=verdict, ground_truth_error=gt,
                        timing_s=timer.times, config=config_to_dict(cfg),
                        cleaned_cloud=np.asarray(prep.scene.points, np.float64))


def register_session(session_dir: Path | str, cfg: RegisterConfig, *,
                     robot: RobotModel | None = None) -> Registration:
    """Register the robot of a session directory (computes only: the caller saves).

    ``robot`` overrides the one the manifest names (e.g. a URDF with real CAD meshes).
    """
    from hgcli.robot import load_robot
    from hgcli.session.artifacts import load_ground_truth
    from hgcli.session.store import load_session

    t0 = time.perf_counter()
    session = load_session(session_dir)
    man = session.manifest
    model = robot if robot is not None else load_robot(man.robot)
    if tuple(man.joint_names) and tuple(man.joint_names) != model.joint_names:
        raise RegistrationError(
            f"{session_dir}: the session's joints ({', '.join(man.joint_names)}) are not the "
            f"robot's ({', '.join(model.joint_names)})", hint="pass the matching --robot")
    gt = load_ground_truth(session_dir)
    load_s = time.perf_counter() - t0
    reg = register_scan(session.mesh, model, np.asarray(man.joints_at_seed, float),
                        man.seed_base2world, cfg,
                        true_base2world=None if gt is None else gt.robot_base2world)
    timing = {"load": load_s, **reg.timing_s}
    timing["total"] = reg.timing_s["total"] + load_s
    return Registration(robot_base2world=reg.robot_base2world, method=reg.method,
                        success=reg.success, metrics=reg.metrics, verdict=reg.verdict,
                        ground_truth_error=reg.ground_truth_error, timing_s=timing,
                        config=reg.config, cleaned_cloud=reg.cleaned_cloud)

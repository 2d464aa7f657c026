"""The seeded path's own numpy steps against open3d, which stays the reference.

A seeded ``hgcli register`` no longer loads open3d (0.6 s of a 1.5 s process): its voxel
grid, floor RANSAC, visible-model ray casting and point-to-plane ICP are numpy. Each is
checked here against the open3d call it replaced, on the same inputs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import open3d as o3d
import pytest

from hgcli.frames import F64
from hgcli.registration import cleaning
from hgcli.registration.config import RegisterConfig
from hgcli.registration.occupancy import inside_mesh
from hgcli.registration.plane_icp import point_to_plane_icp
from hgcli.registration.sampling import Cloud, model_cloud, sample_mesh
from hgcli.registration.seeded import build_levels, yaw_about
from hgcli.robot import RobotModel
from hgcli.robot.geometry import posed_meshes
from tests.registration.scenes import JOINTS, Cell


def _unit(v: F64) -> F64:
    out: F64 = v / np.linalg.norm(v, axis=1, keepdims=True)
    return out


@pytest.mark.parametrize(("n", "size"), [(40_000, 0.01), (20_000, 0.04), (500, 0.2)])
def test_voxel_grid_gives_open3ds_points_and_normals(rng, n: int, size: float) -> None:
    pts = rng.normal(size=(n, 3)) * 0.3 + 1.5
    cloud = Cloud(pts, _unit(rng.normal(size=(n, 3))))
    ours = cleaning.voxel_downsample(cloud, size)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pc.normals = o3d.utility.Vector3dVector(cloud.normals)
    ref = pc.voxel_down_sample(size)
    ref_pts, ref_n = np.asarray(ref.points), _unit(np.asarray(ref.normals))
    assert ours.normals is not None and len(ours) == len(ref_pts)
    a, b = np.lexsort(ours.points.T), np.lexsort(ref_pts.T)
    # the same sums in the same order: the same bits, only the voxels' order differs
    np.testing.assert_array_equal(ours.points[a], ref_pts[b])
    np.testing.assert_allclose(ours.normals[a], ref_n[b], atol=1e-15)


def test_floor_plane_matches_open3ds_ransac(rng) -> None:
    for trial in range(5):
        floor = np.c_[rng.uniform(-1, 1, (20_000, 2)), rng.normal(0, 0.003, 20_000)]
        tilt = np.radians(rng.uniform(0, 5))
        rot = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)],
                        [0, np.sin(tilt), np.cos(tilt)]])
        floor = floor @ rot.T + [0.0, 0.0, rng.uniform(-0.5, 0.5)]
        clutter = rng.uniform(-1, 1, (10_000, 3)) * [1, 1, 0.5] + [0.0, 0.0, 0.3]
        pts = np.concatenate([floor, clutter])
        ours, mask = cleaning.fit_plane(pts, 0.012, seed=trial)
        o3d.utility.random.seed(trial)
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        model, _ = pc.segment_plane(distance_threshold=0.012, ransac_n=3,
                                    num_iterations=200)
        ref = np.asarray(model) / np.linalg.norm(np.asarray(model)[:3])
        ours, ref = ours * np.sign(ours[2]), ref * np.sign(ref[2])
        assert np.degrees(np.arccos(min(1.0, ours[:3] @ ref[:3]))) < 0.05
        assert abs(ours[3] - ref[3]) < 2e-4
        ref_mask = np.abs(pts @ ref[:3] + ref[3]) <= 0.012
        assert np.mean(mask != ref_mask) < 0.005
    # the same points give the same plane (open3d's parallel RANSAC does not promise it)
    np.testing.assert_array_equal(cleaning.fit_plane(pts, 0.012, seed=4)[0],
                                  cleaning.fit_plane(pts, 0.012, seed=4)[0])


def test_inside_a_link_agrees_with_open3ds_occupancy(kr5: RobotModel, rng) -> None:
    meshes = posed_meshes(kr5, JOINTS, None, "visual")
    every = np.concatenate([np.asarray(m.vertices) for m in meshes.values()])
    pts = rng.uniform(every.min(axis=0), every.max(axis=0), (30_000, 3)).astype(np.float32)
    inside_any = 0
    for mesh in meshes.values():
        v = np.asarray(mesh.vertices, np.float32)
        f = np.asarray(mesh.faces)
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(f.astype(np.uint32)))
        ref = scene.compute_occupancy(o3d.core.Tensor(pts)).numpy() > 0.5
        ours = inside_mesh(v.astype(np.float64), f, pts.astype(np.float64))
        np.testing.assert_array_equal(ours, ref)
        inside_any += int(ref.sum())
    assert inside_any > 1000  # the test saw many inside points, not only outside ones


# the shipped sessions' seed joints as well: there some probes of one link land on another
# link's face (where two links share a flange plane)
SHIPPED = Path(__file__).resolve().parents[2] / "sessions"


@pytest.mark.parametrize("joints", ["test", "kr5_push_a1", "kr5_tool_drag"])
def test_model_cloud_keeps_the_points_open3d_would(kr5: RobotModel, joints: str) -> None:
    from hgcli.session.store import load_manifest

    q = JOINTS if joints == "test" else np.asarray(
        load_manifest(SHIPPED / joints).joints_at_seed, float)
    cloud = model_cloud(kr5, q, 6000, drop_down_facing=False, drop_hidden=False, seed=0)
    visible = model_cloud(kr5, q, 6000, drop_down_facing=False, seed=0)
    kept = {tuple(p) for p in visible.points}
    ours = np.array([tuple(p) not in kept for p in cloud.points])
    probe = (cloud.points + 0.003 * cloud.normals).astype(np.float32)
    hidden = np.zeros(len(cloud), dtype=bool)
    on_face = np.zeros(len(cloud), dtype=bool)
    names = list(kr5.link_names)
    for name, mesh in posed_meshes(kr5, q, None, "visual").items():
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                            o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))
        others = np.flatnonzero(cloud.link != names.index(name))
        occ = scene.compute_occupancy(o3d.core.Tensor(probe[others])).numpy() > 0.5
        hidden[others[occ]] = True
        near = scene.compute_distance(o3d.core.Tensor(probe[others])).numpy() < 1e-6
        on_face[others[near]] = True
    assert 0 < hidden.sum() < len(cloud)
    # a probe on another link's face counts as inside it (the solid is closed); open3d's
    # single float32 ray decides those by rounding. Everywhere else the answers agree.
    differ = ours != hidden
    assert np.all(on_face[differ]) and differ.sum() <= 0.005 * len(cloud)


def _o3d_plane_icp(scene: Cloud, model: Cloud, init: F64, gate: float) -> F64:
    reg = o3d.pipelines.registration
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model.points))
    dst = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene.points))
    dst.normals = o3d.utility.Vector3dVector(scene.normals)
    result = reg.registration_icp(
        src, dst, gate, init, reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=gate)),
        reg.ICPConvergenceCriteria(relative_fitness=1e-7, relative_rmse=1e-7,
                                   max_iteration=30))
    return np.asarray(result.transformation)


def test_plane_icp_gives_open3ds_poses(kr5: RobotModel, cell: Cell) -> None:
    from scipy.spatial import cKDTree

    cfg = RegisterConfig()
    scene = sample_mesh(cell.mesh, 60_000, seed=1)
    scene = cleaning.voxel_downsample(scene, 0.01)
    model = model_cloud(kr5, cell.joints, 4000, seed=2)
    levels = build_levels(scene, model, [0.04, 0.02], cfg)
    worst = 0.0
    for level in levels:
        gate = 2.5 * level.voxel
        tree = cKDTree(level.scene.points)
        for yaw, shift in [(0.0, 0.0), (8.0, 0.03), (-15.0, -0.05), (25.0, 0.08)]:
            init = yaw_about(cell.base2world, yaw)
            init[:3, 3] += shift
            assert level.scene.normals is not None
            ours = point_to_plane_icp(tree, level.scene.points, level.scene.normals,
                                      level.model.points, init, max_correspondence=gate,
                                      kernel="tukey", kernel_k=gate, iterations=30)
            ref = _o3d_plane_icp(level.scene, level.model, init, gate)
            worst = max(worst, float(np.abs(ours - ref).max()))
            assert not np.allclose(ref, init)  # the ICP moved: the check is not vacuous
    assert worst < 1e-9

"""The TSDF scan model against the cell's true surfaces and its own noise model."""

from __future__ import annotations

import numpy as np
import pytest

from hgcli.robot import RobotModel
from hgcli.sim import SimulateConfig, make_scan
from hgcli.sim.cell import Box, Cell, build_cell
from hgcli.sim.scan import rng_for
from hgcli.sim.scenarios import seed_joints
from hgcli.sim.tsdf_scan import (
    DepthCamera,
    TofNoise,
    depth_frame,
    look_at,
    raycast_cell,
    tsdf_scan_cell,
)


def _cell(kr5: RobotModel, **kw: object) -> tuple[SimulateConfig, Cell]:
    cfg = SimulateConfig(scan_model="tsdf", density="big", clutter=0, tool=False,
                         cables=False, scan_viewpoints=5, base_pose=(0.3, -0.2, 0.0, 25.0),
                         seed_rng=5, **kw)  # type: ignore[arg-type]
    return cfg, build_cell(cfg, kr5, seed_joints(cfg, kr5), rng_for(cfg, 1))


def test_depth_noise_on_a_wall_is_the_models_sigma(kr5: RobotModel) -> None:
    """A wall seen head-on from 2.5 m: range errors scatter with sigma(2.5 m), unbiased."""
    _, cell = _cell(kr5, walls=False, table=False)
    at = np.eye(4)
    at[:3, 3] = [10.0, 0.0, 1.5]
    cell = Cell(cell.robot, cell.robot_base2world, cell.joints,
                [Box(at, np.array([0.05, 3.0, 3.0]), 1)], (), {})
    cell.robot_meshes = {}  # the wall alone
    rc = raycast_cell(cell)
    eye = np.array([10.0 - 0.05 - 2.5, 0.0, 1.5])
    noise = TofNoise(dropout=0.0, flying_fraction=0.0)
    cam = DepthCamera(width=64, height=48, fov_deg=20.0)
    depth, _ = depth_frame(rc, look_at(eye, eye + np.array([1.0, 0.0, 0.0])), cam, noise, 5.0,
                           np.random.default_rng(0))
    k = cam.intrinsic()
    u, v = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    ray_len = np.sqrt(1 + ((u + 0.5 - k[0, 2]) / k[0, 0]) ** 2
                      + ((v + 0.5 - k[1, 2]) / k[1, 1]) ** 2)
    true_range = 2.5 * ray_len  # the wall is a plane 2.5 m ahead
    err = depth * ray_len - true_range
    expected = float(noise.sigma(2.5))
    assert abs(np.std(err) / expected - 1.0) < 0.1
    assert abs(np.mean(err)) < 0.2 * expected


def test_tsdf_scan_lies_within_its_noise_of_the_true_surfaces(kr5: RobotModel) -> None:
    import trimesh

    cfg, cell = _cell(kr5, walls=False, tsdf_voxel_m=0.015, outlier_fraction=0.0)
    mesh, labels, eyes, stats = tsdf_scan_cell(cfg, cell, np.random.default_rng(1),
                                               camera=DepthCamera(width=160, height=144))
    assert stats["frames"] == len(eyes) > 10 and stats["depth_pixels_flying"] > 0
    true = trimesh.util.concatenate(list(cell.robot_meshes.values())
                                    + [m for _, m in cell.environment_meshes()])
    query = trimesh.proximity.ProximityQuery(true)
    rng = np.random.default_rng(2)
    verts = np.asarray(mesh.vertices)
    pick = rng.choice(len(verts), 4000, replace=False)
    _, dist, _ = query.on_surface(verts[pick])
    # the fused surface's error is the depth noise at the typical range, averaged over
    # frames; edges (marching cubes rounds them) and flying pixels fused in make a tail
    sigma = float(TofNoise().sigma(np.median(np.linalg.norm(verts[pick] - eyes.mean(0), axis=1))))
    assert np.median(dist) < sigma
    assert np.quantile(dist, 0.9) < 3.0 * sigma
    # and the robot is in it: most of the arm's up-facing surface (some is hidden under
    # other links, or seen by too few frames) has scan within 2 cm
    robot = trimesh.util.concatenate(list(cell.robot_meshes.values()))
    pts, face = trimesh.sample.sample_surface(robot, 3000, seed=3)
    up = robot.face_normals[face][:, 2] > 0.5
    _, back, _ = trimesh.proximity.ProximityQuery(
        trimesh.Trimesh(verts, np.asarray(mesh.faces), process=False)).on_surface(pts[up])
    assert np.mean(back < 0.02) > 0.65
    assert np.mean(labels == 4) > 0.02  # robot triangles are labelled as such


@pytest.mark.parametrize("density", ["small"])
def test_make_scan_selects_the_tsdf_model_and_decimates(kr5: RobotModel, density: str) -> None:
    cfg = SimulateConfig(scan_model="tsdf", density=density, tsdf_voxel_m=0.02, walls=False,
                         scan_viewpoints=3, clutter=0, seed_rng=2)  # type: ignore[arg-type]
    scan = make_scan(cfg, robot=kr5)
    assert scan.stats["scan_model"] == "tsdf"
    # the paper's small density: about 1,000 triangles per m² of surface
    assert 600 < scan.stats["triangles_per_m2"] < 1300


def test_the_same_seed_gives_the_same_tsdf_scan(kr5: RobotModel) -> None:
    """The volume's parallel fusion orders its blocks differently from run to run; the
    scan must not: same seed, same bytes (decimation breaks ties by order)."""
    cfg = SimulateConfig(scan_model="tsdf", density="small", tsdf_voxel_m=0.02, walls=False,
                         scan_viewpoints=3, clutter=0, seed_rng=3)
    scans = [make_scan(cfg, robot=kr5) for _ in range(3)]
    for other in scans[1:]:
        assert np.array_equal(other.mesh.vertices, scans[0].mesh.vertices)
        assert np.array_equal(other.mesh.faces, scans[0].mesh.faces)

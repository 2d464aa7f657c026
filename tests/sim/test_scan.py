"""The simulated spatial mesh against what the cell truly is."""

from __future__ import annotations

import numpy as np
import pytest

from hgcli.frames import rotation_angle_deg
from hgcli.robot import RobotModel
from hgcli.robot.meshes import sample_surface
from hgcli.sim import SimulateConfig, make_scan
from hgcli.sim.cell import FLOOR, OUTLIER, ROBOT, TABLE


def _distance_to_mesh(points: np.ndarray, verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(verts.astype(np.float32)),
                        o3d.core.Tensor(faces.astype(np.uint32)))
    d: np.ndarray = scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()
    return d


def test_robot_surface_lies_within_noise_of_the_mesh_at_the_true_pose(kr5: RobotModel) -> None:
    noise = 0.003
    cfg = SimulateConfig(voxel_m=0.015, vertex_noise_m=noise, occlusion=False,
                         outlier_fraction=0.0, table=False, walls=False, clutter=0,
                         base_pose=(0.4, -0.2, 0.0, 30.0), seed_rng=1)
    scan = make_scan(cfg, robot=kr5)
    pts, _, _ = sample_surface(kr5, scan.joints, 4000, base2world=scan.robot_base2world,
                               seed=2, drop_down_facing=True)
    d = _distance_to_mesh(pts, scan.mesh.vertices, scan.mesh.faces)
    # Noise (3 mm per axis) plus the grid's rounding of edges; samples on faces hidden where
    # links overlap are not on the outer surface, so a tail is allowed.
    assert np.median(d) < 0.004
    assert np.quantile(d, 0.8) < 0.008
    # The same samples at a pose 5 cm off are clearly farther: the mesh pins the pose.
    shifted = pts + np.array([0.05, 0.0, 0.0])
    assert np.median(_distance_to_mesh(shifted, scan.mesh.vertices, scan.mesh.faces)) > 0.015


def test_floor_is_flat_at_zero_with_the_configured_noise(kr5: RobotModel) -> None:
    noise = 0.004
    scan = make_scan(SimulateConfig(vertex_noise_m=noise, outlier_fraction=0.0, seed_rng=2),
                     robot=kr5)
    floor_faces = scan.mesh.faces[scan.face_labels == FLOOR]
    z = scan.mesh.vertices[np.unique(floor_faces), 2]
    # Robust statistics: vertices where the floor meets walls, legs and the base are
    # rounded by the grid and count as outliers here.
    assert abs(np.median(z)) < 0.0005
    mad_sigma = 1.4826 * np.median(np.abs(z - np.median(z)))
    assert mad_sigma == pytest.approx(noise, rel=0.1)


def test_seed_pose_is_off_by_exactly_the_seed_error(kr5: RobotModel) -> None:
    cfg = SimulateConfig(seed_error=(0.12, 25.0), base_pose=(1.0, 0.5, 0.0, -40.0),
                         seed_rng=9)
    scan = make_scan(cfg, robot=kr5)
    true = scan.robot_base2world
    assert np.allclose(true[:3, 3], [1.0, 0.5, 0.0])
    assert rotation_angle_deg(true, np.eye(4)) == pytest.approx(40.0)
    offset = scan.seed_base2world[:3, 3] - true[:3, 3]
    assert np.linalg.norm(offset) == pytest.approx(0.12)
    assert offset[2] == pytest.approx(0.0)
    assert rotation_angle_deg(true, scan.seed_base2world) == pytest.approx(25.0)


def test_small_density_spends_about_one_triangle_per_thousandth_m2(kr5: RobotModel) -> None:
    scan = make_scan(SimulateConfig(density="small", outlier_fraction=0.0), robot=kr5)
    # "1,000 triangles per m³" read as 1,000 triangles for a cube of space a square
    # metre of surface crosses (docs/simulate.md): about 1,000 triangles per m².
    assert 700 < scan.stats["triangles_per_m2"] < 1400
    assert scan.samples == 16_000
    big = SimulateConfig(density="big")
    assert big.effective_voxel_m == pytest.approx(0.01)
    assert big.effective_samples == 256_000


def _components(faces: np.ndarray, n_verts: int) -> np.ndarray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rows = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    cols = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_verts, n_verts))
    _, labels = connected_components(graph, directed=False)
    out: np.ndarray = labels[faces[:, 0]]
    return out


@pytest.mark.parametrize(("gap", "fused"), [(0.02, True), (0.3, False)])
def test_a_near_table_fuses_with_the_robot(kr5: RobotModel, gap: float, fused: bool) -> None:
    cfg = SimulateConfig(table_distance_m=gap, walls=False, clutter=0, occlusion=False,
                         vertex_noise_m=0.0, outlier_fraction=0.0, tool=False, cables=False,
                         joints_deg=(0.0, -60.0, 100.0, 0.0, 0.0, 0.0), seed_rng=3)
    scan = make_scan(cfg, robot=kr5)
    # The floor joins everything standing on it: judge the mesh above the floor only.
    above = scan.mesh.vertices[scan.mesh.faces].min(axis=1)[:, 2] > 0.12
    comp = _components(scan.mesh.faces[above], len(scan.mesh.vertices))
    labels = scan.face_labels[above]
    robot = set(comp[labels == ROBOT])
    table = set(comp[labels == TABLE])
    assert bool(robot & table) == fused


def test_occlusion_removes_what_no_viewpoint_sees(kr5: RobotModel) -> None:
    base = {"outlier_fraction": 0.0, "vertex_noise_m": 0.0, "seed_rng": 4}
    seen = make_scan(SimulateConfig(**base), robot=kr5)  # type: ignore[arg-type]
    full = make_scan(SimulateConfig(occlusion=False, **base), robot=kr5)  # type: ignore[arg-type]

    def table_undersides(scan: object) -> int:
        v, f = scan.mesh.vertices, scan.mesh.faces  # type: ignore[attr-defined]
        tri = v[f]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        z = tri.mean(axis=1)[:, 2]
        under = (scan.face_labels == TABLE) & (n[:, 2] < -0.9) & (z > 0.6)  # type: ignore[attr-defined]
        return int(under.sum())

    # Nobody at head height sees the underside of the table top.
    assert table_undersides(full) > 20
    assert table_undersides(seen) <= table_undersides(full) // 20
    assert len(seen.mesh.faces) < len(full.mesh.faces)


def test_outliers_float_off_the_surfaces(kr5: RobotModel) -> None:
    scan = make_scan(SimulateConfig(outlier_fraction=0.02, vertex_noise_m=0.0, seed_rng=5),
                     robot=kr5)
    is_out = scan.face_labels == OUTLIER
    assert is_out.sum() == round(0.02 * (len(is_out) - is_out.sum()))
    cen = scan.mesh.vertices[scan.mesh.faces[is_out]].mean(axis=1)
    rest = scan.mesh.faces[~is_out]
    d = _distance_to_mesh(cen, scan.mesh.vertices, rest)
    assert np.median(d) > 0.04


@pytest.mark.parametrize("extras", [True, False])
def test_extras_the_model_lacks_are_in_the_scan(kr5: RobotModel, extras: bool) -> None:
    cfg = SimulateConfig(tool=extras, cables=extras, outlier_fraction=0.0, seed_rng=6)
    scan = make_scan(cfg, robot=kr5)
    from hgcli.sim.cell import ROBOT_EXTRA

    n_extra = int(np.sum(scan.face_labels == ROBOT_EXTRA))
    assert (n_extra > 30) == extras
    # Sampled robot-model points near the torch: with the torch present the scan has
    # surface beyond the flange where the model has none.
    tool0 = scan.robot_base2world @ kr5.link_pose(scan.joints, "tool0")
    tip = tool0[:3, :3] @ np.array([0.0, 0.0, 0.12]) + tool0[:3, 3]
    d = _distance_to_mesh(tip[None], scan.mesh.vertices, scan.mesh.faces)[0]
    assert (d < 0.04) == extras


def test_with_occlusion_the_seen_robot_surface_stays_within_noise(kr5: RobotModel) -> None:
    cfg = SimulateConfig(voxel_m=0.015, vertex_noise_m=0.003, outlier_fraction=0.0,
                         walls=False, clutter=0, table=False, seed_rng=7)
    scan = make_scan(cfg, robot=kr5)
    pts, _, _ = sample_surface(kr5, scan.joints, 4000, base2world=scan.robot_base2world,
                               seed=3, drop_down_facing=True)
    robot_faces = scan.mesh.faces[scan.face_labels == ROBOT]
    d = _distance_to_mesh(pts, scan.mesh.vertices, robot_faces)
    hole = d > 0.03
    # Some of the robot was never seen from the scan path (its back, under the arm) ...
    assert 0.03 < hole.mean() < 0.6
    # ... and what was seen is where the robot truly is.
    assert np.median(d[~hole]) < 0.004
    assert np.quantile(d[~hole], 0.8) < 0.008

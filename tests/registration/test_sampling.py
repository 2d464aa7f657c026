"""Sampling the spatial mesh and the robot model."""

from __future__ import annotations

import numpy as np
import pytest

from hgcli.errors import RegistrationError
from hgcli.registration.sampling import model_cloud, sample_mesh
from hgcli.robot.meshes import posed_meshes
from hgcli.session.model import SpatialMesh
from tests.registration.scenes import JOINTS


def _two_triangles() -> SpatialMesh:
    # a 1 x 1 triangle at z = 0 and a 2 x 2 one at z = 1: areas 0.5 and 2
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [2, 0, 1], [0, 2, 1]], float)
    return SpatialMesh(v, np.array([[0, 1, 2], [3, 4, 5]]))


def test_samples_are_on_the_faces_and_spread_by_area() -> None:
    cloud = sample_mesh(_two_triangles(), 20_000, seed=1)
    assert len(cloud) == 20_000
    upper = cloud.points[:, 2] > 0.5
    assert abs(upper.mean() - 0.8) < 0.02  # area share 2 / 2.5
    low, high = cloud.points[~upper], cloud.points[upper]
    assert np.all(low[:, 0] + low[:, 1] <= 1 + 1e-9)
    assert np.all(high[:, 0] + high[:, 1] <= 2 + 1e-9)
    np.testing.assert_allclose(np.abs(cloud.normals[:, 2]), 1.0)


def test_nan_faces_are_skipped_and_an_all_nan_mesh_is_an_error() -> None:
    mesh = _two_triangles()
    v = mesh.vertices.copy()
    v[4] = np.nan
    cloud = sample_mesh(SpatialMesh(v, mesh.faces), 1000)
    assert np.all(np.isfinite(cloud.points)) and np.all(cloud.points[:, 2] == 0)
    with pytest.raises(RegistrationError, match="no finite triangle"):
        sample_mesh(SpatialMesh(np.full((3, 3), np.nan), np.array([[0, 1, 2]])), 10)


def test_crop_keeps_the_per_mesh_sample_count_near_the_centre() -> None:
    cloud = sample_mesh(_two_triangles(), 5000, center=[0.2, 0.2, 0.0], radius=0.5)
    assert len(cloud) == 5000
    assert np.all(cloud.points[:, 2] == 0)  # only the triangle near the centre


def test_model_cloud_keeps_only_surfaces_a_headset_can_see(kr5) -> None:
    cloud = model_cloud(kr5, JOINTS, 4000, seed=2)
    assert 2000 < len(cloud) <= 4000
    assert np.all(cloud.normals[:, 2] > -0.7)  # nothing facing the floor
    # independent check (trimesh's ray test): no kept point lies inside another link
    meshes = posed_meshes(kr5, JOINTS, kind="visual")
    names = list(kr5.link_names)
    probe = cloud.points + 0.003 * cloud.normals
    for name, mesh in meshes.items():
        others = cloud.link != names.index(name)
        inside = mesh.contains(probe[others][::7])
        assert inside.mean() < 0.01, name
    # and some points were dropped as hidden where links overlap
    full = model_cloud(kr5, JOINTS, 4000, seed=2, drop_hidden=False)
    assert len(full) - len(cloud) > 50


def test_model_cloud_without_geometry_is_a_clear_error(tmp_path) -> None:
    from hgcli.robot import load_robot

    urdf = tmp_path / "bare.urdf"
    urdf.write_text("""<robot name="bare"><link name="base_link"/><link name="l1"/>
      <joint name="j1" type="revolute"><parent link="base_link"/><child link="l1"/>
      <axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint></robot>""")
    robot = load_robot(urdf)
    with pytest.raises(RegistrationError, match="no visual geometry"):
        model_cloud(robot, [0.0], 100)

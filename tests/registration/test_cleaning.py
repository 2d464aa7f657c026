"""Cleaning steps against clouds with known content."""

from __future__ import annotations

import numpy as np

from hgcli.registration import cleaning
from hgcli.registration.sampling import Cloud


def _plane(rng: np.random.Generator, n: int, z: float = 0.0, size: float = 2.0) -> np.ndarray:
    p = rng.uniform(-size / 2, size / 2, (n, 3))
    p[:, 2] = z + rng.normal(0, 0.002, n)
    return p


def test_statistical_outlier_removal_removes_injected_outliers(rng) -> None:
    surface = _plane(rng, 20_000)
    outliers = rng.uniform(-1, 1, (200, 3))
    outliers[:, 2] = rng.uniform(0.1, 0.4, 200) * rng.choice([-1, 1], 200)
    cloud = Cloud(np.concatenate([surface, outliers]))
    kept = cleaning.remove_statistical_outliers(cloud, 12, 2.5)
    is_out = np.abs(kept.points[:, 2]) > 0.05
    assert is_out.sum() <= 10  # >= 95 % of the outliers gone
    assert len(kept) - is_out.sum() >= 0.98 * len(surface)  # <= 2 % of the surface lost


def test_crop_and_voxel_grid(rng) -> None:
    cloud = Cloud(_plane(rng, 50_000))
    crop = cleaning.crop_sphere(cloud, [0.0, 0.0, 0.0], 0.5)
    assert np.all(np.linalg.norm(crop.points, axis=1) <= 0.5)
    assert abs(len(crop) / len(cloud) - np.pi * 0.25 / 4.0) < 0.02
    grid = cleaning.voxel_downsample(cloud, 0.05)
    # a 2 x 2 m plane in 5 cm cells: at most 40 x 40 cells, (plus noise in z: one layer)
    assert 1500 <= len(grid) <= 1700


def test_floor_is_found_and_removed_but_a_table_top_is_not_the_floor(rng) -> None:
    floor = _plane(rng, 20_000, z=0.0, size=3.0)
    table = _plane(rng, 8_000, z=0.75, size=0.8)
    box = rng.uniform([-0.2, -0.2, 0.0], [0.2, 0.2, 1.2], (5000, 3))
    cloud = Cloud(np.concatenate([floor, table, box]))
    plane = cleaning.find_floor(cloud, 0.0, 0.01)
    assert plane is not None
    np.testing.assert_allclose(plane[:3], [0, 0, 1], atol=0.01)
    assert abs(plane[3]) < 0.005
    rest = cleaning.remove_plane(cloud, plane, 0.01)
    assert np.sum(rest.points[:, 2] < 0.005) < 50
    assert np.sum(rest.points[:, 2] > 0.7) > 0.9 * (8000 + 5000 * 0.5 / 1.2)
    # a seed 0.7 m up finds no floor there: a table top is not taken for the floor
    assert cleaning.find_floor(Cloud(table), 0.0, 0.01) is None


def test_normals_take_the_side_of_the_mesh_normals(rng) -> None:
    p = _plane(rng, 5000)
    hint = np.tile([0.0, 0.0, -1.0], (len(p), 1))
    out = cleaning.estimate_normals(Cloud(p, hint), 0.05, 20)
    assert np.all(out.normals[:, 2] < 0) and np.median(out.normals[:, 2]) < -0.99

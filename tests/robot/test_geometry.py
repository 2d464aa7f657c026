"""Link geometry as arrays: the same meshes, poses and surface samples trimesh gives."""

from __future__ import annotations

import numpy as np
import pytest

from hgcli.robot import geometry as arrays
from hgcli.robot import load_robot, meshes
from hgcli.robot.geometry import build_geometry

KR5 = load_robot("kr5_arc")
Q = np.radians([20.0, -70.0, 100.0, 30.0, -40.0, 60.0])
B2W = np.array([[0.0, -1.0, 0.0, 0.4], [1.0, 0.0, 0.0, -0.2], [0.0, 0.0, 1.0, 0.8],
                [0.0, 0.0, 0.0, 1.0]])


@pytest.mark.parametrize("kind", ["collision", "visual"])
def test_posed_link_meshes_are_trimeshs(kind: str) -> None:
    want = meshes.posed_meshes(KR5, Q, B2W, kind)  # type: ignore[arg-type]
    got = arrays.posed_meshes(KR5, Q, B2W, kind)  # type: ignore[arg-type]
    assert list(got) == list(want)
    for name, mesh in want.items():
        np.testing.assert_allclose(got[name].vertices, mesh.vertices, atol=1e-12)
        np.testing.assert_array_equal(got[name].faces, mesh.faces)
        np.testing.assert_allclose(got[name].triangles, mesh.triangles, atol=1e-12)


def test_surface_samples_are_the_same_draw() -> None:
    want = meshes.sample_surface(KR5, Q, 5000, base2world=B2W, kind="collision", seed=3)
    got = arrays.sample_surface(KR5, Q, 5000, base2world=B2W, kind="collision", seed=3)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_hulls_contain_their_link_and_bound_it_tightly() -> None:
    """Every vertex of a link lies inside its hull's planes, and every hull plane touches
    the link (an independent check of the planes the zones are made of)."""
    geometry = build_geometry(KR5)
    for name, mesh in geometry.collision.items():
        hull = geometry.hulls[name]
        assert hull.normals is not None
        np.testing.assert_allclose(np.linalg.norm(hull.normals, axis=1), 1.0, atol=1e-9)
        offsets = np.einsum("ij,ij->i", hull.normals, hull.vertices[hull.faces[:, 0]])
        reach = mesh.vertices @ hull.normals.T - offsets
        assert reach.max() < 1e-9
        np.testing.assert_allclose(reach.max(axis=0), 0.0, atol=1e-9)

"""Shared helpers for the importer tests: a small mesh file and an ingest call."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.session.formats.headset_writers import write_device_portal_obj

# The y-up right-handed headset frame to REP-103, written out from headset-formats.md:
# (x, y, z) -> (-z, -x, y).
YUP2WORLD = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
# Unity (left-handed, y up, z forward): (x, y, z) -> (z, -x, y).
UNITY2WORLD = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def cube(size: float = 1.0, centre: tuple[float, float, float] = (0.0, 0.0, 0.0)
         ) -> tuple[np.ndarray, np.ndarray]:
    """A closed cube with outward (counter-clockwise) faces: vertices (8, 3), faces (12, 3)."""
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    v = (v - 0.5) * size + np.asarray(centre)
    faces = np.array([
        [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
        [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],
    ])
    return v, faces


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Positive for a closed mesh whose faces wind counter-clockwise seen from outside."""
    tri = vertices[faces]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


@pytest.fixture
def mesh_file(tmp_path: Path) -> Path:
    """A small Device Portal OBJ of one cube, to go with hand-only recordings."""
    path = tmp_path / "cell.obj"
    write_device_portal_obj(path, [cube(1.0, (0.0, 1.0, -2.0))])
    return path

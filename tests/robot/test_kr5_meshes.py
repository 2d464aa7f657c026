"""The committed KR 5 arc link meshes: reproducible, closed, and shaped like the real arm.

The reference figures below are the published per-link extents and zero-pose envelope of
the KUKA KR 5 arc (ROS-Industrial kuka_kr5_support, cross-checked against the ARTE DH
table), written out here on purpose as an independent source: the mesh script keeps its
own copy.
"""

from __future__ import annotations

import importlib.util
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import trimesh

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "robots" / "make_kr5_meshes.py"
ROBOT_DIR = ROOT / "robots" / "kr5_arc"
MESH_DIR = ROBOT_DIR / "meshes"
URDF = ROBOT_DIR / "kr5_arc.urdf"
KINDS = ("visual", "collision")
TOLERANCE = 0.02  # metres

# Published extents of the real link geometry, each in its link's own frame (metres).
PUBLISHED_EXTENTS = {
    "base_link": ((-0.367, 0.165), (-0.211, 0.165), (0.0, 0.225)),
    "link_1": ((-0.196, 0.287), (-0.199, 0.267), (-0.108, 0.225)),
    "link_2": ((-0.083, 0.668), (-0.124, 0.084), (-0.310, 0.162)),
    "link_3": ((-0.276, 0.351), (-0.191, 0.088), (-0.303, 0.138)),
    "link_4": ((-0.079, 0.076), (-0.066, 0.066), (-0.664, -0.351)),
    "link_5": ((-0.049, 0.109), (-0.049, 0.049), (-0.043, 0.058)),
    "link_6": ((-0.025, 0.025), (-0.025, 0.025), (-0.115, -0.109)),
}
# Published envelope of the whole arm at all joints 0, in base_link (x, y, z).
PUBLISHED_ENVELOPE = ((-0.367, 1.515), (-0.310, 0.199), (0.0, 0.591))
PUBLISHED_TOOL0_AT_ZERO = (1.515, 0.0, 0.520)
LINKS = tuple(PUBLISHED_EXTENTS)


def _load_script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("make_kr5_meshes", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _mesh(kind: str, link: str) -> trimesh.Trimesh:
    mesh = trimesh.load(MESH_DIR / kind / f"{link}.stl", file_type="stl")
    assert isinstance(mesh, trimesh.Trimesh)
    return mesh


def _rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _zero_pose_frames() -> dict[str, np.ndarray]:
    """Link frames in base_link at all joints 0, composed from the URDF joint origins."""
    steps = {}
    for joint in ET.parse(URDF).getroot().iter("joint"):
        origin = joint.find("origin")
        parent = joint.find("parent")
        child = joint.find("child")
        assert origin is not None and parent is not None and child is not None
        step = np.eye(4)
        step[:3, :3] = _rpy(*map(float, origin.get("rpy", "0 0 0").split()))
        step[:3, 3] = [float(s) for s in origin.get("xyz", "0 0 0").split()]
        steps[child.get("link")] = (parent.get("link"), step)
    frames = {"base_link": np.eye(4)}
    for _ in steps:  # one pass per joint is enough for any order of the joint list
        for child, (parent, step) in steps.items():
            if parent in frames and child not in frames:
                frames[child] = frames[parent] @ step
    assert set(frames) == {"base_link", *steps}, "URDF tree is not connected to base_link"
    return frames


def test_regenerated_meshes_are_byte_identical(tmp_path: Path) -> None:
    _load_script().main(tmp_path, verbose=False)
    for kind in KINDS:
        made = sorted(p.name for p in (tmp_path / kind).iterdir())
        assert made == sorted(f"{link}.stl" for link in LINKS)
        for name in made:
            fresh = (tmp_path / kind / name).read_bytes()
            committed = (MESH_DIR / kind / name).read_bytes()
            assert fresh == committed, f"{kind}/{name} differs: rerun robots/make_kr5_meshes.py"


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("link", LINKS)
def test_mesh_is_closed_solid_matching_published_extents(kind: str, link: str) -> None:
    mesh = _mesh(kind, link)
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.volume > 0
    expected = np.array(PUBLISHED_EXTENTS[link]).T  # (2, 3): min row, max row
    assert np.abs(mesh.bounds - expected).max() <= TOLERANCE, (mesh.bounds, expected)
    assert (MESH_DIR / kind / f"{link}.stl").stat().st_size <= 150_000


@pytest.mark.parametrize("link", LINKS)
def test_collision_mesh_is_coarser_than_visual_and_encloses_it(link: str) -> None:
    visual, collision = _mesh("visual", link), _mesh("collision", link)
    assert len(collision.faces) < len(visual.faces)
    inside = trimesh.proximity.signed_distance(collision, visual.vertices)  # > 0: inside
    assert inside.min() >= -1e-5


def test_urdf_places_tool0_where_published() -> None:
    tool0 = _zero_pose_frames()["tool0"][:3, 3]
    np.testing.assert_allclose(tool0, PUBLISHED_TOOL0_AT_ZERO, atol=1e-6)


@pytest.mark.parametrize("kind", KINDS)
def test_zero_pose_envelope_matches_published(kind: str) -> None:
    frames = _zero_pose_frames()
    points = np.vstack([trimesh.transform_points(_mesh(kind, link).vertices, frames[link])
                        for link in LINKS])
    envelope = np.array([points.min(axis=0), points.max(axis=0)])
    expected = np.array(PUBLISHED_ENVELOPE).T
    assert np.abs(envelope - expected).max() <= TOLERANCE, (envelope, expected)

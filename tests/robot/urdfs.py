"""URDF files the robot tests write for themselves (a 7-axis arm, a packaged KR 5 arc)."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
KR5_DIR = REPO / "robots" / "kr5_arc"

# A 7-axis arm: (name, parent, child, xyz, rpy, axis, lower, upper, velocity)
SEVEN_AXIS = [
    ("j1", "base", "l1", (0, 0, 0.3), (0, 0, 0), (0, 0, 1), -2.9, 2.9, 2.0),
    ("j2", "l1", "l2", (0, 0, 0.2), (0, 0, 0), (0, 1, 0), -2.0, 2.0, 2.0),
    ("j3", "l2", "l3", (0, 0, 0.3), (0, 0, 0), (0, 0, 1), -2.9, 2.9, 2.0),
    ("j4", "l3", "l4", (0, 0, 0.3), (0.3, 0, 0), (0, 1, 0), -2.0, 2.0, 2.5),
    ("j5", "l4", "l5", (0, 0.05, 0.25), (0, 0, 0), (0, 0, 1), -2.9, 2.9, 3.0),
    ("j6", "l5", "l6", (0, 0, 0.2), (0, 0.2, 0), (0, 1, 0), -2.0, 2.0, 3.0),
    ("j7", "l6", "l7", (0, 0, 0.1), (0, 0, 0), (0.6, 0, 0.8), -3.0, 3.0, 4.0),
]
SEVEN_TIP_XYZ = (0.0, 0.0, 0.08)


def write_seven_axis(folder: Path) -> Path:
    """A 7-axis arm with box and cylinder geometry, plus a fixed tool0 at the end."""
    links = ["base"] + [j[2] for j in SEVEN_AXIS] + ["tool0"]
    lines = ['<?xml version="1.0"?>', '<robot name="seven">']
    for name in links:
        if name == "tool0":
            lines.append(f'  <link name="{name}"/>')
            continue
        lines += [
            f'  <link name="{name}">',
            '    <visual><origin xyz="0 0 0.05"/><geometry><box size="0.08 0.08 0.1"/></geometry>'
            "</visual>",
            '    <collision><geometry><cylinder radius="0.05" length="0.1"/></geometry>'
            "</collision>",
            "  </link>",
        ]
    for name, parent, child, xyz, rpy, axis, lo, hi, vel in SEVEN_AXIS:
        lines += [
            f'  <joint name="{name}" type="revolute">',
            f'    <origin xyz="{" ".join(map(str, xyz))}" rpy="{" ".join(map(str, rpy))}"/>',
            f'    <parent link="{parent}"/><child link="{child}"/>',
            f'    <axis xyz="{" ".join(map(str, axis))}"/>',
            f'    <limit lower="{lo}" upper="{hi}" effort="10" velocity="{vel}"/>',
            "  </joint>",
        ]
    lines += [
        '  <joint name="tool" type="fixed">',
        f'    <origin xyz="{" ".join(map(str, SEVEN_TIP_XYZ))}"/>',
        '    <parent link="l7"/><child link="tool0"/>',
        "  </joint>",
        "</robot>",
    ]
    path = folder / "seven.urdf"
    path.write_text("\n".join(lines))
    return path


def seven_axis_fk_oracle(q: np.ndarray) -> np.ndarray:
    """tool0 position of the 7-axis arm, composed with scipy rotations (independent code)."""
    from scipy.spatial.transform import Rotation

    pose = np.eye(4)
    for (_n, _p, _c, xyz, rpy, axis, *_rest), angle in zip(SEVEN_AXIS, q, strict=True):
        origin = np.eye(4)
        origin[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
        origin[:3, 3] = xyz
        motion = np.eye(4)
        ax = np.asarray(axis, float) / np.linalg.norm(axis)
        motion[:3, :3] = Rotation.from_rotvec(ax * angle).as_matrix()
        pose = pose @ origin @ motion
    tip: np.ndarray = pose[:3, :3] @ np.asarray(SEVEN_TIP_XYZ) + pose[:3, 3]
    return tip


def write_packaged_kr5(root: Path, *, mesh_formats: dict[str, str] | None = None) -> Path:
    """The built-in KR 5 arc laid out as a ROS package under ``root/src/kr5_support``.

    Mesh URIs become ``package://kr5_support/meshes/...``; ``mesh_formats`` maps link names to
    a suffix (``.dae``, ``.obj``) to convert that link's visual mesh to. Returns the URDF path.
    """
    import trimesh

    pkg = root / "src" / "kr5_support"
    (pkg / "urdf").mkdir(parents=True)
    shutil.copytree(KR5_DIR / "meshes", pkg / "meshes")
    (pkg / "package.xml").write_text(
        '<?xml version="1.0"?>\n<package format="2"><name>kr5_support</name>'
        "<version>0.0.0</version></package>\n"
    )
    text = (KR5_DIR / "kr5_arc.urdf").read_text()
    for link, suffix in (mesh_formats or {}).items():
        src = pkg / "meshes" / "visual" / f"{link}.stl"
        mesh = trimesh.load(str(src), force="mesh")
        dst = src.with_suffix(suffix)
        mesh.export(str(dst))
        src.unlink()
        text = text.replace(f"meshes/visual/{link}.stl", f"meshes/visual/{link}{suffix}")
    text = re.sub(r'filename="meshes/', 'filename="package://kr5_support/meshes/', text)
    urdf = pkg / "urdf" / "kr5_arc.urdf"
    urdf.write_text(text)
    return urdf

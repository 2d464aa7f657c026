"""Reports of a robot description: for ``hgcli robot show`` and ``hgcli robot fk``."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from hgcli.frames import matrix_to_quat_xyzw
from hgcli.robot.model import RobotModel


def describe(robot: RobotModel) -> dict[str, Any]:
    """Joints, limits, speeds, links and mesh sizes (JSON keys: docs/robots.md)."""
    from hgcli.robot.meshes import link_mesh

    links = []
    for name in robot.link_names:
        entry: dict[str, Any] = {"name": name, "segment": robot.link_segment[name]}
        for kind in ("visual", "collision"):
            geoms = (robot.visuals if kind == "visual" else robot.collisions).get(name, ())
            mesh = link_mesh(robot, name, kind) if geoms else None
            entry[f"{kind}_triangles"] = 0 if mesh is None else len(mesh.faces)
            entry[f"{kind}_files"] = [str(g.path) for g in geoms if g.path is not None]
        links.append(entry)
    return {
        "name": robot.name,
        "urdf": str(robot.urdf_path),
        "base_link": robot.base_link,
        "tip_link": robot.tip_link,
        "dof": robot.dof,
        "cartesian_speed_limit_m_s": robot.cartesian_speed_limit,
        "joints": [
            {
                "name": j.name, "type": j.type, "parent": j.parent, "child": j.child,
                "axis": j.axis, "lower": j.lower, "upper": j.upper,
                "max_velocity": j.max_velocity, "max_acceleration": j.max_acceleration,
                "max_jerk": j.max_jerk,
            }
            for j in robot.joints
        ],
        "links": links,
    }


def forward_kinematics(robot: RobotModel, q: ArrayLike) -> dict[str, Any]:
    """Pose of every link and of the tip at ``q`` (JSON keys: docs/robots.md)."""
    qa = robot.check_joints(q, what="--joints")
    poses = robot.link_poses(qa)

    def pose(m: np.ndarray) -> dict[str, Any]:
        return {"position": m[:3, 3], "orientation_xyzw": matrix_to_quat_xyzw(m[:3, :3]),
                "matrix": m}

    return {
        "robot": robot.name,
        "frame": robot.base_link,
        "joint_names": list(robot.joint_names),
        "joints_rad": qa,
        "within_limits": bool(robot.within_limits(qa)),
        "tip_link": robot.tip_link,
        "tip": pose(poses[robot.tip_link]),
        "links": {name: pose(m) for name, m in poses.items()},
    }


def show_table(info: dict[str, Any]) -> list[Any]:
    """Rich tables for ``robot show``."""
    from rich.table import Table

    jt = Table(title=f"{info['name']}: {info['dof']} joints, {info['base_link']} → "
                     f"{info['tip_link']}")
    for col in ("joint", "type", "lower", "upper", "max speed", "max accel", "max jerk"):
        jt.add_column(col, justify="left" if col in ("joint", "type") else "right")
    for j in info["joints"]:
        rev = j["type"] != "prismatic"
        unit = "°" if rev else " m"
        f = np.degrees if rev else (lambda v: v)
        jt.add_row(j["name"], j["type"],
                   f"{f(j['lower']):.1f}{unit}", f"{f(j['upper']):.1f}{unit}",
                   f"{f(j['max_velocity']):.1f}{unit}/s",
                   f"{f(j['max_acceleration']):.1f}{unit}/s²",
                   f"{f(j['max_jerk']):.0f}{unit}/s³")
    lt = Table(title="links")
    for col in ("link", "segment", "visual triangles", "collision triangles"):
        lt.add_column(col, justify="left" if col == "link" else "right")
    for lk in info["links"]:
        lt.add_row(lk["name"], str(lk["segment"]), str(lk["visual_triangles"]),
                   str(lk["collision_triangles"]))
    return [jt, lt]


def fk_table(info: dict[str, Any]) -> Any:
    from rich.table import Table

    t = Table(title=f"{info['robot']}: link poses in {info['frame']} (m)")
    for col in ("link", "x", "y", "z", "qx", "qy", "qz", "qw"):
        t.add_column(col, justify="left" if col == "link" else "right")
    for name, p in info["links"].items():
        style = "bold" if name == info["tip_link"] else None
        t.add_row(name, *(f"{v:.4f}" for v in p["position"]),
                  *(f"{v:.4f}" for v in p["orientation_xyzw"]), style=style)
    return t

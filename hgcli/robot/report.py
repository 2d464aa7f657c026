"""Reports of a robot description: for ``hgcli robot show`` and ``hgcli robot fk``."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from hgcli.frames import matrix_to_quat_xyzw
from hgcli.robot.model import RobotModel

LIMIT_TOL = 1e-9   # rad (m): the tolerance of RobotModel.within_limits

#: How far a built-in robot's geometry is from the real arm's, measured against
#: ROS-Industrial's kuka_kr5_support CAD (supplied at run time, never shipped) by
#: bench/register_table1.py --real-description (robots/kr5_arc/README.md).
GEOMETRY_NOTES: dict[str, str] = {
    "kr5_arc": "geometry is approximate: hgcli's own meshes sized to the published extents, "
               "not KUKA CAD; their surfaces lie a median 15 mm, p90 57-58 mm and p99 162 mm "
               "from the real arm's CAD at the same joints (collision meshes: 13, 50-51, "
               "125 mm), so a real KR 5 arc does not register with them (2.8-6.7 deg off, "
               "refused). For a real arm use its real description, ROS-Industrial's "
               "kuka_kr5_support: --robot URDF -p DIR",
}


def geometry_note(robot: RobotModel) -> str | None:
    """The note on a built-in robot's approximate geometry, or None for any other URDF."""
    from hgcli.robot.description import robots_dir

    for name, note in GEOMETRY_NOTES.items():
        if robot.urdf_path.resolve() == (robots_dir() / name / f"{name}.urdf").resolve():
            return note
    return None


def describe(robot: RobotModel) -> dict[str, Any]:
    """Joints, limits, speeds, links and mesh sizes (JSON keys: docs/robots.md)."""
    from hgcli.robot.geometry import robot_geometry

    geometry = robot_geometry(robot)
    links = []
    for name in robot.link_names:
        entry: dict[str, Any] = {"name": name, "segment": robot.link_segment[name]}
        for kind in ("visual", "collision"):
            geoms = (robot.visuals if kind == "visual" else robot.collisions).get(name, ())
            mesh = geometry.meshes(kind).get(name) if geoms else None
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
        "geometry_note": geometry_note(robot),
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
        "outside_limits": [{"joint": robot.joint_names[j], "value": qa[j],
                            "lower": robot.lower[j], "upper": robot.upper[j],
                            "prismatic": bool(robot.is_prismatic[j])}
                           for j in np.flatnonzero((qa < robot.lower - LIMIT_TOL)
                                                   | (qa > robot.upper + LIMIT_TOL))],
        "tip_link": robot.tip_link,
        "tip": pose(poses[robot.tip_link]),
        "links": {name: pose(m) for name, m in poses.items()},
    }


def limits_warning(info: dict[str, Any], degrees: bool) -> str | None:
    """One line naming every joint of a ``forward_kinematics`` result outside its limits,
    with its value and limits (degrees for revolute joints with ``degrees``); None when
    all are inside."""
    parts = []
    for o in info["outside_limits"]:
        deg = degrees and not o["prismatic"]
        f, unit = (np.degrees, "°") if deg else ((lambda v: v), " m" if o["prismatic"]
                                                  else " rad")
        parts.append(f"{o['joint']} = {f(o['value']):.4g}{unit} is outside its limits "
                     f"[{f(o['lower']):.4g}, {f(o['upper']):.4g}]{unit}")
    if not parts:
        return None
    return "; ".join(parts) + ": the poses are computed, but the robot cannot reach them"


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
    out: list[Any] = [jt, lt]
    if info.get("geometry_note"):
        from rich.text import Text

        out.append(Text(f"note: {info['geometry_note']}", style="yellow"))
    return out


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

"""The robot hologram for the headset page: a glTF binary made with trimesh at start-up.

The node tree follows the chain, so the page poses the robot by joint values alone: node
``hg_origin_i`` holds joint i's fixed origin (``segment_origins[i]``), its child
``hg_joint_i`` is the joint's motion (the page sets a rotation of ``q[i]`` about the axis,
or a shift along it), and segment i's links hang below as ``hg_link_<name>`` (visual
meshes) and ``hg_zone_<name>`` (the link's zone: the convex hull of its collision mesh,
which the page draws translucent and highlights while engaged). glTF is y-up; the page
puts the tree under a node that maps the robot's base (REP-103, z up) into its
``local-floor`` space, from ``base2xr`` in :func:`robot_info`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hgcli.frames import axes_to_rep103
from hgcli.guidance.zones import ZoneSet
from hgcli.robot.model import F64, RobotModel


def xr2world() -> F64:
    """4×4 map from the page's WebXR space (+y up) to the session's world (REP-103)."""
    out = np.eye(4)
    out[:3, :3] = axes_to_rep103("yup_rh")
    return out


def robot_glb(robot: RobotModel, zones: ZoneSet) -> bytes:
    """The hologram as glTF binary bytes (node names as in the module docstring)."""
    import trimesh

    from hgcli.robot.meshes import link_mesh

    scene = trimesh.Scene()
    scene.graph.update(frame_from="world", frame_to="hg_segment_0", matrix=np.eye(4))
    for i in range(robot.dof):
        parent = "hg_segment_0" if i == 0 else f"hg_joint_{i - 1}"
        scene.graph.update(frame_from=parent, frame_to=f"hg_origin_{i}",
                           matrix=robot.segment_origins[i])
        scene.graph.update(frame_from=f"hg_origin_{i}", frame_to=f"hg_joint_{i}",
                           matrix=np.eye(4))
    segment_node = ["hg_segment_0"] + [f"hg_joint_{i}" for i in range(robot.dof)]
    zone_links = set(zones.link_names)
    for name in robot.link_names:
        parent = segment_node[robot.link_segment[name]]
        visual = link_mesh(robot, name, "visual")
        if visual is not None:
            visual = visual.copy()
            visual.visual = trimesh.visual.ColorVisuals(visual, face_colors=[255, 140, 0, 200])
            scene.add_geometry(visual, node_name=f"hg_link_{name}",
                               geom_name=f"hg_link_{name}", parent_node_name=parent,
                               transform=robot.link_offset[name])
        collision = link_mesh(robot, name, "collision") if name in zone_links else None
        if collision is not None:
            hull = collision.convex_hull
            hull.visual = trimesh.visual.ColorVisuals(hull, face_colors=[80, 160, 255, 60])
            scene.add_geometry(hull, node_name=f"hg_zone_{name}",
                               geom_name=f"hg_zone_{name}", parent_node_name=parent,
                               transform=robot.link_offset[name])
    data: bytes = scene.export(file_type="glb")
    return data


def robot_info(robot: RobotModel, zones: ZoneSet, base2world: F64) -> dict[str, Any]:
    """What the page needs besides the meshes: joint names, axes, types and limits, the
    zones' link names (the engaged-link index refers to them) and the base pose in the
    page's space (``base2xr``, row-major 4×4)."""
    base2xr = np.linalg.inv(xr2world()) @ base2world
    return {
        "robot": robot.name,
        "joints": [{"name": j.name, "type": j.type, "axis": [float(a) for a in j.axis],
                    "lower": j.lower, "upper": j.upper} for j in robot.joints],
        "zones": list(zones.link_names),
        "base2xr": base2xr.reshape(-1).tolist(),
    }

"""The robot description an export carries, and the ROS package that holds its meshes.

rviz and robot_state_publisher resolve mesh files through resource_retriever, which reads
``package://`` (and ``file://``) URIs only: a relative path in ``/robot_description``
loads nothing. So each mesh that is not already in a ROS package is copied into a small
package written beside the bag, and the description points into it. The package sits in an
install-prefix layout that both ROS versions find::

    EXPORTS/share/PKG/package.xml, urdf/ROBOT.urdf, meshes/..., rviz/hgcli.rviz
    EXPORTS/share/ament_index/resource_index/packages/PKG

ROS 1 finds it with ``ROS_PACKAGE_PATH=EXPORTS`` (rospack crawls down to the package.xml),
ROS 2 with ``AMENT_PREFIX_PATH=EXPORTS``. Meshes already given as ``package://`` stay as
they are (their package is the user's). Joints are renamed to the driver's names, so the
description, ``/joint_states`` and the commands agree.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from hgcli.atomic import atomic_dir, write_bytes
from hgcli.errors import ExportError
from hgcli.robot.model import RobotModel

SHARE = "share"
AMENT_MARKER = Path("share", "ament_index", "resource_index", "packages")


@dataclass(frozen=True)
class Description:
    """The exported URDF text, and the mesh files it needs: package-relative path ->
    source file."""

    package: str
    urdf: str
    meshes: Mapping[str, Path]


def _mesh_sources(robot: RobotModel) -> dict[str, Path]:
    """URDF mesh filename -> resolved file, for every visual and collision mesh."""
    out: dict[str, Path] = {}
    for geoms in (*robot.visuals.values(), *robot.collisions.values()):
        for g in geoms:
            if g.kind == "mesh" and g.uri is not None and g.path is not None:
                out[g.uri] = Path(g.path)
    return out


def _package_relative(uri: str, path: Path, taken: set[str]) -> str:
    """Where a mesh goes in the package: ``meshes/`` + its relative URDF path when it has
    one, else its file name (numbered on a clash)."""
    rel = uri[len("file://"):] if uri.startswith("file://") else uri
    parts = [p for p in Path(rel).parts if p not in ("", ".", "..", "/")]
    if Path(rel).is_absolute() or not parts:
        parts = [path.name]
    if parts[0] != "meshes":
        parts = ["meshes", *parts]
    candidate = "/".join(parts)
    stem, n = candidate, 1
    while candidate in taken:
        n += 1
        candidate = re.sub(r"(\.[^./]+)?$", rf"_{n}\1", stem, count=1)
    return candidate


def build_description(robot: RobotModel, joint_names: Mapping[str, str],
                      package: str) -> Description:
    """The robot's URDF with driver joint names and ``package://`` mesh URIs.

    ``joint_names`` maps URDF joint names to the driver's (joints not in it keep theirs).
    """
    try:
        root = ET.parse(robot.urdf_path).getroot()
    except (OSError, ET.ParseError) as err:
        raise ExportError(f"{robot.urdf_path}: cannot read the URDF ({err})") from None
    sources = _mesh_sources(robot)
    meshes: dict[str, Path] = {}
    by_uri: dict[str, str] = {}
    for mesh in root.iter("mesh"):
        uri = mesh.get("filename", "")
        if uri.startswith("package://"):
            continue
        if uri not in by_uri:
            if uri not in sources:
                raise ExportError(f"{robot.urdf_path}: mesh {uri!r} was not loaded with the "
                                  "robot, so it cannot be exported")
            rel = _package_relative(uri, sources[uri], set(meshes))
            meshes[rel] = sources[uri]
            by_uri[uri] = rel
        mesh.set("filename", f"package://{package}/{by_uri[uri]}")
    renames = {k: v for k, v in joint_names.items() if k != v}
    if renames:
        for joint in root.iter("joint"):
            # <joint name=...> at the robot level, <transmission><joint name=...>, <mimic>
            name = joint.get("name")
            if name in renames:
                joint.set("name", renames[name])
        for mimic in root.iter("mimic"):
            name = mimic.get("joint")
            if name in renames:
                mimic.set("joint", renames[name])
    ET.indent(root, space="  ")
    text = '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
    return Description(package, text, meshes)


def _package_xml(package: str, robot_name: str) -> str:
    return f"""<?xml version="1.0"?>
<package format="2">
  <name>{package}</name>
  <version>0.0.0</version>
  <description>Meshes and URDF of {robot_name}, written by hgcli export.</description>
  <maintainer email="nobody@example.com">hgcli</maintainer>
  <license>same as the robot description it was made from</license>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
"""


_RVIZ = """Panels:
  - Class: rviz/Displays
    Name: Displays
Visualization Manager:
  Class: ""
  Displays:
    - Class: rviz/Grid
      Enabled: true
      Name: Grid
      Plane Cell Count: 12
      Value: true
    - Alpha: 1
      Class: rviz/RobotModel
      Collision Enabled: false
      Enabled: true
      Name: RobotModel
      Robot Description: robot_description
      TF Prefix: ""
      Update Interval: 0
      Value: true
      Visual Enabled: true
    - Class: rviz/PointCloud2
      Enabled: true
      Name: spatial mesh
      Size (m): 0.01
      Style: Points
      Topic: /spatial_mesh/points
      Value: true
    - Class: rviz/MarkerArray
      Enabled: true
      Marker Topic: /hands/markers
      Name: hands
      Value: true
  Enabled: true
  Global Options:
    Background Color: 255; 255; 255
    Default Light: true
    Fixed Frame: world
    Frame Rate: 10
  Name: root
  Tools: []
  Value: true
  Views:
    Current:
      Class: rviz/Orbit
      Distance: 3.6
      Focal Point:
        X: {x:.3f}
        Y: {y:.3f}
        Z: {z:.3f}
      Name: Current View
      Near Clip Distance: 0.01
      Pitch: 0.45
      Target Frame: <Fixed Frame>
      Yaw: 0.9
    Saved: ~
Window Geometry:
  Height: 600
  Hide Left Dock: false
  Hide Right Dock: true
  Width: 800
  X: 0
  Y: 0
"""


def rviz_config(focus: tuple[float, float, float]) -> str:
    """A ROS 1 rviz configuration: the robot (from the ``robot_description`` parameter),
    the scan and the hands, in ``world``, looking at ``focus`` (m, in ``world``)."""
    return _RVIZ.replace("{x:.3f}", f"{focus[0]:.3f}").replace(
        "{y:.3f}", f"{focus[1]:.3f}").replace("{z:.3f}", f"{focus[2]:.3f}")


def package_dir(exports: Path, package: str) -> Path:
    return exports / SHARE / package


def write_description_package(exports: Path, desc: Description, robot_name: str,
                              focus: tuple[float, float, float] = (0.0, 0.0, 0.5)) -> Path:
    """Write the package (package.xml, the URDF, the meshes, an rviz configuration looking
    at ``focus``) and the ament marker under ``exports``. The package folder is built aside
    and put in place in one step (an old one stays whole until then), so two exports side
    by side may both write it. Returns the package folder."""
    folder = package_dir(exports, desc.package)
    files: dict[str, bytes] = {
        "package.xml": _package_xml(desc.package, robot_name).encode(),
        f"urdf/{robot_name}.urdf": desc.urdf.encode(),
        "rviz/hgcli.rviz": rviz_config(focus).encode()}
    for rel, src in desc.meshes.items():
        try:
            files[rel] = src.read_bytes()
        except OSError as err:
            raise ExportError(f"mesh {src}: cannot read it ({err.strerror})") from None
    with atomic_dir(folder, overwrite=True) as tmp:
        for rel, data in files.items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_bytes(data)
    write_bytes(exports / AMENT_MARKER / desc.package, b"")
    return folder

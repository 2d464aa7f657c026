"""The simulated robot cell: the robot at its pose, the room around it, and what the model lacks.

Every object is a solid with a signed distance (negative inside, metres): the floor, walls,
a table and clutter boxes are analytic boxes; extras on the robot that its model lacks (a
welding torch on the flange, a cable bundle along the arm) are chains of capsules; the
robot is its visual link meshes, posed by forward kinematics. ``scan.py`` re-meshes the
union of these solids the way a headset's spatial mapping would.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64
from hgcli.frames import transform_points, xyz_yaw_to_transform
from hgcli.robot.meshes import posed_meshes
from hgcli.robot.model import RobotModel
from hgcli.sim.config import SimulateConfig

if TYPE_CHECKING:
    import trimesh


#: Labels of what a spatial-mesh triangle came from (``SimScan.face_labels``).
LABELS: tuple[str, ...] = ("floor", "wall", "table", "clutter", "robot", "robot_extra", "outlier")
FLOOR, WALL, TABLE, CLUTTER, ROBOT, ROBOT_EXTRA, OUTLIER = range(len(LABELS))
#: Links darker than this (mean of the visual RGB) count as dark surfaces for hand tracking.
DARK_LUMINANCE = 0.25


@dataclass(frozen=True)
class Box:
    """A solid box: ``box2world`` (4, 4) at its centre, ``half`` (3,) half extents in m."""

    box2world: F64
    half: F64
    label: int

    def sdf(self, p: F64) -> F64:
        """Signed distance (N,) of world points (N, 3)."""
        local = (p - self.box2world[:3, 3]) @ self.box2world[:3, :3]
        q = np.abs(local, out=local)
        q -= self.half
        inside = np.minimum(np.maximum(np.maximum(q[:, 0], q[:, 1]), q[:, 2]), 0.0)
        np.maximum(q, 0.0, out=q)
        q *= q
        out: F64 = np.sqrt(q[:, 0] + q[:, 1] + q[:, 2])
        out += inside
        return out

    def mesh(self) -> trimesh.Trimesh:
        import trimesh

        return trimesh.creation.box(extents=2.0 * self.half, transform=self.box2world)


@dataclass(frozen=True)
class Capsules:
    """A chain of capsules through ``points`` (K, 3) in world, radius ``radius`` m."""

    points: F64
    radius: float
    label: int

    def sdf(self, p: F64) -> F64:
        best = np.full(len(p), np.inf)
        for a, b in zip(self.points[:-1], self.points[1:], strict=True):
            ab = b - a
            t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
            d = np.linalg.norm(p - (a + t[:, None] * ab), axis=1) - self.radius
            best = np.minimum(best, d)
        return best

    def mesh(self) -> trimesh.Trimesh:
        import trimesh

        parts = []
        for a, b in zip(self.points[:-1], self.points[1:], strict=True):
            length = float(np.linalg.norm(b - a))
            if length < 1e-9:
                continue
            cap = trimesh.creation.capsule(height=length, radius=self.radius, count=(12, 12))
            z = (b - a) / length
            x = np.cross(z, [0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.cross(z, [1.0, 0, 0])
            x /= np.linalg.norm(x)
            m = np.eye(4)
            m[:3, :3] = np.column_stack([x, np.cross(z, x), z])
            m[:3, 3] = a
            cap.apply_transform(m)
            parts.append(cap)
        return trimesh.util.concatenate(parts)


Solid = Box | Capsules


@dataclass
class Cell:
    """A robot cell at one joint state.

    ``robot_base2world`` (4, 4) is the true base pose, ``joints`` (n,) the joint values the
    robot holds while the cell is scanned, ``solids`` the environment and the extras.
    """

    robot: RobotModel
    robot_base2world: F64
    joints: F64
    solids: list[Solid]
    dark_links: tuple[str, ...]
    info: dict[str, Any] = field(default_factory=dict)

    @cached_property
    def robot_meshes(self) -> dict[str, trimesh.Trimesh]:
        """Visual link meshes posed in world at ``joints``."""
        return posed_meshes(self.robot, self.joints, self.robot_base2world, kind="visual")

    @cached_property
    def robot_bounds(self) -> F64:
        """(2, 3) world bounds of the robot and its extras."""
        pts = [np.asarray(m.vertices) for m in self.robot_meshes.values()]
        for s in self.solids:
            if s.label == ROBOT_EXTRA:
                pts.append(np.asarray(s.mesh().vertices))
        allp = np.concatenate(pts)
        out: F64 = np.stack([allp.min(axis=0), allp.max(axis=0)])
        return out

    def analytic_sdf(self, p: F64) -> tuple[F64, NDArray[np.int8]]:
        """Union signed distance (N,) of the analytic solids and the label of the nearest."""
        best = np.full(len(p), np.inf)
        label = np.full(len(p), -1, np.int8)
        for s in self.solids:
            d = s.sdf(p)
            closer = d < best
            best = np.where(closer, d, best)
            label[closer] = s.label
        return best, label

    def environment_meshes(self) -> list[tuple[int, trimesh.Trimesh]]:
        """Meshes of the analytic solids with their labels (for pictures and tests)."""
        return [(s.label, s.mesh()) for s in self.solids]


def _urdf_colours(robot: RobotModel) -> dict[str, list[tuple[float, ...]]]:
    """Visual colours per link read from the URDF itself, resolving named materials that
    are defined once at the top level (the loaded model leaves those without a colour)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(robot.urdf_path).getroot()
    except (OSError, ET.ParseError):
        return {}
    named: dict[str, tuple[float, ...]] = {}
    for mat in root.findall("material"):
        colour = mat.find("color")
        if colour is not None and mat.get("name"):
            named[str(mat.get("name"))] = tuple(float(v) for v in colour.get("rgba", "").split())
    out: dict[str, list[tuple[float, ...]]] = {}
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            ref = visual.find("material")
            if ref is None:
                continue
            inline = ref.find("color")
            rgba = (tuple(float(v) for v in inline.get("rgba", "").split())
                    if inline is not None else named.get(str(ref.get("name")), ()))
            if len(rgba) >= 3:
                out.setdefault(str(link.get("name")), []).append(rgba)
    return out


def _dark_links(robot: RobotModel) -> tuple[str, ...]:
    """Links whose visual colour is dark: hand tracking loses hands near them more often."""
    colours: dict[str, list[tuple[float, ...]]] = {
        name: [tuple(g.rgba) for g in geoms if g.rgba is not None]
        for name, geoms in robot.visuals.items()}
    if not any(colours.values()):
        colours = _urdf_colours(robot)
    return tuple(sorted(name for name, cs in colours.items()
                        if cs and float(np.mean([c[:3] for c in cs])) < DARK_LUMINANCE))


def base_pose(cfg: SimulateConfig) -> F64:
    """The true robot_base2world from ``cfg.base_pose`` (x, y, z m, yaw deg)."""
    x, y, z, yaw = cfg.base_pose
    return xyz_yaw_to_transform(x, y, z, float(np.radians(yaw)))


def _tool(robot: RobotModel, q: F64, b2w: F64) -> Capsules:
    """A welding torch: a 12 cm body along the tool axis, then a neck bent by 45°."""
    tip = "tool0" if "tool0" in robot.link_segment else robot.tip_link
    t2w = b2w @ robot.link_pose(q, tip)
    local = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.12], [0.0, 0.07, 0.19]])
    return Capsules(transform_points(t2w, local), 0.022, ROBOT_EXTRA)


def _cables(robot: RobotModel, q: F64, b2w: F64) -> Capsules | None:
    """A cable bundle a few cm above the arm, from the shoulder past the elbow.

    Control points sit 12 cm off the joint-origin line, on the side nearest world up, so
    the bundle clears links about as thick as a KR 5's upper arm by 2 to 4 cm.
    """
    origins, _ = robot.joint_axes_world(q)
    world = transform_points(b2w, origins)
    if robot.dof < 4:
        return None
    pts = [world[1], world[2], world[3] + 0.5 * (world[min(4, robot.dof - 1)] - world[3])]
    if np.linalg.norm(pts[2] - pts[1]) < 0.05:
        pts = pts[:2]
    up = np.array([0.0, 0.0, 1.0])
    out = []
    for i, p in enumerate(pts):
        seg = pts[min(i + 1, len(pts) - 1)] - pts[max(i - 1, 0)]
        s = seg / max(float(np.linalg.norm(seg)), 1e-9)
        off = up - (up @ s) * s
        if np.linalg.norm(off) < 1e-6:
            off = np.array([1.0, 0.0, 0.0]) - s[0] * s
        out.append(p + 0.12 * off / np.linalg.norm(off))
    return Capsules(np.array(out), 0.02, ROBOT_EXTRA)


def _robot_extent_near(robot_pts_base: F64, x_range: tuple[float, float], height: float) -> float:
    """Largest base-frame y of the robot within an x range at the table top's height
    (10 cm below to 5 cm above it), else anywhere below the top: the table's gap is
    measured where the top comes closest to the robot."""
    in_x = (robot_pts_base[:, 0] >= x_range[0]) & (robot_pts_base[:, 0] <= x_range[1])
    z = robot_pts_base[:, 2]
    for sel in (in_x & (z >= height - 0.1) & (z <= height + 0.05), in_x & (z <= height + 0.05),
                np.ones(len(z), bool)):
        if np.any(sel):
            return float(robot_pts_base[sel, 1].max())
    return 0.0


def build_cell(cfg: SimulateConfig, robot: RobotModel, joints: F64,
               rng: np.random.Generator) -> Cell:
    """The cell of ``cfg`` with the robot at ``joints`` (n,)."""
    b2w = base_pose(cfg)
    q = robot.check_joints(joints, what="joints at seed")
    solids: list[Solid] = []
    extras: list[Solid] = []
    if cfg.tool:
        extras.append(_tool(robot, q, b2w))
    if cfg.cables:
        cab = _cables(robot, q, b2w)
        if cab is not None:
            extras.append(cab)
    meshes = posed_meshes(robot, q, None, kind="visual")
    robot_pts = np.concatenate([np.asarray(m.vertices) for m in meshes.values()] + [
        transform_points(np.linalg.inv(b2w), e.mesh().vertices) for e in extras])
    lo, hi = robot_pts.min(axis=0), robot_pts.max(axis=0)
    reach = float(np.linalg.norm(robot.fk(np.zeros(robot.dof))[:3, 3]))
    span = max(reach, float(np.abs(np.concatenate([lo, hi])[[0, 1, 3, 4]]).max())) \
        + cfg.region_margin_m
    floor_half = span + 0.3
    base_xy = b2w[:3, 3]
    floor = np.eye(4)
    floor[:2, 3] = base_xy[:2]
    floor[2, 3] = -0.05
    solids.append(Box(floor, np.array([floor_half, floor_half, 0.05]), FLOOR))
    if b2w[2, 3] > 0.005:
        ped = b2w.copy()
        ped[2, 3] = b2w[2, 3] / 2.0
        solids.append(Box(ped, np.array([0.3, 0.25, b2w[2, 3] / 2.0]), TABLE))
    info: dict[str, Any] = {"reach_m": reach}
    if cfg.walls:
        height = cfg.head_height_m + 0.8
        for axis in (0, 1):
            local = np.eye(4)
            local[axis, 3] = -cfg.wall_distance_m - 0.05
            local[2, 3] = height / 2.0
            half = np.array([floor_half + 0.1, floor_half + 0.1, height / 2.0])
            half[axis] = 0.05
            solids.append(Box(b2w @ local, half, WALL))
    if cfg.table:
        length, depth, height = cfg.table_size
        x_range = (-0.35, -0.35 + length)
        y_edge = _robot_extent_near(robot_pts, x_range, height) + cfg.table_distance_m
        top = np.eye(4)
        top[:3, 3] = [0.5 * (x_range[0] + x_range[1]), y_edge + depth / 2.0, height - 0.02]
        solids.append(Box(b2w @ top, np.array([length / 2, depth / 2, 0.02]), TABLE))
        for sx in (-1, 1):
            for sy in (-1, 1):
                leg = np.eye(4)
                leg[:3, 3] = [top[0, 3] + sx * (length / 2 - 0.06),
                              top[1, 3] + sy * (depth / 2 - 0.06), (height - 0.04) / 2]
                solids.append(Box(b2w @ leg, np.array([0.025, 0.025, (height - 0.04) / 2]),
                                  TABLE))
        info["table_near_edge_y_base_m"] = y_edge
        info["table_top2world"] = b2w @ top
    placed: list[tuple[float, float, float]] = []  # (x, y, radius) in the base frame
    if cfg.table:
        length, depth, _ = cfg.table_size
        y0 = info["table_near_edge_y_base_m"]
    for i in range(cfg.clutter):
        half = rng.uniform(0.05, 0.2, 3)
        if cfg.table and i == 0:
            half = np.minimum(half, [0.12, 0.1, 0.1])
            x, y = -0.35 + rng.uniform(0.5, length - 0.2), y0 + depth * rng.uniform(0.45, 0.7)
            local = xyz_yaw_to_transform(x, y, cfg.table_size[2] + half[2],
                                         rng.uniform(-np.pi, np.pi))
            solids.append(Box(b2w @ local, half, CLUTTER))
            continue
        # On the floor: beyond the robot's reach, inside the walls, clear of the table and
        # of the other boxes (a few tries; a box that finds no place is left out).
        for _ in range(30):
            ang = rng.uniform(-np.pi, np.pi)
            dist = rng.uniform(reach * 0.8, span)
            x, y = dist * np.cos(ang), dist * np.sin(ang)
            r = float(np.linalg.norm(half[:2]))
            inside_walls = not cfg.walls or (x - r > -cfg.wall_distance_m + 0.05
                                             and y - r > -cfg.wall_distance_m + 0.05)
            in_region = abs(x) + r < span and abs(y) + r < span
            clear_table = not cfg.table or not (-0.35 - r < x < -0.35 + length + r
                                                and y0 - r < y < y0 + depth + r)
            clear_boxes = all(np.hypot(x - px, y - py) > r + pr + 0.1 for px, py, pr in placed)
            yaw = rng.uniform(-np.pi, np.pi)
            if inside_walls and in_region and clear_table and clear_boxes:
                placed.append((x, y, r))
                local = xyz_yaw_to_transform(x, y, half[2], yaw)
                solids.append(Box(b2w @ local, half, CLUTTER))
                break
    return Cell(robot, b2w, q, solids + extras, _dark_links(robot), info)

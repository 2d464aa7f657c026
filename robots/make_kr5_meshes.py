"""Write the KUKA KR 5 arc link meshes (binary STL) from a few primitives per link.

Every link is a union of convex primitives (axis hubs as cylinders, housings as rounded
and tapered boxes, motor caps as frusta), each built in the link's OWN frame: the frame
after its joint's origin and rotation in ``kr5_arc/kr5_arc.urdf``. Sizes follow the
published per-link extents of the real arm (docs: ``kr5_arc/README.md``).

Visual meshes use fine circles (48 segments); collision meshes are the same primitives
with coarse circles (16 segments), so they are smaller and still watertight. Output is
deterministic: the same bytes on every run.

Run from the repository root::

    .venv/bin/python robots/make_kr5_meshes.py [OUTPUT_DIR]

(OUTPUT_DIR defaults to ``robots/kr5_arc/meshes``; files go to ``visual/`` and
``collision/`` below it.) The script prints each mesh's bounds against the published
extents and the whole robot's envelope at the zero pose.
"""

from __future__ import annotations

import argparse
import math
import struct
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import trimesh
from numpy.typing import NDArray

F64 = NDArray[np.float64]

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "kr5_arc" / "meshes"
URDF = HERE / "kr5_arc" / "kr5_arc.urdf"
LINKS = ("base_link", "link_1", "link_2", "link_3", "link_4", "link_5", "link_6")

# Published per-link extents of the real collision geometry, link frame, metres:
# ((x min, x max), (y min, y max), (z min, z max)). Source: /work/shared/reference/kr5_arc.md.
REFERENCE_EXTENTS: dict[str, tuple[tuple[float, float], ...]] = {
    "base_link": ((-0.367, 0.165), (-0.211, 0.165), (0.0, 0.225)),
    "link_1": ((-0.196, 0.287), (-0.199, 0.267), (-0.108, 0.225)),
    "link_2": ((-0.083, 0.668), (-0.124, 0.084), (-0.310, 0.162)),
    "link_3": ((-0.276, 0.351), (-0.191, 0.088), (-0.303, 0.138)),
    "link_4": ((-0.079, 0.076), (-0.066, 0.066), (-0.664, -0.351)),
    "link_5": ((-0.049, 0.109), (-0.049, 0.049), (-0.043, 0.058)),
    "link_6": ((-0.025, 0.025), (-0.025, 0.025), (-0.115, -0.109)),
}
REFERENCE_ENVELOPE = ((-0.367, 1.515), (-0.310, 0.199), (0.0, 0.591))

AXES = {"x": 0, "y": 1, "z": 2}
# The two coordinates across each axis, in the order (u, v) used by the profiles below.
ACROSS = {0: (1, 2), 1: (2, 0), 2: (0, 1)}


class Detail(NamedTuple):
    """How curved edges are cut into flat facets.

    ``circle`` is the number of segments per full circle, a multiple of 4 so that every
    circle reaches its radius exactly on both cross axes. ``outside`` False puts the
    polygon's corners on the circle (inscribed, for the visual meshes); True puts its
    flat sides on the circle (circumscribed), so the polygon contains the round shape:
    the collision meshes then enclose the visual ones.
    """

    circle: int
    outside: bool

    @property
    def quarter(self) -> int:
        return self.circle // 4


VISUAL = Detail(circle=48, outside=False)
COLLISION = Detail(circle=16, outside=True)


# --- primitives ---------------------------------------------------------------------------


def _place(axis: str, along: float, u: F64, v: F64) -> F64:
    """Points with coordinate ``along`` on ``axis`` and (u, v) on the two cross axes."""
    a = AXES[axis]
    iu, iv = ACROSS[a]
    pts = np.zeros((len(u), 3))
    pts[:, a] = along
    pts[:, iu] = u
    pts[:, iv] = v
    return pts


def _hull(points: Sequence[F64]) -> trimesh.Trimesh:
    """The convex hull of the points, as a closed solid."""
    hull = trimesh.convex.convex_hull(np.vstack(points))
    if not (hull.is_watertight and hull.volume > 0):
        raise ValueError("primitive is flat: its points span no volume")
    return hull


def revolve(axis: str, centre: tuple[float, float], rings: Sequence[tuple[float, float]],
            detail: Detail) -> trimesh.Trimesh:
    """A solid of revolution about ``axis`` through ``centre`` (its two cross coordinates):
    the convex hull of circles ``(position along the axis, radius)``."""
    step = 2.0 * np.pi / detail.circle
    if detail.outside:
        angles = step * (np.arange(detail.circle) + 0.5)
        scale = 1.0 / math.cos(step / 2)
    else:
        angles = step * np.arange(detail.circle)
        scale = 1.0
    # Exact values at the quarter points, so extents come out exactly at the radius.
    cos = np.round(np.cos(angles), 15) * scale
    sin = np.round(np.sin(angles), 15) * scale
    points = [_place(axis, along, centre[0] + r * cos, centre[1] + r * sin)
              for along, r in rings]
    return _hull(points)


def cylinder(axis: str, centre: tuple[float, float], radius: float, span: tuple[float, float],
             detail: Detail) -> trimesh.Trimesh:
    """A cylinder about ``axis`` covering ``span`` (min, max) along it."""
    return revolve(axis, centre, [(span[0], radius), (span[1], radius)], detail)


def _rounded_rect(u: tuple[float, float], v: tuple[float, float], radius: float,
                  detail: Detail) -> tuple[F64, F64]:
    """Outline of a rectangle u × v with corners rounded by ``radius``."""
    r = min(radius, (u[1] - u[0]) / 2, (v[1] - v[0]) / 2)
    step = (np.pi / 2) / detail.quarter
    if detail.outside:  # arc ends on the flat sides, facets tangent to the arc between
        steps = np.concatenate([[0.0], step * (np.arange(detail.quarter) + 0.5), [np.pi / 2]])
        radii = np.full(len(steps), r / math.cos(step / 2))
        radii[[0, -1]] = r
    else:
        steps = step * np.arange(detail.quarter + 1)
        radii = np.full(len(steps), r)
    us: list[F64] = []
    vs: list[F64] = []
    corners = ((u[1] - r, v[1] - r, 0.0), (u[0] + r, v[1] - r, 0.5 * np.pi),
               (u[0] + r, v[0] + r, np.pi), (u[1] - r, v[0] + r, 1.5 * np.pi))
    for cu, cv, start in corners:
        us.append(cu + radii * np.round(np.cos(start + steps), 15))
        vs.append(cv + radii * np.round(np.sin(start + steps), 15))
    return np.concatenate(us), np.concatenate(vs)


def slab(axis: str, stations: Sequence[tuple[float, tuple[float, float], tuple[float, float],
                                            float]],
         detail: Detail) -> trimesh.Trimesh:
    """A rounded, possibly tapered box along ``axis``: the convex hull of rounded rectangles
    ``(position, (u min, u max), (v min, v max), corner radius)`` across the axis."""
    return _hull([outline(axis, station, detail) for station in stations])


def outline(axis: str, station: tuple[float, tuple[float, float], tuple[float, float], float],
            detail: Detail) -> F64:
    """Points of one rounded rectangle ``(position, u span, v span, corner radius)``."""
    along, u, v, radius = station
    us, vs = _rounded_rect(u, v, radius, detail)
    return _place(axis, along, us, vs)


def box(axis: str, span: tuple[float, float], u: tuple[float, float], v: tuple[float, float],
        detail: Detail, *, radius: float, chamfer: float) -> trimesh.Trimesh:
    """A box along ``axis`` over ``span`` with long edges rounded by ``radius`` and both
    ends chamfered by ``chamfer``."""
    lo, hi = span
    inner_u = (u[0] + chamfer, u[1] - chamfer)
    inner_v = (v[0] + chamfer, v[1] - chamfer)
    inner_r = max(radius - chamfer, 0.0)
    return slab(axis, [(lo, inner_u, inner_v, inner_r), (lo + chamfer, u, v, radius),
                       (hi - chamfer, u, v, radius), (hi, inner_u, inner_v, inner_r)], detail)


# --- the links (each in its own URDF frame) -----------------------------------------------
# Frames at the zero pose, in base_link terms (x forward, z up):
#   base_link: x fwd, y left, z up.
#   link_1 (roll π): x fwd, y right, z DOWN; origin on the A1 axis at height 0.4.
#   link_2, link_3, link_5: x fwd, y DOWN, z LEFT (the A2/A3/A5 axes).
#   link_4, link_6: x LEFT, y DOWN, z BACKWARD (the A4/A6 axes point back along the arm).


def base_link(d: Detail) -> list[trimesh.Trimesh]:
    return [
        # Foot plate, 0.532 × 0.376 m, 30 mm thick, top edge chamfered.
        slab("z", [(0.0, (-0.367, 0.165), (-0.211, 0.165), 0.040),
                   (0.022, (-0.367, 0.165), (-0.211, 0.165), 0.040),
                   (0.030, (-0.359, 0.157), (-0.203, 0.157), 0.032)], d),
        # Round pedestal under the A1 bearing: flared foot, then a 0.29 m cylinder.
        revolve("z", (0.0, 0.0), [(0.030, 0.160), (0.090, 0.145), (0.225, 0.145)], d),
        # Rear housing (A1 cable connectors / junction box).
        box("z", (0.030, 0.140), (-0.345, -0.110), (-0.170, 0.120), d, radius=0.030, chamfer=0.010),
    ]


def link_1(d: Detail) -> list[trimesh.Trimesh]:
    # z points down: the turntable sits at z 0.225 (0.175 above the floor) and the
    # shoulder hub's top at z −0.108 (0.508 above the floor).
    return [
        # Turntable on the A1 bearing.
        revolve("z", (0.0, 0.0), [(0.225, 0.150), (0.205, 0.165), (0.120, 0.165)], d),
        # Column rising from the turntable to the shoulder, tapering forward.
        slab("z", [(0.150, (-0.165, 0.150), (-0.165, 0.165), 0.050),
                   (-0.020, (-0.090, 0.220), (-0.150, 0.150), 0.050)], d),
        # Shoulder hub around the A2 axis (x 0.18, along y), across the whole column.
        cylinder("y", (0.0, 0.180), 0.1075, (-0.199, 0.210), d),
        # A2 gearbox flange on the motor side (+y here, the robot's right).
        revolve("y", (0.0, 0.180), [(0.210, 0.095), (0.267, 0.075)], d),
        # A1 motor standing behind the column, its cap chamfered.
        revolve("z", (-0.120, 0.0), [(0.150, 0.076), (-0.010, 0.076), (-0.030, 0.060)], d),
    ]


def link_2(d: Detail) -> list[trimesh.Trimesh]:
    # x along the upper arm to A3 at (0.6, 0, 0); y down; z = A2 axis (robot's left).
    return [
        # A2 hub.
        cylinder("z", (0.0, 0.0), 0.0835, (-0.210, 0.162), d),
        # A2 motor on the robot's right, with a chamfered cap.
        revolve("z", (0.0, 0.0), [(-0.210, 0.075), (-0.290, 0.075), (-0.310, 0.060)], d),
        # Arm beam, tapering from 0.16 × 0.14 m at A2 to 0.12 × 0.11 m at A3.
        slab("x", [(0.0, (-0.080, 0.080), (-0.070, 0.070), 0.030),
                   (0.600, (-0.060, 0.060), (-0.055, 0.055), 0.025)], d),
        # A3 hub.
        cylinder("z", (0.600, 0.0), 0.068, (-0.090, 0.090), d),
        # A3 drive housing on top of the arm, next to the shoulder.
        cylinder("z", (0.100, -0.060), 0.064, (-0.100, 0.100), d),
    ]


def link_3(d: Detail) -> list[trimesh.Trimesh]:
    # Same axes as link_2; origin on A3; the A4 axis runs along x at y −0.12 (up).
    return [
        # A3 hub.
        cylinder("z", (0.0, 0.0), 0.088, (-0.200, 0.138), d),
        # A3 gear cover on the robot's right, stepped down.
        revolve("z", (0.0, 0.0), [(-0.200, 0.080), (-0.280, 0.070), (-0.303, 0.055)], d),
        # Forearm housing around the A4 axis, from the motor pack to the link_4 joint.
        revolve("x", (-0.120, 0.0), [(-0.230, 0.071), (0.300, 0.071), (0.351, 0.066)], d),
        # Web joining the A3 hub and the forearm housing.
        slab("z", [(-0.085, (-0.120, 0.120), (-0.170, 0.0), 0.030),
                   (0.085, (-0.120, 0.120), (-0.170, 0.0), 0.030)], d),
        # Wrist motor pack (A4..A6 motors) behind A3, end chamfered.
        slab("x", [(-0.276, (-0.175, -0.065), (-0.080, 0.080), 0.025),
                   (-0.255, (-0.185, -0.055), (-0.090, 0.090), 0.035),
                   (-0.100, (-0.185, -0.055), (-0.090, 0.090), 0.035)], d),
    ]


def link_4(d: Detail) -> list[trimesh.Trimesh]:
    # z points back along the arm: the tube runs from z −0.351 to the A5 fork at −0.62;
    # the A5 axis is parallel to x (the robot's left).
    def fork_arm(x0: float, x1: float) -> trimesh.Trimesh:
        disc = revolve("x", (0.0, -0.620), [(x0, 0.044), (x1, 0.044)], d)
        root = outline("z", (-0.560, (x0, x1), (-0.050, 0.050), 0.010), d)
        return _hull([disc.vertices, root])

    return [
        # Forearm tube, slightly tapered.
        revolve("z", (0.0, 0.0), [(-0.351, 0.066), (-0.500, 0.060), (-0.560, 0.055)], d),
        # Bridge across the fork root.
        slab("z", [(-0.545, (-0.079, 0.076), (-0.050, 0.050), 0.015),
                   (-0.575, (-0.079, 0.076), (-0.050, 0.050), 0.015)], d),
        # Fork arms holding the A5 bearings: a thin left one, a thicker right one.
        fork_arm(0.060, 0.076),
        fork_arm(-0.079, -0.046),
    ]


def link_5(d: Detail) -> list[trimesh.Trimesh]:
    # Same axes as link_2: z is the A5 axis, x points forward along A6.
    return [
        # A5 hub.
        cylinder("z", (0.0, 0.0), 0.049, (-0.043, 0.058), d),
        # Nose around the A6 axis up to the flange bearing, chamfered at the tip.
        revolve("x", (0.0, 0.0), [(0.0, 0.042), (0.080, 0.042), (0.109, 0.034)], d),
    ]


def link_6(d: Detail) -> list[trimesh.Trimesh]:
    # The tool flange: a 50 mm disc, 6 mm thick, ending at the flange frame (z −0.115).
    return [cylinder("z", (0.0, 0.0), 0.025, (-0.115, -0.109), d)]


BUILDERS: dict[str, Callable[[Detail], list[trimesh.Trimesh]]] = {
    "base_link": base_link, "link_1": link_1, "link_2": link_2, "link_3": link_3,
    "link_4": link_4, "link_5": link_5, "link_6": link_6,
}


# --- union, cleaning, writing -------------------------------------------------------------


def union(parts: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Boolean union of the parts (manifold engine), snapped to a 1 µm grid."""
    merged = parts[0] if len(parts) == 1 else trimesh.boolean.union(list(parts),
                                                                    engine="manifold")
    mesh = trimesh.Trimesh(np.round(merged.vertices, 6), merged.faces, process=True)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    return mesh


def link_mesh(link: str, detail: Detail) -> trimesh.Trimesh:
    """One link's mesh at the given detail, in its own frame."""
    mesh = union(BUILDERS[link](detail))
    if not (mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0):
        raise RuntimeError(f"{link}: mesh is not a closed, outward-facing solid")
    return mesh


def stl_bytes(mesh: trimesh.Trimesh, title: str) -> bytes:
    """Binary STL: fixed 80-byte header, float32 normals and vertices, no attributes."""
    tris = mesh.vertices[mesh.faces]
    normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    record = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")])
    data = np.zeros(len(tris), dtype=record)
    data["normal"] = normals
    data["vertices"] = tris
    header = title.encode("ascii")[:80].ljust(80, b" ")
    return header + struct.pack("<I", len(tris)) + data.tobytes()


def write_meshes(out_dir: Path) -> dict[tuple[str, str], trimesh.Trimesh]:
    """Write visual/<link>.stl and collision/<link>.stl below ``out_dir``."""
    meshes = {}
    for kind, detail in (("visual", VISUAL), ("collision", COLLISION)):
        folder = out_dir / kind
        folder.mkdir(parents=True, exist_ok=True)
        for link in LINKS:
            mesh = link_mesh(link, detail)
            title = f"hgcli KR 5 arc {link} {kind} mesh, from robots/make_kr5_meshes.py"
            (folder / f"{link}.stl").write_bytes(stl_bytes(mesh, title))
            meshes[kind, link] = mesh
    return meshes


# --- checks against the published figures -------------------------------------------------


def rpy_matrix(roll: float, pitch: float, yaw: float) -> F64:
    """URDF rotation: R = Rz(yaw) · Ry(pitch) · Rx(roll)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def zero_pose_frames(urdf: Path = URDF) -> dict[str, F64]:
    """Every link frame in base_link at all joints 0, composed from the URDF's origins."""
    root = ET.parse(urdf).getroot()
    joints = {}
    for joint in root.iter("joint"):
        origin = joint.find("origin")
        xyz = [0.0, 0.0, 0.0] if origin is None else [float(s) for s in
                                                      origin.get("xyz", "0 0 0").split()]
        rpy = [0.0, 0.0, 0.0] if origin is None else [float(s) for s in
                                                      origin.get("rpy", "0 0 0").split()]
        step = np.eye(4)
        step[:3, :3] = rpy_matrix(*rpy)
        step[:3, 3] = xyz
        parent = joint.find("parent")
        child = joint.find("child")
        assert parent is not None and child is not None
        joints[child.get("link", "")] = (parent.get("link", ""), step)
    frames = {"base_link": np.eye(4)}
    pending = dict(joints)
    while pending:
        for child, (parent, step) in list(pending.items()):
            if parent in frames:
                frames[child] = frames[parent] @ step
                del pending[child]
    return frames


def bounds_deviation(bounds: F64, reference: Sequence[tuple[float, float]]) -> float:
    """Largest difference (m) between mesh bounds (2, 3) and reference (min, max) per axis."""
    ref = np.array(reference).T
    return float(np.max(np.abs(bounds - ref)))


def zero_pose_envelope(meshes: dict[str, trimesh.Trimesh]) -> F64:
    """Bounds (2, 3) in base_link of all link meshes at the zero pose."""
    frames = zero_pose_frames()
    points = [trimesh.transform_points(m.vertices, frames[link]) for link, m in meshes.items()]
    allp = np.vstack(points)
    return np.array([allp.min(axis=0), allp.max(axis=0)])


def report(meshes: dict[tuple[str, str], trimesh.Trimesh], out_dir: Path) -> None:
    def span(lo: float, hi: float) -> str:
        return f"{lo:+.3f}…{hi:+.3f}"

    worst = 0.0
    for kind in ("visual", "collision"):
        print(f"{kind} meshes (bounds in the link frame, m; reference in brackets)")
        for link in LINKS:
            mesh = meshes[kind, link]
            b = mesh.bounds
            ref = REFERENCE_EXTENTS[link]
            dev = bounds_deviation(b, ref)
            worst = max(worst, dev)
            axes = "  ".join(f"{'xyz'[i]} {span(b[0, i], b[1, i])} [{span(*ref[i])}]"
                             for i in range(3))
            size = (out_dir / kind / f"{link}.stl").stat().st_size
            print(f"  {link:9s} {axes}  dev {dev * 1000:4.1f} mm  "
                  f"{len(mesh.faces):5d} tris  {size / 1024:6.1f} KiB")
    env = zero_pose_envelope({link: meshes["visual", link] for link in LINKS})
    env_dev = bounds_deviation(env, REFERENCE_ENVELOPE)
    tool0 = zero_pose_frames()["tool0"][:3, 3]
    print("zero-pose envelope: " + "  ".join(
        f"{'xyz'[i]} {span(env[0, i], env[1, i])} [{span(*REFERENCE_ENVELOPE[i])}]"
        for i in range(3)) + f"  dev {env_dev * 1000:.1f} mm")
    print(f"tool0 at zero pose: ({tool0[0]:.4f}, {tool0[1]:.4f}, {tool0[2]:.4f})")
    print(f"largest per-link deviation from the published extents: {worst * 1000:.1f} mm")


def main(out_dir: Path | str = DEFAULT_OUT, *, verbose: bool = True) -> None:
    """Write all meshes below ``out_dir`` (and print the checks when ``verbose``)."""
    out = Path(out_dir)
    meshes = write_meshes(out)
    if verbose:
        report(meshes, out)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", nargs="?", type=Path, default=DEFAULT_OUT,
                        help="folder for visual/ and collision/ (default: %(default)s)")
    parser.add_argument("--quiet", action="store_true", help="do not print the checks")
    args = parser.parse_args()
    main(args.out_dir, verbose=not args.quiet)

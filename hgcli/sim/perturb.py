"""Robot models that differ from the robot in shape, by a known surface deviation.

A registration is only as good as the model it fits, and a user's model is never the
robot: meshes are approximate, simplified or convex, a motor or a dress pack is missing
or extra. These are generated here from a robot description, written as a new URDF with
its own meshes (so they load like any user's description), each with its surface
deviation measured:

- ``offset``: every moving link's mesh moved by ``amount`` m in a random direction of its
  own (the base's stays: the pose is measured from it, and a base mesh off its frame is a
  pose error no registration can see);
- ``scale``: every link's mesh scaled by ``1 + amount`` about its link frame;
- ``hull``: every link replaced by its convex hull (``amount`` unused);
- ``simplify``: every link decimated (open3d quadric decimation) to ``amount`` x its faces;
- ``missing``: the forearm's (``link_3``'s) rear, the motor end, cut away past ``amount`` m
  from its far end (trimesh plane slice, capped);
- ``extra``: a box of ``amount`` m edge (a motor, a dress pack's clamp) on top of the upper
  arm (``link_2``).

The deviation is per link, in the link's frame, symmetric: points spread by area over the
original link's surface are measured to the perturbed surface and the perturbed link's
to the original's, pooled over links (area-weighted); median, p90, p99 and max (m).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from hgcli.arrays import F64
from hgcli.errors import SimulationError
from hgcli.robot import RobotModel, load_robot

if TYPE_CHECKING:
    import trimesh

Perturbation = Literal["offset", "scale", "hull", "simplify", "missing", "extra"]
PERTURBATIONS: tuple[Perturbation, ...] = ("offset", "scale", "hull", "simplify", "missing",
                                           "extra")
#: Points per m² of surface used to measure a deviation (at least 2,000 per link).
DEVIATION_DENSITY = 40_000.0


@dataclass(frozen=True)
class PerturbedModel:
    """A perturbed description: ``urdf`` (written in its own folder), the loaded ``robot``,
    and its measured surface ``deviation`` (m: median, p90, p99, max)."""

    kind: Perturbation
    amount: float
    urdf: Path
    robot: RobotModel
    deviation: dict[str, float]


def _perturb_link(kind: Perturbation, amount: float, name: str, robot_base: str,
                  mesh: trimesh.Trimesh, rng: np.random.Generator) -> trimesh.Trimesh:
    import trimesh

    out = mesh.copy()
    if kind == "offset" and name != robot_base:
        d = rng.normal(size=3)
        out.apply_translation(amount * d / np.linalg.norm(d))
    elif kind == "scale":
        out.apply_scale(1.0 + amount)
    elif kind == "hull":
        out = mesh.convex_hull
    elif kind == "simplify":
        import open3d as o3d

        legacy = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                           o3d.utility.Vector3iVector(mesh.faces))
        target = max(12, round(amount * len(mesh.faces)))
        small = legacy.simplify_quadric_decimation(target)
        out = trimesh.Trimesh(np.asarray(small.vertices), np.asarray(small.triangles))
    elif kind == "missing" and name == "link_3":
        lo, hi = mesh.bounds
        cut = lo[0] + amount
        if cut >= hi[0]:
            raise SimulationError(f"perturbation 'missing' {amount} m cuts away all of {name}")
        out = trimesh.intersections.slice_mesh_plane(mesh, [1.0, 0.0, 0.0], [cut, 0.0, 0.0],
                                                     cap=True)
    elif kind == "extra" and name == "link_2":
        lo, hi = mesh.bounds
        box = trimesh.creation.box(extents=[amount, amount, amount])
        # on the upper arm's top (+z of link_2 faces up in the home pose) near its middle
        box.apply_translation([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]),
                               hi[2] + 0.5 * amount - 0.005])
        out = trimesh.util.concatenate([mesh, box])
    return out


def _area_points(mesh: trimesh.Trimesh, rng: np.random.Generator) -> F64:
    from hgcli.robot.meshes import sample_triangles

    count = max(2000, int(DEVIATION_DENSITY * float(mesh.area)))
    pts, _, _ = sample_triangles(np.asarray(mesh.triangles, np.float64), count, rng)
    return pts


def _distance(points: F64, mesh: trimesh.Trimesh) -> F64:
    """Unsigned distance (N,) of points to a mesh's surface (open3d's raycasting scene)."""
    import open3d as o3d

    tensor: Any = o3d.core.Tensor
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(tensor(np.asarray(mesh.vertices, np.float32)),
                        tensor(np.asarray(mesh.faces, np.uint32)))
    out: F64 = scene.compute_distance(tensor(points.astype(np.float32))).numpy().astype(
        np.float64)
    return out


def surface_deviation(original: dict[str, trimesh.Trimesh], other: dict[str, trimesh.Trimesh],
                      *, seed: int = 0) -> dict[str, float]:
    """Symmetric per-link surface distance (m) between two sets of link meshes (link frames).

    Each point is weighted by its link's area share, so that links count by their surface
    whatever their point count.
    """
    rng = np.random.default_rng(seed)
    dists, weights = [], []
    for name, mesh in original.items():
        if name not in other:
            continue
        for a, b in ((mesh, other[name]), (other[name], mesh)):
            pts = _area_points(a, rng)
            dists.append(_distance(pts, b))
            weights.append(np.full(len(pts), float(a.area) / len(pts)))
    d = np.concatenate(dists)
    w = np.concatenate(weights)
    order = np.argsort(d)
    cdf = np.cumsum(w[order]) / w.sum()

    def pct(p: float) -> float:
        at = min(int(np.searchsorted(cdf, p / 100.0)), len(d) - 1)
        return float(d[order[at]])

    return {"median_m": pct(50), "p90_m": pct(90), "p99_m": pct(99), "max_m": float(d.max())}


def _write_urdf(robot: RobotModel, meshes: dict[str, str], out: Path) -> None:
    """The robot's URDF with every link's geometry replaced by one mesh file (link frame)."""
    tree = ET.parse(robot.urdf_path)
    root = tree.getroot()
    for link in root.iter("link"):
        name = link.get("name", "")
        if name not in meshes:
            continue
        for child in list(link):
            if child.tag in ("visual", "collision"):
                link.remove(child)
        for tag in ("visual", "collision"):
            el = ET.SubElement(link, tag)
            geom = ET.SubElement(el, "geometry")
            ET.SubElement(geom, "mesh", filename=meshes[name])
    root.set("name", out.stem)
    tmp = out.with_suffix(".urdf.tmp")
    tree.write(tmp, encoding="unicode", xml_declaration=True)
    tmp.replace(out)


def perturbed_robot(robot: RobotModel | str, kind: Perturbation, amount: float, folder: Path,
                    *, seed: int = 0) -> PerturbedModel:
    """Write a perturbed copy of ``robot``'s description into ``folder``; load and measure it.

    Raises SimulationError for an unknown kind or an amount that leaves nothing.
    """
    from hgcli.robot.meshes import link_meshes

    if kind not in PERTURBATIONS:
        raise SimulationError(f"perturbation {kind!r} is not one of {', '.join(PERTURBATIONS)}")
    base = robot if isinstance(robot, RobotModel) else load_robot(robot)
    rng = np.random.default_rng(seed)
    original = link_meshes(base, "visual")
    tag = f"{kind}_{amount:g}".replace(".", "p")
    mesh_dir = folder / f"{tag}_meshes"
    mesh_dir.mkdir(parents=True, exist_ok=True)
    perturbed, files = {}, {}
    for name, mesh in original.items():
        new = _perturb_link(kind, amount, name, base.base_link, mesh, rng)
        path = mesh_dir / f"{name}.stl"
        new.export(str(path))
        perturbed[name] = new
        files[name] = f"{mesh_dir.name}/{name}.stl"
    urdf = folder / f"{base.name}_{tag}.urdf"
    _write_urdf(base, files, urdf)
    limits = base.urdf_path.with_name(base.urdf_path.stem + ".limits.toml")
    if limits.is_file():
        urdf.with_name(urdf.stem + ".limits.toml").write_text(limits.read_text())
    model = load_robot(urdf)
    return PerturbedModel(kind, amount, urdf, model,
                          surface_deviation(original, perturbed, seed=seed + 1))

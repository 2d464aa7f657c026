"""Load a robot: a built-in one by name, or any URDF by path, with its mesh files resolved.

``package://PKG/rest`` URIs are looked up in ``--package-path`` folders and then in
``ROS_PACKAGE_PATH``: a folder that is the package itself (named PKG or holding a
``package.xml`` that names PKG), or that holds it as a subfolder up to three levels down.
Acceleration and jerk limits, which URDF cannot hold, come from ``<urdf stem>.limits.toml``
beside the URDF when present, else from the defaults documented in docs/robots.md.
"""

from __future__ import annotations

import os
import re
import tomllib
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from hgcli.errors import RobotError
from hgcli.robot.model import F64, Geometry, JointSpec, JointType, RobotModel

BUILTIN_ROBOTS: dict[str, str] = {"kr5_arc": "kr5_arc/kr5_arc.urdf"}
# Without published values: reach top speed in 0.5 s, and full acceleration in 0.1 s.
DEFAULT_ACCEL_PER_SPEED = 2.0
DEFAULT_JERK_PER_ACCEL = 10.0
MESH_SUFFIXES = (".stl", ".dae", ".obj", ".ply", ".glb", ".gltf", ".off")


def robots_dir() -> Path:
    """Where the built-in robots live: inside an installed wheel, or in the source tree."""
    here = Path(__file__).resolve().parent.parent
    for candidate in (here / "_robots", here.parent / "robots"):
        if candidate.is_dir():
            return candidate
    raise RobotError("the built-in robots folder is missing from this installation")


def resolve_robot_path(spec: str | Path) -> Path:
    """The URDF file for a built-in robot name or a path."""
    text = str(spec)
    if text in BUILTIN_ROBOTS:
        return robots_dir() / BUILTIN_ROBOTS[text]
    path = Path(text).expanduser()
    if path.is_dir():
        urdfs = sorted(path.glob("*.urdf"))
        if len(urdfs) == 1:
            return urdfs[0]
    if path.is_file():
        return path
    raise RobotError(
        f"robot {text!r} not found: no built-in robot of that name "
        f"(built-in: {', '.join(BUILTIN_ROBOTS)}) and no such URDF file"
    )


def _package_roots(package_paths: Sequence[Path]) -> list[Path]:
    roots = [Path(p) for p in package_paths]
    env = os.environ.get("ROS_PACKAGE_PATH", "")
    roots += [Path(p) for p in env.split(os.pathsep) if p]
    return roots


def _package_name(folder: Path) -> str | None:
    manifest = folder / "package.xml"
    if not manifest.is_file():
        return None
    match = re.search(r"<name>\s*([^<\s]+)\s*</name>", manifest.read_text(errors="replace"))
    return match.group(1) if match else None


def find_package(name: str, roots: Sequence[Path]) -> Path | None:
    """The folder of ROS package ``name`` under the given roots, or None."""
    for root in roots:
        if not root.is_dir():
            continue
        if root.name == name or _package_name(root) == name:
            return root
        frontier = [root]
        for _depth in range(3):
            nxt: list[Path] = []
            for folder in frontier:
                try:
                    children = sorted(p for p in folder.iterdir() if p.is_dir())
                except OSError:
                    continue
                for child in children:
                    if child.name == name or _package_name(child) == name:
                        return child
                    nxt.append(child)
            frontier = nxt
    return None


def resolve_mesh_uri(uri: str, urdf_dir: Path, roots: Sequence[Path]) -> Path:
    """A mesh file path for a URDF mesh filename (``package://``, ``file://`` or relative)."""
    if uri.startswith("package://"):
        pkg, _, rest = uri[len("package://"):].partition("/")
        folder = find_package(pkg, roots)
        if folder is None:
            searched = ", ".join(str(r) for r in roots) or "nothing"
            raise RobotError(
                f"mesh {uri!r}: ROS package {pkg!r} not found (searched {searched})",
                hint="pass --package-path DIR or set ROS_PACKAGE_PATH",
            )
        path = folder / rest
    elif uri.startswith("file://"):
        path = Path(uri[len("file://"):])
    else:
        path = Path(uri) if Path(uri).is_absolute() else urdf_dir / uri
    if not path.is_file():
        raise RobotError(f"mesh {uri!r} not found at {path}")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise RobotError(f"mesh {path}: unsupported format (use {', '.join(MESH_SUFFIXES)})")
    return path


def _origin(value: Any) -> F64:
    return np.eye(4) if value is None else np.asarray(value, dtype=np.float64)


def _geometries(
    elements: Sequence[Any], urdf_dir: Path, roots: Sequence[Path], link: str,
    named_colors: dict[str, tuple[float, ...]] | None = None,
) -> tuple[Geometry, ...]:
    out: list[Geometry] = []
    for element in elements:
        geom = element.geometry
        origin = _origin(element.origin)
        rgba = None
        material = getattr(element, "material", None)
        if material is not None and material.color is not None:
            rgba = tuple(float(v) for v in material.color.rgba)
        elif material is not None and material.name in (named_colors or {}):
            # A visual may name a material whose colour is defined once at the robot level.
            rgba = (named_colors or {})[material.name]
        if geom is None:
            raise RobotError(f"link {link!r} has a visual or collision with no geometry")
        if geom.mesh is not None:
            scale = geom.mesh.scale
            s = (1.0, 1.0, 1.0) if scale is None else tuple(
                float(v) for v in np.broadcast_to(np.asarray(scale, float), (3,))
            )
            path = resolve_mesh_uri(geom.mesh.filename, urdf_dir, roots)
            out.append(Geometry("mesh", origin, path=path, uri=geom.mesh.filename,
                                scale=s, rgba=rgba))  # type: ignore[arg-type]
        elif geom.box is not None:
            size = tuple(float(v) for v in geom.box.size)
            out.append(Geometry("box", origin, size=size, rgba=rgba))  # type: ignore[arg-type]
        elif geom.cylinder is not None:
            out.append(Geometry("cylinder", origin, radius=float(geom.cylinder.radius),
                                length=float(geom.cylinder.length), rgba=rgba))  # type: ignore[arg-type]
        elif geom.sphere is not None:
            out.append(Geometry("sphere", origin, radius=float(geom.sphere.radius),
                                rgba=rgba))  # type: ignore[arg-type]
    return tuple(out)


def _read_limits_file(urdf: Path, explicit: Path | None) -> dict[str, dict[str, float]]:
    path = explicit or urdf.with_name(urdf.stem + ".limits.toml")
    if explicit is None and not path.is_file():
        return {}
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise RobotError(f"limits file {path} not found") from None
    except tomllib.TOMLDecodeError as err:
        raise RobotError(f"limits file {path}: {err}") from None
    unknown = set(data) - {"acceleration", "jerk", "velocity"}
    if unknown:
        raise RobotError(f"limits file {path}: unknown section(s) {', '.join(sorted(unknown))}")
    return {k: {n: float(v) for n, v in sec.items()} for k, sec in data.items()}


def _parse_xml(path: Path) -> Any:
    from lxml import etree

    try:
        return etree.parse(str(path), parser=etree.XMLParser(remove_blank_text=True))
    except etree.XMLSyntaxError as err:
        raise RobotError(f"{path}: malformed XML: {err}") from None
    except OSError as err:
        raise RobotError(f"{path}: cannot read: {err}") from None


def _longest_path_tip(children: dict[str, list[str]], base: str) -> str:
    best: tuple[int, str] = (0, base)
    stack = [(base, 0)]
    while stack:
        link, depth = stack.pop()
        if depth > best[0] or (depth == best[0] and link == "tool0"):
            best = (depth, link)
        stack.extend((c, depth + 1) for c in children.get(link, []))
    return best[1]


def load_robot(
    spec: str | Path,
    *,
    package_paths: Sequence[Path] = (),
    tip_link: str | None = None,
    limits_file: Path | None = None,
    cartesian_speed_limit: float = 0.25,
) -> RobotModel:
    """Load a robot by built-in name or URDF path and extract its chain to ``tip_link``.

    The default tip is ``tool0`` when the robot has one, else the last link of the longest
    chain from the root.
    """
    path = resolve_robot_path(spec).resolve()
    return _load_cached(path, tuple(Path(p) for p in package_paths),
                        os.environ.get("ROS_PACKAGE_PATH", ""), tip_link, limits_file,
                        cartesian_speed_limit)


def _mesh_files(root: Any, urdf_dir: Path, roots: Sequence[Path]) -> list[tuple[str, Path]]:
    """Every mesh the links' visual and collision elements name: (URI, resolved path)."""
    out = []
    for where in ("link/visual/geometry/mesh", "link/collision/geometry/mesh"):
        for element in root.iterfind(where):
            uri = element.get("filename") or ""
            out.append((uri, resolve_mesh_uri(uri, urdf_dir, roots)))
    return out


def _cache_key(path: Path, root: Any, roots: Sequence[Path], tip_link: str | None,
               limits_file: Path | None) -> str | None:
    """The robot cache's key of this description, or None when it is not cached (a
    missing file is reported by the full load, in its order)."""
    from hgcli.robot import cache

    if not cache.enabled():
        return None
    try:
        return cache.description_key(path, _mesh_files(root, path.parent, roots), tip_link,
                                     limits_file)
    except (RobotError, OSError):
        return None


@lru_cache(maxsize=16)
def _load_cached(path: Path, package_paths: tuple[Path, ...], _env: str, tip_link: str | None,
                 limits_file: Path | None, cartesian_speed_limit: float) -> RobotModel:
    from hgcli.robot import cache

    tree = _parse_xml(path)
    root = tree.getroot()
    if root.tag != "robot":
        raise RobotError(f"{path}: not a URDF (root element is <{root.tag}>, expected <robot>)")
    roots = _package_roots(package_paths)
    key = _cache_key(path, root, roots, tip_link, limits_file)
    if key is not None:
        compiled = cache.load(key, path, cartesian_speed_limit)
        if compiled is not None:
            return compiled
    model = _from_urdf(path, root, roots, tip_link, limits_file, cartesian_speed_limit, key)
    if key is not None:
        cache.store(model)
    return model


def _from_urdf(path: Path, root: Any, roots: Sequence[Path], tip_link: str | None,
               limits_file: Path | None, cartesian_speed_limit: float,
               key: str | None) -> RobotModel:
    """The robot of a parsed URDF document, read with yourdfpy."""
    import yourdfpy

    try:
        robot = yourdfpy.URDF._parse_robot(xml_element=root)
    except Exception as err:  # yourdfpy raises bare exceptions on malformed elements
        raise RobotError(f"{path}: invalid URDF: {err}") from None
    links = {link.name: link for link in robot.links}
    if not links:
        raise RobotError(f"{path}: the URDF has no links")
    joints = {j.child: j for j in robot.joints}
    for j in robot.joints:
        for end in (j.parent, j.child):
            if end not in links:
                raise RobotError(f"{path}: joint {j.name!r} refers to unknown link {end!r}")
    roots_links = [n for n in links if n not in joints]
    if len(roots_links) != 1:
        raise RobotError(f"{path}: expected one root link, found {len(roots_links)}")
    base = roots_links[0]
    children: dict[str, list[str]] = {}
    for j in robot.joints:
        children.setdefault(j.parent, []).append(j.child)
    tip = tip_link or ("tool0" if "tool0" in links else _longest_path_tip(children, base))
    if tip not in links:
        raise RobotError(f"{path}: tip link {tip!r} is not in the robot "
                         f"(links: {', '.join(links)})")
    chain_joints: list[Any] = []
    link = tip
    while link != base:
        chain_joints.append(joints[link])
        link = joints[link].parent
    chain_joints.reverse()
    extra = _read_limits_file(path, limits_file)

    specs: list[JointSpec] = []
    origins: list[F64] = []
    link_segment: dict[str, int] = {base: 0}
    link_offset: dict[str, F64] = {base: np.eye(4)}
    pending = np.eye(4)
    for j in chain_joints:
        origin = _origin(j.origin)
        if j.type == "fixed":
            pending = pending @ origin
            link_segment[j.child] = len(specs)
            link_offset[j.child] = pending.copy()
            continue
        if j.type not in ("revolute", "continuous", "prismatic"):
            raise RobotError(f"{path}: joint {j.name!r} has type {j.type!r}; hgcli supports "
                             "revolute, continuous, prismatic and fixed joints")
        axis = np.asarray(j.axis if j.axis is not None else [1.0, 0.0, 0.0], float)
        norm = float(np.linalg.norm(axis))
        if norm == 0.0:
            raise RobotError(f"{path}: joint {j.name!r} has a zero axis")
        lim = j.limit
        if j.type == "continuous":
            lower, upper = -np.inf, np.inf
        else:
            if lim is None or lim.lower is None or lim.upper is None:
                raise RobotError(f"{path}: joint {j.name!r} has no position limits")
            lower, upper = float(lim.lower), float(lim.upper)
        velocity = extra.get("velocity", {}).get(j.name)
        if velocity is None:
            velocity = float(lim.velocity) if lim is not None and lim.velocity else 0.0
        if not velocity > 0.0:
            raise RobotError(f"{path}: joint {j.name!r} has no velocity limit",
                             hint="add <limit velocity=...> or a velocity entry in a limits file")
        accel = extra.get("acceleration", {}).get(j.name, DEFAULT_ACCEL_PER_SPEED * velocity)
        jerk = extra.get("jerk", {}).get(j.name, DEFAULT_JERK_PER_ACCEL * accel)
        jtype: JointType = j.type
        specs.append(JointSpec(j.name, jtype, j.parent, j.child, axis / norm,
                               lower, upper, velocity, accel, jerk))
        origins.append(pending @ origin)
        pending = np.eye(4)
        link_segment[j.child] = len(specs)
        link_offset[j.child] = np.eye(4)
    if not specs:
        raise RobotError(f"{path}: no movable joint between {base!r} and {tip!r}")

    # Links off the chain ride on the nearest chain link above them, off-chain joints at zero.
    for name in links:
        if name in link_segment:
            continue
        offset = np.eye(4)
        cur = name
        while cur not in link_segment:
            offset = _origin(joints[cur].origin) @ offset
            cur = joints[cur].parent
        link_segment[name] = link_segment[cur]
        link_offset[name] = link_offset[cur] @ offset

    urdf_dir = path.parent
    named_colors = {m.name: tuple(float(v) for v in m.color.rgba)
                    for m in robot.materials if m.name and m.color is not None}
    visuals = {n: _geometries(lk.visuals, urdf_dir, roots, n, named_colors)
               for n, lk in links.items()}
    collisions = {n: _geometries(lk.collisions, urdf_dir, roots, n) for n, lk in links.items()}
    return RobotModel(
        name=str(robot.name),
        urdf_path=path,
        base_link=base,
        tip_link=tip,
        joints=tuple(specs),
        segment_origins=np.array(origins),
        link_segment=link_segment,
        link_offset=link_offset,
        visuals=visuals,
        collisions=collisions,
        cartesian_speed_limit=cartesian_speed_limit,
        cache_key=key,
    )

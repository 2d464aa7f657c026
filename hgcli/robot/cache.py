"""The robot cache: a robot description compiled once, so later loads need neither
yourdfpy nor trimesh.

The first load of a URDF parses it with yourdfpy and its meshes with trimesh; the result
(the chain, its limits, the links' visual and collision elements, and every link's meshes
and collision hull as arrays: :mod:`hgcli.robot.geometry`) goes into one ``.npz`` file in
the user's cache folder (``$XDG_CACHE_HOME/hgcli/robots``, else ``~/.cache/hgcli/robots``,
beside the compiled kernels' folder of a read-only install). The file is named by a
SHA-256 of everything the result was made from: the URDF's bytes, the limits file's, the
tip link, every referenced mesh file's path and bytes (a changed mesh makes a new key),
the versions of yourdfpy and trimesh and the source of the code that compiles it. What
is derived from a robot later (a guide's link spheres) can be kept beside it with
:func:`derived`, keyed the same way.

A cache file is trusted only as far as it is checked: it is opened without following a
symbolic link, must name the key it was looked up by, and every array must have the
shape, type and range its use needs; anything else is a miss, and the file is rebuilt.
Files are written atomically and only into the cache folder (their names are hex keys);
a folder that cannot be written only means compiling again next time.
``HGCLI_ROBOT_CACHE=off`` turns the cache off (every load compiles, nothing is written).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
from collections.abc import Callable, Iterable, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli import __version__
from hgcli.arrays import F64
from hgcli.robot.geometry import MEMO_KEY, RobotGeometry, TriangleMesh, build_geometry
from hgcli.robot.model import Geometry, JointSpec, RobotModel

FORMAT = 1
MAX_BYTES = 512 * 2**20   # a cache file larger than this is not read (a robot is ~1 MB)
# glTF keeps its geometry in buffer files the URDF does not name: not keyed, not cached.
UNCACHEABLE_SUFFIXES = (".gltf",)
_HERE = Path(__file__).resolve().parent
# The code whose output a cache file holds: a change to it is a new key.
SOURCES = tuple(_HERE / f"{name}.py" for name in ("description", "model", "meshes",
                                                 "geometry", "cache"))
_HEX = re.compile(r"[0-9a-f]{64}")
_JOINT_TYPES = ("revolute", "continuous", "prismatic")
_GEOMETRY_KINDS = ("mesh", "box", "cylinder", "sphere")


def enabled() -> bool:
    return os.environ.get("HGCLI_ROBOT_CACHE", "").lower() not in ("off", "0", "no")


def cache_dir() -> Path:
    """Where compiled robots live (the XDG user cache, as for the compiled kernels)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "hgcli" / "robots"


def _versions() -> str:
    out = []
    for dist in ("yourdfpy", "trimesh"):
        try:
            out.append(f"{dist}={metadata.version(dist)}")
        except metadata.PackageNotFoundError:
            out.append(f"{dist}=")
    return " ".join(out)


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def description_key(urdf: Path, mesh_paths: Sequence[tuple[str, Path]], tip_link: str | None,
                    limits_file: Path | None) -> str | None:
    """The content key of a description: ``urdf`` and its limits file (``limits_file``,
    else ``<stem>.limits.toml`` beside it when present), the ``tip_link`` asked for, and
    each referenced mesh (URI, resolved path, bytes). None when it is not cacheable."""
    if any(p.suffix.lower() in UNCACHEABLE_SUFFIXES for _, p in mesh_paths):
        return None
    h = hashlib.sha256()
    h.update(f"hgcli robot cache {FORMAT} hgcli={__version__} {_versions()}\n".encode())
    for src in SOURCES:
        h.update(hashlib.sha256(src.read_bytes()).digest())
    h.update(b"urdf " + hashlib.sha256(urdf.read_bytes()).digest())
    limits = limits_file or urdf.with_name(urdf.stem + ".limits.toml")
    if limits.is_file():
        h.update(b"limits " + hashlib.sha256(limits.read_bytes()).digest())
    elif limits_file is not None:
        return None   # the load will say the file is missing
    h.update(f"tip {tip_link!r}\n".encode())
    for uri, path in mesh_paths:
        h.update(json.dumps([uri, str(path), _sha256_file(path)]).encode() + b"\n")
    return h.hexdigest()


# ---- reading and writing files in the cache folder --------------------------------------
def _file(key: str, suffix: str = "") -> Path:
    if not _HEX.fullmatch(key) or not re.fullmatch(r"[0-9a-z_.-]*", suffix):
        raise ValueError(f"not a cache key: {key!r}{suffix!r}")
    return cache_dir() / f"{key}{suffix}.npz"


def _read(path: Path) -> dict[str, NDArray[Any]] | None:
    """The arrays of a cache file, or None when it is missing, a symbolic link, too big or
    not an ``.npz`` of plain arrays."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return None
    try:
        with os.fdopen(fd, "rb") as f:
            data = f.read(MAX_BYTES + 1)
        if len(data) > MAX_BYTES:
            return None
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            return {name: npz[name] for name in npz.files}
    except Exception:  # a damaged or foreign file is a miss, whatever numpy says of it
        return None


def _write(path: Path, arrays: dict[str, NDArray[Any]]) -> None:
    from hgcli.atomic import write_bytes

    buf = io.BytesIO()
    np.savez(buf, **arrays)  # type: ignore[arg-type]
    try:
        write_bytes(path, buf.getvalue())
    except Exception:  # an unwritable cache only means compiling again next time
        return


def _meta(doc: dict[str, Any]) -> NDArray[np.uint8]:
    return np.frombuffer(json.dumps(doc, allow_nan=True).encode(), np.uint8)


def _read_meta(arrays: dict[str, NDArray[Any]]) -> dict[str, Any]:
    raw = arrays.get("meta")
    if raw is None or raw.dtype != np.uint8 or raw.ndim != 1:
        raise ValueError("no meta")
    doc = json.loads(raw.tobytes().decode())
    if not isinstance(doc, dict):
        raise ValueError("meta is not a table")
    return doc


# ---- the compiled description ----------------------------------------------------------
def _float_array(arrays: dict[str, NDArray[Any]], name: str, shape: tuple[int, ...]) -> F64:
    a = arrays[name]
    if a.dtype != np.float64 or a.ndim != len(shape) or any(
            want >= 0 and got != want for got, want in zip(a.shape, shape, strict=True)):
        raise ValueError(f"{name}: shape {a.shape} {a.dtype}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: not finite")
    return np.array(a)


def _mesh(arrays: dict[str, NDArray[Any]], prefix: str, hull: bool) -> TriangleMesh:
    v = _float_array(arrays, f"{prefix}_v", (-1, 3))
    f = arrays[f"{prefix}_f"]
    if f.dtype != np.int64 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or len(v) == 0:
        raise ValueError(f"{prefix}: faces")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"{prefix}: face index out of range")
    n = _float_array(arrays, f"{prefix}_n", (len(f), 3)) if hull else None
    return TriangleMesh(v, np.array(f), n)


def _geometry_doc(g: Geometry, index: int) -> dict[str, Any]:
    return {"kind": g.kind, "origin": index, "path": None if g.path is None else str(g.path),
            "uri": g.uri, "scale": list(g.scale), "size": list(g.size), "radius": g.radius,
            "length": g.length, "rgba": None if g.rgba is None else list(g.rgba)}


def _triple(v: Any) -> tuple[float, float, float]:
    t = tuple(float(x) for x in v)
    if len(t) != 3:
        raise ValueError("not three numbers")
    return t


def _geometry(doc: dict[str, Any], origins: F64) -> Geometry:
    kind = doc["kind"]
    if kind not in _GEOMETRY_KINDS:
        raise ValueError(f"geometry kind {kind!r}")
    rgba = None if doc["rgba"] is None else tuple(float(x) for x in doc["rgba"])
    if rgba is not None and len(rgba) != 4:
        raise ValueError("rgba")
    path = None if doc["path"] is None else Path(str(doc["path"]))
    if kind == "mesh" and path is None:
        raise ValueError("a mesh without a path")
    return Geometry(kind, origins[int(doc["origin"])].copy(), path=path,
                    uri=None if doc["uri"] is None else str(doc["uri"]),
                    scale=_triple(doc["scale"]), size=_triple(doc["size"]),
                    radius=float(doc["radius"]), length=float(doc["length"]),
                    rgba=rgba)


def encode(robot: RobotModel, geometry: RobotGeometry, key: str) -> dict[str, NDArray[Any]]:
    """A robot and its geometry as the arrays of a cache file."""
    links = list(robot.link_names)
    origins: list[F64] = []
    elements: dict[str, dict[str, list[dict[str, Any]]]] = {"visual": {}, "collision": {}}
    for kind, table in (("visual", robot.visuals), ("collision", robot.collisions)):
        for name, geoms in table.items():
            entry = elements[kind][name] = []
            for g in geoms:
                entry.append(_geometry_doc(g, len(origins)))
                origins.append(np.asarray(g.origin, np.float64))
    doc = {
        "format": FORMAT, "key": key, "name": robot.name, "base_link": robot.base_link,
        "tip_link": robot.tip_link, "links": links,
        "link_segment": [robot.link_segment[n] for n in links],
        "joints": [{"name": j.name, "type": j.type, "parent": j.parent, "child": j.child,
                    "lower": j.lower, "upper": j.upper, "max_velocity": j.max_velocity,
                    "max_acceleration": j.max_acceleration, "max_jerk": j.max_jerk}
                   for j in robot.joints],
        "elements": elements,
        "meshes": {kind: [links.index(n) for n in geometry.meshes(kind)]
                   for kind in ("collision", "visual")},
        "hulls": [links.index(n) for n in geometry.hulls],
    }
    arrays: dict[str, NDArray[Any]] = {
        "meta": _meta(doc),
        "segment_origins": np.asarray(robot.segment_origins, np.float64).reshape(-1, 4, 4),
        "axes": np.array([j.axis for j in robot.joints], np.float64).reshape(-1, 3),
        "link_offset": np.array([robot.link_offset[n] for n in links], np.float64),
        "element_origins": np.array(origins, np.float64).reshape(-1, 4, 4),
    }
    for kind in ("collision", "visual"):
        for name, mesh in geometry.meshes(kind).items():  # type: ignore[arg-type]
            i = links.index(name)
            arrays[f"{kind}{i}_v"], arrays[f"{kind}{i}_f"] = mesh.vertices, mesh.faces
    for name, hull in geometry.hulls.items():
        i = links.index(name)
        arrays[f"hull{i}_v"], arrays[f"hull{i}_f"] = hull.vertices, hull.faces
        arrays[f"hull{i}_n"] = hull.normals  # type: ignore[assignment]
    return arrays


def decode(arrays: dict[str, NDArray[Any]], key: str, urdf: Path,
           cartesian_speed_limit: float) -> RobotModel:
    """A robot (its geometry in its memo) from a cache file's arrays; raises on anything
    that does not hold together."""
    doc = _read_meta(arrays)
    if doc.get("format") != FORMAT or doc.get("key") != key:
        raise ValueError("another format or key")
    links = [str(n) for n in doc["links"]]
    joints_doc = doc["joints"]
    n = len(joints_doc)
    if n == 0 or len(set(links)) != len(links):
        raise ValueError("no joints, or links named twice")
    axes = _float_array(arrays, "axes", (n, 3))
    joints = []
    for j, a in zip(joints_doc, axes, strict=True):
        if j["type"] not in _JOINT_TYPES or abs(float(np.linalg.norm(a)) - 1.0) > 1e-9:
            raise ValueError("joint")
        lim = [float(j[k]) for k in ("lower", "upper", "max_velocity", "max_acceleration",
                                     "max_jerk")]
        if not (lim[0] <= lim[1] and all(v > 0 and np.isfinite(v) for v in lim[2:])):
            raise ValueError("joint limits")
        joints.append(JointSpec(str(j["name"]), j["type"], str(j["parent"]), str(j["child"]),
                                a, *lim))
    segments = [int(s) for s in doc["link_segment"]]
    if len(segments) != len(links) or min(segments) < 0 or max(segments) > n:
        raise ValueError("link segments")
    offsets = _float_array(arrays, "link_offset", (len(links), 4, 4))
    origins = _float_array(arrays, "element_origins", (-1, 4, 4))
    elements: dict[str, dict[str, tuple[Geometry, ...]]] = {}
    for kind in ("visual", "collision"):
        table = doc["elements"][kind]
        if set(table) != set(links):
            raise ValueError(f"{kind} elements")
        elements[kind] = {name: tuple(_geometry(g, origins) for g in table[name])
                          for name in links}
    tables: dict[str, dict[str, TriangleMesh]] = {}
    for kind, indices in (("collision", doc["meshes"]["collision"]),
                          ("visual", doc["meshes"]["visual"]), ("hull", doc["hulls"])):
        tables[kind] = {links[int(i)]: _mesh(arrays, f"{kind}{int(i)}", kind == "hull")
                        for i in indices}
    if doc["base_link"] not in links or doc["tip_link"] not in links:
        raise ValueError("base or tip")
    robot = RobotModel(
        name=str(doc["name"]), urdf_path=urdf, base_link=str(doc["base_link"]),
        tip_link=str(doc["tip_link"]), joints=tuple(joints),
        segment_origins=_float_array(arrays, "segment_origins", (n, 4, 4)),
        link_segment=dict(zip(links, segments, strict=True)),
        link_offset={name: offsets[i] for i, name in enumerate(links)},
        visuals=elements["visual"], collisions=elements["collision"],
        cartesian_speed_limit=cartesian_speed_limit, cache_key=key)
    robot.memo[MEMO_KEY] = RobotGeometry(tables["collision"], tables["visual"],
                                         tables["hull"])
    return robot


def load(key: str, urdf: Path, cartesian_speed_limit: float) -> RobotModel | None:
    """The compiled robot of ``key``, or None when the cache has no sound file for it."""
    if not enabled():
        return None
    arrays = _read(_file(key))
    if arrays is None:
        return None
    try:
        return decode(arrays, key, urdf, cartesian_speed_limit)
    except Exception:  # whatever does not hold together is a miss, rebuilt by the caller
        return None


def store(robot: RobotModel) -> None:
    """Compile ``robot``'s geometry (trimesh) and write both to the cache under its key.
    A mesh trimesh cannot read is left for the command that needs it to report."""
    from hgcli.errors import RobotError

    if robot.cache_key is None or not enabled():
        return
    try:
        geometry = build_geometry(robot)
    except RobotError:
        return
    robot.memo[MEMO_KEY] = geometry
    _write(_file(robot.cache_key), encode(robot, geometry, robot.cache_key))


# ---- what is derived from a robot --------------------------------------------------------
Arrays = dict[str, NDArray[Any]]


def derived(robot: RobotModel, name: str, params: dict[str, Any], sources: Iterable[Path],
            compute: Callable[[], Arrays], check: Callable[[Arrays], bool]) -> Arrays:
    """Arrays derived from ``robot`` by ``compute`` (with ``params``, by the code in
    ``sources``), kept in the robot cache beside the robot: read back when ``check``
    accepts them, else computed and written. Once per process per robot."""
    memo_key = f"derived {name} {json.dumps(params, sort_keys=True)}"
    held = robot.memo.get(memo_key)
    if isinstance(held, dict):
        return held
    if robot.cache_key is None or not enabled():
        out = compute()
        robot.memo[memo_key] = out
        return out
    h = hashlib.sha256(f"{robot.cache_key} {memo_key}\n".encode())
    for src in sources:
        h.update(hashlib.sha256(Path(src).read_bytes()).digest())
    suffix = "-" + h.hexdigest()[:32]
    path = _file(robot.cache_key, suffix)
    arrays = _read(path)
    found: Arrays | None = None
    if arrays is not None:
        try:
            doc = _read_meta(arrays)
            if doc.get("key") == robot.cache_key and doc.get("derived") == memo_key:
                found = {k: v for k, v in arrays.items() if k != "meta"}
                if not check(found):
                    found = None
        except Exception:  # a damaged or foreign file is a miss
            found = None
    if found is None:
        found = compute()
        _write(path, {**found, "meta": _meta({"key": robot.cache_key, "derived": memo_key})})
    robot.memo[memo_key] = found
    return found

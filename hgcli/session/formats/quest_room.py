"""Quest room captures in Meta's synthetic-environment layout (the IWER environment module).

A JSON object ``{"type": "scene", "version": 1, "spatialEntities": [...]}``. Each entity has
a ``uuid``, a ``semanticLabel_META`` (``FLOOR``, ``WALL_FACE``, ``TABLE``, ``GLOBAL_MESH``,
...), a ``locatable_META`` pose ``{position: {x, y, z}, orientation: {x, y, z, w}}``
(entity2world) and one shape in the entity's frame:

- ``bounded2D_META`` ``{offset: {x, y}, extent: {width, height}}``: a rectangle in the
  entity's x–y plane (a wall, the floor), two triangles here;
- ``bounded3D_META`` ``{offset: {x, y, z}, extent: {width, height, depth}}``: a box (a
  table, a couch), twelve triangles;
- ``triangleMesh_META`` ``{vertices, indices}``: base64 of little-endian float32 x, y, z
  triples and uint32 triangle indices (the room's scanned mesh).

Every shape is carried to the world by its entity's pose and merged into one spatial
mesh; the summary keeps each part with its label, kind and triangle range. WebXR space:
right-handed, +y up, metres (``yup_rh``, converted to REP-103 by ingest).
"""

from __future__ import annotations

import base64
import binascii
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from hgcli.session.formats.base import (
    Importer,
    Locator,
    RawMesh,
    ReadOptions,
    Recording,
    fail,
    read_text,
)

_TYPE = re.compile(rb'"type"\s*:\s*"scene"')
_ENTITIES = re.compile(rb'"spatialEntities"\s*:')
_SHAPES = ("bounded2D_META", "bounded3D_META", "triangleMesh_META")
# a box's corners (x, y, z in 0/1 of the extent) and its twelve outward triangles
_BOX_CORNERS = np.array([[i & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], np.float64)
_BOX_FACES = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                       [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]],
                      np.int64)


def sniff(head: bytes, path: Path) -> bool:
    text = head.lstrip(b"\xef\xbb\xbf \t\r\n")
    return text.startswith(b"{") and bool(_TYPE.search(head) and _ENTITIES.search(head))


def _numbers(path: Path, obj: Any, keys: tuple[str, ...], what: str, where: str) -> np.ndarray:
    if not isinstance(obj, dict):
        raise fail(path, f"{what} is not an object with {', '.join(keys)}", where)
    out = []
    for k in keys:
        v = obj.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise fail(path, f"{what}.{k} is not a finite number (got {v!r})", where)
        out.append(float(v))
    return np.array(out)


def _pose(path: Path, entity: dict[str, Any], where: str) -> np.ndarray:
    loc = entity.get("locatable_META")
    if not isinstance(loc, dict):
        raise fail(path, "has no locatable_META pose", where)
    p = _numbers(path, loc.get("position"), ("x", "y", "z"), "locatable_META.position", where)
    q = _numbers(path, loc.get("orientation"), ("x", "y", "z", "w"),
                 "locatable_META.orientation", where)
    norm = float(np.linalg.norm(q))
    if not 0.5 < norm < 1.5:
        raise fail(path, f"locatable_META.orientation is not a unit quaternion (norm "
                   f"{norm:.3g})", where)
    x, y, z, w = q / norm
    out = np.eye(4)
    out[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                   [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                   [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    out[:3, 3] = p
    return out


def _decode(path: Path, text: Any, dtype: str, what: str, where: str) -> np.ndarray:
    if not isinstance(text, str):
        raise fail(path, f"triangleMesh_META.{what} is not a base64 string", where)
    try:
        raw = base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        raise fail(path, f"triangleMesh_META.{what} is not valid base64", where) from None
    size = np.dtype(dtype).itemsize
    if len(raw) % size:
        raise fail(path, f"triangleMesh_META.{what} holds {len(raw)} bytes, not a whole "
                   f"number of {np.dtype(dtype).name} values", where)
    return np.frombuffer(raw, dtype=dtype)


def _shape(path: Path, entity: dict[str, Any], where: str) -> tuple[str, np.ndarray,
                                                                    np.ndarray]:
    """(kind, vertices (V, 3) in the entity's frame, faces (F, 3))."""
    if "triangleMesh_META" in entity:
        m = entity["triangleMesh_META"]
        if not isinstance(m, dict):
            raise fail(path, "triangleMesh_META is not an object", where)
        v = _decode(path, m.get("vertices"), "<f4", "vertices", where).astype(np.float64)
        i = _decode(path, m.get("indices"), "<u4", "indices", where).astype(np.int64)
        if len(v) % 3 or len(i) % 3:
            raise fail(path, "triangleMesh_META holds a count of vertex values or indices "
                       "that is not a multiple of 3", where)
        v, f = v.reshape(-1, 3), i.reshape(-1, 3)
        if not np.all(np.isfinite(v)):
            raise fail(path, "triangleMesh_META has vertices that are not finite", where)
        if f.size and f.max() >= len(v):
            raise fail(path, f"triangleMesh_META index {int(f.max())} is past its "
                       f"{len(v)} vertices", where)
        return "mesh", v, f
    if "bounded3D_META" in entity:
        b = entity["bounded3D_META"]
        off = _numbers(path, (b or {}).get("offset"), ("x", "y", "z"),
                       "bounded3D_META.offset", where)
        ext = _numbers(path, (b or {}).get("extent"), ("width", "height", "depth"),
                       "bounded3D_META.extent", where)
        if np.any(ext < 0):
            raise fail(path, "bounded3D_META.extent is negative", where)
        return "box", off + _BOX_CORNERS * ext, _BOX_FACES.copy()
    b = entity["bounded2D_META"]
    off = _numbers(path, (b or {}).get("offset"), ("x", "y"), "bounded2D_META.offset", where)
    ext = _numbers(path, (b or {}).get("extent"), ("width", "height"),
                   "bounded2D_META.extent", where)
    if np.any(ext < 0):
        raise fail(path, "bounded2D_META.extent is negative", where)
    corners = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float64) * ext + off
    v = np.column_stack([corners, np.zeros(4)])
    return "plane", v, np.array([[0, 1, 2], [0, 2, 3]], np.int64)


def read(path: Path, options: ReadOptions) -> Recording:
    try:
        doc = json.loads(read_text(path))
    except json.JSONDecodeError as err:
        raise fail(path, f"is not valid JSON: {err.msg}",
                   f"line {err.lineno} column {err.colno}") from None
    except RecursionError:
        raise fail(path, "JSON is nested too deeply") from None
    if not isinstance(doc, dict) or doc.get("type") != "scene" or not isinstance(
            doc.get("spatialEntities"), list):
        raise fail(path, "is not a Quest room capture: expected an object with type "
                   "\"scene\" and a spatialEntities list")
    verts: list[np.ndarray] = []
    faces: list[np.ndarray] = []
    parts: list[dict[str, Any]] = []
    count_v = count_f = 0
    for k, entity in enumerate(doc["spatialEntities"]):
        where = f"spatialEntities[{k}]"
        if not isinstance(entity, dict):
            raise fail(path, "entity is not an object", where)
        if not any(s in entity for s in _SHAPES):
            continue                       # an anchor or a room layout: nothing to draw
        e2w = _pose(path, entity, where)
        kind, v, f = _shape(path, entity, where)
        verts.append(v @ e2w[:3, :3].T + e2w[:3, 3])
        faces.append(f + count_v)
        parts.append({"label": str(entity.get("semanticLabel_META", "")), "kind": kind,
                      "uuid": str(entity.get("uuid", "")), "faces": [count_f,
                                                                      count_f + len(f)]})
        count_v += len(v)
        count_f += len(f)
    if not count_f:
        raise fail(path, "holds no plane, box or mesh to make a spatial mesh of")
    mesh = RawMesh(vertices=np.concatenate(verts), faces=np.concatenate(faces),
                   parts=len(parts), where=Locator("vertex"))
    kinds = {kind: sum(p["kind"] == kind for p in parts) for kind in ("mesh", "plane", "box")}
    return Recording(source_frame="yup_rh", units_m=1.0, mesh=mesh,
                     details={"entities": len(doc["spatialEntities"]), **kinds,
                              "parts": parts})


IMPORTER = Importer(
    name="quest-room",
    description="Quest room capture, Meta synthetic-environment layout (scene JSON): "
                "spatial mesh with labelled planes and boxes",
    provides=frozenset({"mesh"}),
    suffixes=(".json",),
    sniff=sniff,
    read=read,
)

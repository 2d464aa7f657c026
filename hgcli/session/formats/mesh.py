"""Plain triangle meshes (OBJ, PLY, GLB / glTF, STL, OFF), read with trimesh.

The content decides the type (PLY and OFF headers, the GLB magic, glTF JSON, binary STL's
size rule, ASCII STL's ``solid``, OBJ vertex lines), so a file's suffix need not be right.
Frame conventions differ by format and cannot be read from the file, so each type has a
default (``--up-axis`` / ``--source-frame`` override it): glTF / GLB are +y up by their
specification, OBJ exports are +y up by common practice; PLY, STL and OFF, usually from
CAD tools or from hgcli itself, are taken as z up (REP-103).
"""

from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np

from hgcli.frames import SourceFrame
from hgcli.session.formats.base import (
    SNIFF_BYTES,
    Importer,
    RawMesh,
    ReadOptions,
    Recording,
    fail,
    too_many,
)
from hgcli.session.ply import read_hgcli_ply

_OBJ_VERTEX = re.compile(rb"^v[ \t]+[-+0-9.eE]+[ \t]+[-+0-9.eE]+[ \t]+[-+0-9.eE]+", re.M)
DEFAULT_FRAME: dict[str, SourceFrame] = {
    "ply": "rep103", "stl": "rep103", "off": "rep103", "obj": "yup_rh", "glb": "yup_rh",
    "gltf": "yup_rh",
}


def mesh_type(head: bytes, path: Path) -> str | None:
    """The mesh file type the content shows ('ply', 'glb', 'stl', ...), or None."""
    if head.startswith((b"ply\n", b"ply\r\n")):
        return "ply"
    if head.startswith(b"glTF"):
        return "glb"
    if head.startswith(b"OFF"):
        return "off"
    stripped = head.lstrip()
    if stripped.startswith(b"{") and b'"asset"' in head:
        return "gltf"
    if len(head) >= 84:
        (count,) = struct.unpack_from("<I", head, 80)
        try:
            size = path.stat().st_size
        except OSError:
            size = -1
        if size == 84 + 50 * count and count > 0:
            return "stl"
    if stripped.startswith(b"solid") and (b"facet" in head or len(head) < SNIFF_BYTES):
        return "stl"
    if _OBJ_VERTEX.search(head):
        return "obj"
    return None


def sniff(head: bytes, path: Path) -> bool:
    return mesh_type(head, path) is not None


def read(path: Path, options: ReadOptions) -> Recording:
    try:
        with path.open("rb") as fh:
            head = fh.read(SNIFF_BYTES)
    except OSError as err:
        raise fail(path, f"cannot be read ({err.strerror or err})") from None
    kind = mesh_type(head, path) or path.suffix.lower().lstrip(".")
    if kind not in DEFAULT_FRAME:
        raise fail(path, "is not a mesh file this importer knows (OBJ, PLY, GLB, glTF, STL, "
                   "OFF)", "byte 0")
    faces_declared = _declared_faces(path, kind, head)
    if faces_declared > options.max_triangles:
        raise too_many(path, "faces", faces_declared, options.max_triangles, "max_triangles")
    verts, faces, parts = _load(path, kind)
    return Recording(source_frame=DEFAULT_FRAME[kind], units_m=1.0,
                     mesh=RawMesh(vertices=verts, faces=faces, parts=parts),
                     details={"type": kind})


def _declared_faces(path: Path, kind: str, head: bytes) -> int:
    """The face count a mesh file states or shows, found without loading it (0: unknown).

    OBJ: its ``f`` lines, counted in chunks; PLY: the header's ``element face``; binary STL:
    the count after its 80-byte header. Loading a mesh costs far more memory than its file,
    so the limit is checked on this first."""
    if kind == "ply":
        found = re.search(rb"element\s+face\s+(\d+)", head.split(b"end_header")[0])
        return int(found.group(1)) if found else 0
    if kind == "stl" and not head.lstrip().startswith(b"solid") and len(head) >= 84:
        return int.from_bytes(head[80:84], "little")
    if kind != "obj":
        return 0
    count, last = 0, b"\n"
    with path.open("rb") as fh:
        while block := fh.read(1 << 24):
            count += (last + block).count(b"\nf ")
            last = block[-1:]
    return count


def _load(path: Path, kind: str) -> tuple[np.ndarray, np.ndarray, int]:
    if kind == "ply":
        try:
            own = read_hgcli_ply(path)
        except ValueError as err:
            raise fail(path, f"corrupt PLY: {err}") from None
        if own is not None:
            return own[0], own[1], 1
    import trimesh

    try:
        loaded = trimesh.load(str(path), file_type=kind, force="mesh", process=False)
    except Exception as err:  # trimesh raises many types on bad files: all mean "corrupt"
        raise fail(path, f"cannot be read as {kind.upper()}: {type(err).__name__}: {err}"
                   ) from None
    vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), np.float64)
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), np.int64)
    if vertices.ndim != 2 or vertices.shape[1:] != (3,):
        vertices = vertices.reshape(-1, 3) if vertices.size % 3 == 0 else np.zeros((0, 3))
    if faces.ndim != 2 or faces.shape[1:] != (3,):
        raise fail(path, f"{kind.upper()} has no triangle faces")
    return vertices, faces, 1


IMPORTER = Importer(
    name="mesh",
    description="plain triangle mesh: OBJ, PLY, GLB / glTF, STL, OFF (trimesh)",
    provides=frozenset({"mesh"}),
    suffixes=(".obj", ".ply", ".glb", ".gltf", ".stl", ".off"),
    sniff=sniff,
    read=read,
)

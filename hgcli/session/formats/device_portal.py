"""HoloLens Device Portal spatial-mapping export (3D View, "Save"): a Wavefront OBJ.

Several ``o Object.N`` blocks, one per spatial surface, each with ``v x y z`` vertices,
``vn`` normals and faces written ``f a//a b//b c//c`` (1-based indices into all vertices
so far). Metres, HoloLens world frame (right-handed, +y up). The surfaces are merged into
one mesh; normals are dropped (the mesh's winding defines its faces).

The parser classifies lines once and converts each kind in bulk; Python touches every line
only to split it, which keeps a million-triangle export to about a second.
"""

from __future__ import annotations

import re
from pathlib import Path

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

_OBJECT = re.compile(rb"^o Object\.?\d*\s*$", re.MULTILINE)
_FACE = re.compile(rb"^f +(-?\d+)(/[^ \r\n]*)?", re.MULTILINE)
_SLASHES = re.compile(r"/[^\s]*")


def sniff(head: bytes, path: Path) -> bool:
    if not _OBJECT.search(head):
        return False
    face = _FACE.search(head)
    # A block's faces may start after the first 64 KiB; when seen they must be a//a.
    return face is None or face.group(2) is None or face.group(2).startswith(b"//")


def parse_obj(path: Path, text: str) -> RawMesh:
    """Vertices, faces (fan-triangulated) and the object count of an OBJ text."""
    lines = text.splitlines()
    v_idx = [i for i, line in enumerate(lines) if line.startswith("v ")]
    f_idx = [i for i, line in enumerate(lines) if line.startswith("f ")]
    objects = sum(1 for line in lines if line.startswith("o "))
    verts = _vertices(path, lines, v_idx)
    faces = _faces(path, lines, v_idx, f_idx, len(verts))
    line_of_vertex = np.asarray(v_idx, np.int64) + 1
    return RawMesh(vertices=verts, faces=faces, parts=max(objects, 1),
                   where=Locator("line", line_of_vertex))


def _vertices(path: Path, lines: list[str], v_idx: list[int]) -> np.ndarray:
    rows = [lines[i].split() for i in v_idx]
    short = next((k for k, r in enumerate(rows) if len(r) < 4), None)
    if short is not None:
        raise fail(path, "a vertex needs three coordinates", f"line {v_idx[short] + 1}")
    try:
        return np.array([r[1:4] for r in rows], dtype=np.float64).reshape(-1, 3)
    except ValueError:
        for k, r in enumerate(rows):
            try:
                [float(x) for x in r[1:4]]
            except ValueError:
                raise fail(path, f"vertex coordinate is not a number: {lines[v_idx[k]]!r}",
                           f"line {v_idx[k] + 1}") from None
        raise


def _faces(path: Path, lines: list[str], v_idx: list[int], f_idx: list[int],
           n_verts: int) -> np.ndarray:
    bodies = [_SLASHES.sub("", lines[i][2:]).split() for i in f_idx]
    counts = np.array([len(b) for b in bodies], np.int64)
    few = np.flatnonzero(counts < 3)
    if len(few):
        raise fail(path, "a face needs at least three vertices", f"line {f_idx[few[0]] + 1}")
    try:
        flat = np.array([x for b in bodies for x in b], dtype=np.int64)
    except (ValueError, OverflowError):
        for k, b in enumerate(bodies):
            try:
                [np.int64(int(x)) for x in b]
            except (ValueError, OverflowError):
                raise fail(path, f"face index is not a whole number: {lines[f_idx[k]]!r}",
                           f"line {f_idx[k] + 1}") from None
        raise
    # Vertices defined before each face line, for negative (relative) indices.
    before = np.searchsorted(np.asarray(v_idx, np.int64), np.asarray(f_idx, np.int64))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    owner = np.repeat(np.arange(len(bodies)), counts)
    flat = np.where(flat < 0, before[owner] + flat, flat - 1)
    bad = np.flatnonzero((flat < 0) | (flat >= n_verts))
    if len(bad):
        k = int(owner[bad[0]])
        raise fail(path, f"face refers to vertex {int(flat[bad[0]]) + 1}, but the file has "
                   f"{n_verts} vertices", f"line {f_idx[k] + 1}")
    # Fan triangulation: polygon (a, b, c, d) -> (a, b, c), (a, c, d).
    n_tri = counts - 2
    tri_owner = np.repeat(np.arange(len(bodies)), n_tri)
    k_in = np.arange(int(n_tri.sum())) - np.repeat(np.cumsum(n_tri) - n_tri, n_tri)
    first = starts[tri_owner]
    faces = np.stack([flat[first], flat[first + k_in + 1], flat[first + k_in + 2]], axis=1)
    return faces.astype(np.int64).reshape(-1, 3)


def read(path: Path, options: ReadOptions) -> Recording:
    mesh = parse_obj(path, read_text(path))
    return Recording(source_frame="yup_rh", units_m=1.0, mesh=mesh,
                     details={"objects": mesh.parts})


IMPORTER = Importer(
    name="device-portal-obj",
    description="HoloLens Device Portal spatial-mapping OBJ (o Object.N surfaces, f a//a)",
    provides=frozenset({"mesh"}),
    suffixes=(".obj",),
    sniff=sniff,
    read=read,
)

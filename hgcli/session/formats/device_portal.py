"""HoloLens Device Portal spatial-mapping export (3D View, "Save"): a Wavefront OBJ.

Several ``o Object.N`` blocks, one per spatial surface, each with ``v x y z`` vertices,
``vn`` normals and faces written ``f a//a b//b c//c`` (1-based indices into all vertices
so far). Metres, HoloLens world frame (right-handed, +y up). The surfaces are merged into
one mesh; normals are dropped (the mesh's winding defines its faces).

The parser classifies lines with numpy and converts all vertex and all face lines in one
numpy call each; only files that need it (polygons, mixed face styles, or an error to
place) take a line-by-line path.
"""

from __future__ import annotations

import io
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
    read_bytes,
    too_many,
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


def _line_kinds(data: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Line starts and ends (byte offsets), the 0-based indices of the ``v`` and ``f``
    lines, and the count of ``o`` lines."""
    buf = np.frombuffer(data, np.uint8)
    newlines = np.flatnonzero(buf == 10)
    starts = np.concatenate([[0], newlines + 1])
    ends = np.concatenate([newlines, [len(buf)]])
    keep = starts < len(buf) - 1
    starts, ends = starts[keep], ends[keep]
    first, second = buf[starts], buf[starts + 1]
    blank = second == 32
    v_idx = np.flatnonzero((first == ord("v")) & blank)
    f_idx = np.flatnonzero((first == ord("f")) & blank)
    objects = int(np.count_nonzero((first == ord("o")) & blank))
    return starts, ends, v_idx, f_idx, objects


def _blocks(data: bytes, starts: np.ndarray, ends: np.ndarray, idx: np.ndarray) -> bytes:
    """The lines ``idx`` joined, copied as runs of consecutive lines (a few big slices)."""
    if len(idx) == 0:
        return b""
    cut = np.flatnonzero(np.diff(idx) != 1) + 1
    first = np.concatenate([[0], cut])
    last = np.concatenate([cut, [len(idx)]]) - 1
    return b"\n".join(data[starts[idx[a]]:ends[idx[b]]] for a, b in zip(first, last, strict=True))


def _fast(data: bytes, starts: np.ndarray, ends: np.ndarray, v_idx: np.ndarray,
          f_idx: np.ndarray) -> RawMesh | None:
    """The common case in bulk: ``v x y z`` lines and triangles written alike (``a``,
    ``a//a``, ``a/b/c``), single-spaced. None when the file needs the line-by-line path."""
    vtext = _blocks(data, starts, ends, v_idx)
    ftext = _blocks(data, starts, ends, f_idx)
    nv, nf = len(v_idx), len(f_idx)
    # Single spaces only: then the space count proves three values per line (no quads).
    if not nv or not nf or vtext.count(b" ") != 3 * nv or ftext.count(b" ") != 3 * nf:
        return None
    spec = ftext[2:].split(None, 1)[0]
    parts = len([x for x in spec.split(b"/") if x])
    try:
        verts = np.loadtxt(io.BytesIO(vtext), dtype=np.float64, ndmin=2, comments=None,
                           usecols=(1, 2, 3))
        faces = np.loadtxt(io.BytesIO(ftext.replace(b"/", b" ")), dtype=np.int64, ndmin=2,
                           comments=None, usecols=(1, 1 + parts, 1 + 2 * parts))
    except (ValueError, OverflowError, IndexError):
        return None
    if verts.shape != (nv, 3) or faces.shape != (nf, 3):
        return None
    before = np.searchsorted(v_idx, f_idx)
    faces = np.where(faces < 0, before[:, None] + faces, faces - 1)
    return RawMesh(vertices=verts, faces=faces, where=Locator("line", v_idx + 1))


def parse_obj(path: Path, data: bytes) -> RawMesh:
    """Vertices, faces (fan-triangulated) and the object count of an OBJ file's bytes."""
    starts, ends, v_lines, f_lines, objects = _line_kinds(data)
    mesh = _fast(data, starts, ends, v_lines, f_lines)
    if mesh is None:
        lines = _decode(path, data).splitlines()
        v_idx = [i for i, line in enumerate(lines) if line.startswith("v ")]
        f_idx = [i for i, line in enumerate(lines) if line.startswith("f ")]
        verts = _vertices(path, lines, v_idx)
        mesh = RawMesh(vertices=verts, faces=_faces(path, lines, v_idx, f_idx, len(verts)),
                       where=Locator("line", np.asarray(v_idx, np.int64) + 1))
    bad = np.flatnonzero((mesh.faces < 0).any(axis=1) | (mesh.faces >= len(mesh.vertices)).any(
        axis=1))
    if len(bad):
        k = int(bad[0])
        row = mesh.faces[k]
        v = int(row[(row < 0) | (row >= len(mesh.vertices))][0]) + 1
        raise fail(path, f"face refers to vertex {v}, but the file has {len(mesh.vertices)} "
                   "vertices", f"line {int(f_lines[k]) + 1}" if k < len(f_lines) else None)
    return RawMesh(vertices=mesh.vertices, faces=mesh.faces, parts=max(objects, 1),
                   where=mesh.where)


def _decode(path: Path, data: bytes) -> str:
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise fail(path, "is not UTF-8 text", f"byte {err.start}") from None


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
    data = read_bytes(path)
    faces = data.count(b"\nf ") + data.startswith(b"f ")  # a face line has 1+ triangles
    if faces > options.max_triangles:
        raise too_many(path, "faces", faces, options.max_triangles, "max_triangles")
    mesh = parse_obj(path, data)
    if len(mesh.faces) > options.max_triangles:
        raise too_many(path, "triangles", len(mesh.faces), options.max_triangles,
                       "max_triangles")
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

"""A small, fast reader and writer for binary little-endian PLY triangle meshes.

hgcli writes the spatial mesh as ``float x, y, z`` vertices and ``uchar``-counted ``int``
face lists, which any PLY reader opens. Reading other PLY variants is left to trimesh.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

_HEADER = (
    "ply\nformat binary_little_endian 1.0\ncomment written by hgcli\n"
    "element vertex {nv}\nproperty float x\nproperty float y\nproperty float z\n"
    "element face {nf}\nproperty list uchar int vertex_indices\nend_header\n"
)


def ply_bytes(vertices: NDArray[np.floating], faces: NDArray[np.integer]) -> bytes:
    """The PLY file for a triangle mesh, as bytes."""
    v = np.ascontiguousarray(vertices, dtype="<f4")
    f = np.empty(len(faces), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    f["n"] = 3
    f["idx"] = faces
    return _HEADER.format(nv=len(v), nf=len(f)).encode("ascii") + v.tobytes() + f.tobytes()


def read_hgcli_ply(path: Path) -> tuple[NDArray[np.float64], NDArray[np.int64]] | None:
    """Vertices and faces of a PLY in hgcli's own layout, or None for any other layout.

    Raises ValueError when the file has hgcli's header but its body is short.
    """
    with path.open("rb") as fh:
        head = fh.read(512)
    end = head.find(b"end_header\n")
    if end < 0:
        return None
    header = head[: end + len(b"end_header\n")].decode("ascii", errors="replace")
    lines = header.splitlines()
    try:
        nv = int(lines[3].split()[2])
        nf = int(lines[7].split()[2])
    except (IndexError, ValueError):
        return None
    if header != _HEADER.format(nv=nv, nf=nf):
        return None
    data = path.read_bytes()  # the body is read in place, not sliced off (a copy)
    body, need = len(data) - len(header), nv * 12 + nf * 13
    if body != need:
        raise ValueError(f"body is {body} bytes, the header promises {need}")
    verts = np.frombuffer(data, dtype="<f4", count=nv * 3,
                          offset=len(header)).reshape(nv, 3).astype(np.float64)
    f = np.frombuffer(data, dtype=[("n", "u1"), ("idx", "<i4", (3,))],
                      offset=len(header) + nv * 12, count=nf)
    if nf and not np.all(f["n"] == 3):
        raise ValueError("a face is not a triangle")
    return verts, f["idx"].astype(np.int64)

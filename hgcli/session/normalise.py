"""Normalisation and checks of what an importer read: metres, REP-103, finite and near.

Each function takes one track (or the mesh) in the file's convention and units and returns
it in the world frame, or raises IngestError naming the file, what is wrong and where (the
track's Locator: byte offset, line or frame).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64
from hgcli.errors import IngestError
from hgcli.frames import SourceFrame, convert_positions, convert_quaternions, is_mirror
from hgcli.session.formats.base import Locator, RawHands, RawHead, RawMesh
from hgcli.session.model import ORIENTATION_VALID, POSITION_VALID

# Frames normalised at a time (bounds the float64 working copies to a few tens of MB).
CHUNK_FRAMES = 4096


def check_points(path: Path, points: F64, valid: NDArray[np.bool_], where: Locator,
                  what: str, limit: float, first: int = 0) -> None:
    """Raise naming the first valid point that is not finite or beyond ``limit`` metres.

    points (N, ..., 3), valid (N, ...); the first axis is the sample ``where`` locates,
    counted from sample ``first``.
    """
    with np.errstate(invalid="ignore"):
        finite = np.all(np.isfinite(points), axis=-1)
        absurd = finite & (np.max(np.abs(np.where(finite[..., None], points, 0.0)), axis=-1)
                           > limit)
    bad_nan = valid & ~finite
    if bad_nan.any():
        i = first + int(np.argwhere(bad_nan)[0][0])
        raise IngestError(f"{path}: {what} is NaN or infinite at {where.where(i)}")
    bad_big = valid & absurd
    if bad_big.any():
        idx = tuple(np.argwhere(bad_big)[0])
        value = float(np.max(np.abs(points[idx])))
        raise IngestError(f"{path}: {what} is {value:.4g} m from the origin, beyond "
                          f"{limit:g} m, at {where.where(first + int(idx[0]))}",
                          hint="wrong units? pass --units mm or cm")


def unit_quaternions(path: Path, q: F64, valid: NDArray[np.bool_], where: Locator,
                      what: str, first: int = 0) -> F64:
    """Unit quaternions where valid (NaN elsewhere); raise on a zero or non-finite one."""
    with np.errstate(invalid="ignore"):
        norm = np.linalg.norm(q, axis=-1)
    bad = valid & ~(np.isfinite(norm) & (norm > 0.5) & (norm < 2.0))
    if bad.any():
        i = first + int(np.argwhere(bad)[0][0])
        raise IngestError(f"{path}: {what} is NaN or not a unit quaternion at "
                          f"{where.where(i)}")
    with np.errstate(invalid="ignore", divide="ignore"):
        out: F64 = q / norm[..., None]
    out[~valid] = np.nan
    return out


def normalise_mesh(path: Path, mesh: RawMesh, frame: SourceFrame, units_m: float,
                    limit: float) -> RawMesh:
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise IngestError(f"{path}: the mesh is empty (no triangles)")
    faces = np.asarray(mesh.faces, np.int64)
    outside = (faces < 0).any(axis=1) | (faces >= len(mesh.vertices)).any(axis=1)
    if outside.any():
        raise IngestError(f"{path}: a face refers to a vertex that does not exist "
                          f"(face {int(np.argmax(outside))})")
    verts = convert_positions(mesh.vertices, frame, units_m)
    check_points(path, verts, np.ones(len(verts), bool), mesh.where, "a mesh vertex", limit)
    if is_mirror(frame):
        # A mirror flips handedness: reverse the winding so the faces keep facing outwards.
        faces = faces[:, ::-1].copy()
    tri = verts[faces]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    extent = verts.max(axis=0) - verts.min(axis=0)
    if not np.any(area2 > 1e-12) or np.count_nonzero(extent > 1e-6) < 2:
        raise IngestError(f"{path}: the mesh is degenerate (all {len(faces)} triangle(s) of "
                          "zero area or on a line)")
    return RawMesh(vertices=verts, faces=faces, parts=mesh.parts, where=mesh.where)


def normalise_hands(path: Path, hands: RawHands, frame: SourceFrame, units_m: float,
                     limit: float) -> RawHands:
    """Hands in world metres, checked; in chunks of frames, so that the float64 working
    copies stay small for long recordings."""
    n = len(hands.t_ns)
    position = np.empty(hands.position.shape, np.float32)
    orientation = np.empty(hands.orientation.shape, np.float32)
    radius = np.empty(hands.radius.shape, np.float32)
    for first in range(0, n, CHUNK_FRAMES):
        sl = slice(first, first + CHUNK_FRAMES)
        flags = hands.flags[sl]
        pos_valid = (flags & POSITION_VALID) != 0
        rot_valid = (flags & ORIENTATION_VALID) != 0
        p = convert_positions(hands.position[sl], frame, units_m)
        check_points(path, p, pos_valid, hands.where, "a hand joint position", limit, first)
        q = convert_quaternions(hands.orientation[sl], frame)
        q = unit_quaternions(path, q, rot_valid, hands.where, "a hand joint orientation",
                              first)
        p[~pos_valid] = np.nan
        r = np.where(pos_valid, hands.radius[sl] * units_m, 0.0)
        bad_r = pos_valid & ~(np.isfinite(r) & (r >= 0) & (r < 1.0))
        if bad_r.any():
            i = first + int(np.argwhere(bad_r)[0][0])
            raise IngestError(f"{path}: a hand joint radius is negative, above 1 m or not a "
                              f"number at {hands.where.where(i)}")
        position[sl], orientation[sl], radius[sl] = p, q, r
    return RawHands(t_ns=hands.t_ns, position=position, orientation=orientation,
                    radius=radius, flags=hands.flags.astype(np.uint8), where=hands.where)


def normalise_head(path: Path, head: RawHead, frame: SourceFrame, units_m: float,
                    limit: float) -> RawHead:
    valid = np.ones(len(head.t_ns), bool)
    position = convert_positions(head.position, frame, units_m)
    check_points(path, position, valid, head.where, "the head position", limit)
    q = unit_quaternions(path, convert_quaternions(head.orientation, frame), valid,
                          head.where, "the head orientation")
    return RawHead(t_ns=head.t_ns, position=position, orientation=q, where=head.where)

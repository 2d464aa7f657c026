"""Which points lie inside a closed triangle mesh: ray parity, in numpy.

The model cloud drops the points buried inside another link (sampling.py). open3d's
``RaycastingScene.compute_occupancy`` answered that by counting where a ray from the
point in the direction (1, 1, 1) crosses the mesh: odd means inside. This is the same
test without open3d (whose import alone costs a ``hgcli register`` process about 0.6 s):

- every triangle is projected along the ray direction onto a plane; a point's ray meets a
  triangle when the point's projection lies in the triangle's (2-D edge tests) and the
  crossing lies ahead of the point (its depth along the ray, interpolated);
- candidate (point, triangle) pairs come from a grid on that plane: each triangle is
  listed in the cells its projected box covers, each point looks only at its own cell.

A ray through an edge or a vertex exactly is a measure-zero event for sampled points (the
same caveat as open3d's single ray). tests/registration/test_open3d_free.py checks the
answers against open3d's.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hgcli.frames import F64

# a crossing this close behind the point still counts (the inputs are float32 positions)
_ON_FACE_M = 1e-7
# the ray's direction and two unit vectors across it
_RAY = np.array([1.0, 1.0, 1.0]) / np.sqrt(3.0)
_ACROSS = np.array([[1.0, -1.0, 0.0], [1.0, 1.0, -2.0]]) / np.array([[np.sqrt(2.0)],
                                                                       [np.sqrt(6.0)]])


def crossings(vertices: F64, faces: NDArray[np.integer], points: F64) -> NDArray[np.int64]:
    """How many triangles of the mesh the ray from each point (N, 3) along (1, 1, 1)
    crosses (N,). ``vertices`` (V, 3), ``faces`` (F, 3) vertex indices."""
    out = np.zeros(len(points), dtype=np.int64)
    if len(points) == 0 or len(faces) == 0:
        return out
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]  # (F, 3, 3)
    flat = tri @ _ACROSS.T  # (F, 3, 2): the triangles seen along the ray
    depth = tri @ _RAY  # (F, 3)
    # per triangle, each edge's test as an affine function a x + b y + c of the projected
    # point, and the crossing's depth along the ray likewise (barycentric weights are the
    # edge tests over their sum): one gathered row per candidate pair
    u, v = flat, np.roll(flat, -1, axis=1)  # edges 0-1, 1-2, 2-0
    ea = -(v[..., 1] - u[..., 1])
    eb = v[..., 0] - u[..., 0]
    ec = (v[..., 1] - u[..., 1]) * u[..., 0] - (v[..., 0] - u[..., 0]) * u[..., 1]
    # edge i-(i+1) weighs the vertex opposite it, (i + 2) mod 3
    opposite = np.roll(depth, -2, axis=1)
    area = ec.sum(axis=1)  # the edge tests' sum is constant over the plane: twice the area
    good = area != 0
    coef = np.concatenate([ea, eb, ec, np.stack([
        (ea * opposite).sum(axis=1), (eb * opposite).sum(axis=1),
        (ec * opposite).sum(axis=1)], axis=1) / np.where(good, area, 1.0)[:, None]], axis=1)
    keep = np.flatnonzero(good)
    if len(keep) == 0:
        return out
    coef, flat = coef[keep], flat[keep]
    p2 = points @ _ACROSS.T
    pd = points @ _RAY
    lo, hi = flat.min(axis=1), flat.max(axis=1)
    # cells about a typical triangle's projected size (measured best: half or twice as big
    # cost more in pairs to test or in cell entries)
    size = max(float(np.median(np.max(hi - lo, axis=1))), 1e-6)
    origin = np.minimum(lo.min(axis=0), p2.min(axis=0))
    c_lo = np.floor((lo - origin) / size).astype(np.int64)
    c_hi = np.floor((hi - origin) / size).astype(np.int64)
    width = int(max(c_hi[:, 1].max(), np.floor((p2[:, 1] - origin[1]) / size).max())) + 1
    # every (cell, triangle) a triangle's box covers
    nx = c_hi[:, 0] - c_lo[:, 0] + 1
    ny = c_hi[:, 1] - c_lo[:, 1] + 1
    per = nx * ny
    tri_of = np.repeat(np.arange(len(flat)), per)
    k = np.arange(int(per.sum())) - np.repeat(np.cumsum(per) - per, per)
    cx = c_lo[tri_of, 0] + k // ny[tri_of]
    cy = c_lo[tri_of, 1] + k % ny[tri_of]
    cell_key = cx * width + cy
    order = np.argsort(cell_key, kind="stable")
    cell_key, tri_of = cell_key[order], tri_of[order]
    pc = np.floor((p2 - origin) / size).astype(np.int64)
    p_key = pc[:, 0] * width + pc[:, 1]
    start = np.searchsorted(cell_key, p_key, side="left")
    stop = np.searchsorted(cell_key, p_key, side="right")
    n_pairs = stop - start
    total = int(n_pairs.sum())
    if total == 0:
        return out
    point_of = np.repeat(np.arange(len(points)), n_pairs)
    j = np.arange(total) - np.repeat(np.cumsum(n_pairs) - n_pairs, n_pairs)
    c = coef[tri_of[np.repeat(start, n_pairs) + j]]  # (pairs, 12)
    qx, qy = p2[point_of, 0], p2[point_of, 1]
    w = c[:, 0:3] * qx[:, None] + c[:, 3:6] * qy[:, None] + c[:, 6:9]
    inside = np.all(w >= 0, axis=1) | np.all(w <= 0, axis=1)
    hit_depth = c[:, 9] * qx + c[:, 10] * qy + c[:, 11]
    # at or ahead of the point, as embree counts from tnear = 0: a point lying on a face
    # (probes of one link land on another's where two links share a flange plane) counts
    # that face; _ON_FACE_M absorbs the rounding of the two depths (float32 inputs)
    hit = inside & (hit_depth >= pd[point_of] - _ON_FACE_M)
    return np.bincount(point_of[hit], minlength=len(points)).astype(np.int64)


def inside_mesh(vertices: F64, faces: NDArray[np.integer], points: F64) -> NDArray[np.bool_]:
    """True where a point (N, 3) lies inside the closed mesh (odd ray crossings)."""
    lo = np.asarray(vertices).min(axis=0)
    hi = np.asarray(vertices).max(axis=0)
    box = np.all((points >= lo) & (points <= hi), axis=1)  # outside the box: outside
    out = np.zeros(len(points), dtype=bool)
    sel = np.flatnonzero(box)
    out[sel] = crossings(vertices, faces, points[sel]) % 2 == 1
    return out

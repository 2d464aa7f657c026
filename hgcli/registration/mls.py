"""Moving Least Squares resampling (open3d has none): project points onto local surface fits.

The paper smoothed the headset cloud with PCL's MLS before ICP. Doing one fit per point
needs a k-nearest query per point, which alone takes longer than the whole budget (0.5 s on
250,000 points) on this machine, so the fits here are per neighbourhood cell:

- The cloud is binned into cubic cells of ``2/3 radius``; per cell the point count, sum and
  sum of outer products are accumulated with ``bincount`` and summed over the 3 x 3 x 3
  neighbouring cells (a box of +-1 radius). The smallest eigenvector of that covariance is
  the local plane's normal (``order="plane"``): every point is projected onto its cell's
  plane. All of it is vectorised; no Python loop runs per point.
- ``order="quadric"`` then fits, per cell, a height field w = a + b u + c v + d u² + e uv +
  f v² in the plane's frame to the cell's ``k`` nearest points (Gaussian weights of width
  ``radius``, one batched KD-tree query per cell centroid, one batched 6 x 6 solve), and
  projects each point onto its cell's quadric.

Cells with fewer than ``min_neighbors`` points in their neighbourhood leave their points
as they are.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hgcli.frames import F64
from hgcli.registration.config import MlsOrder
from hgcli.registration.sampling import Cloud

_BITS = 21
_OFFSET = 1 << (_BITS - 1)
_CLOSE_EIGENVALUES = 1e-6


def _keys(cells: NDArray[np.int64]) -> NDArray[np.int64]:
    """One int64 per integer cell (N, 3) (each coordinate within +-2^20 cells)."""
    c = cells + _OFFSET
    out: NDArray[np.int64] = (c[:, 0] << (2 * _BITS)) | (c[:, 1] << _BITS) | c[:, 2]
    return out


def _neighbourhood_moments(points: F64, cell: float) -> tuple[NDArray[np.intp], F64, F64, F64]:
    """Per point its cell index, and per cell the count (C,), mean (C, 3), covariance (C, 3, 3)
    over the 27 cells around it."""
    ijk = np.floor(points / cell).astype(np.int64)
    keys = _keys(ijk)
    uniq, inverse = np.unique(keys, return_inverse=True)
    n_cells = len(uniq)
    pairs = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
    # count, sums (3) and products (6) per cell, one row each: one gather per neighbour hit
    own = np.empty((n_cells, 10))
    own[:, 0] = np.bincount(inverse, minlength=n_cells)
    for i in range(3):
        own[:, 1 + i] = np.bincount(inverse, points[:, i], n_cells)
    for k, (a, b) in enumerate(pairs):
        own[:, 4 + k] = np.bincount(inverse, points[:, a] * points[:, b], n_cells)
    total = np.zeros((n_cells, 10))
    padded = np.append(uniq, np.iinfo(np.int64).max)  # padded[pos] is safe past the end
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            # a neighbour's key is the cell's plus its offsets in their bit fields (no carry:
            # every coordinate is within +-2^20); z is the lowest field, so the cells
            # (x, y, z - 1 .. z + 1) sit side by side in the sorted keys and one search per
            # (dx, dy) column finds all three
            nk = uniq + ((dx << (2 * _BITS)) + (dy << _BITS))
            pos = np.searchsorted(uniq, nk)
            for dz, near in ((-1, pos - 1), (0, pos), (1, pos + (padded[pos] == nk))):
                at = np.clip(near, 0, n_cells)
                hit = np.flatnonzero(padded[at] == nk + dz)
                total[hit] += own[at[hit]]
    n_count = total[:, 0]
    mean = total[:, 1:4] / n_count[:, None]
    cov = np.empty((n_cells, 3, 3))
    for k, (a, b) in enumerate(pairs):
        cov[:, a, b] = total[:, 4 + k] / n_count - mean[:, a] * mean[:, b]
        cov[:, b, a] = cov[:, a, b]
    return inverse, n_count, mean, cov


def plane_normals(cov: F64) -> F64:
    """The unit eigenvector of each symmetric 3 x 3 matrix's smallest eigenvalue, (C, 3, 3)
    -> (C, 3): the local plane's normal of a neighbourhood's covariance.

    In closed form, as PCL's ``eigen33`` does it: the smallest root of the characteristic
    polynomial by the trigonometric formula, then the longest cross product of two rows of
    A - lambda I. Batched LAPACK (``numpy.linalg.eigh``) costs about as much as the rest of
    the resampling on a big scan. Where the two smallest eigenvalues are too close for the
    cross product to be exact (a neighbourhood along a line, or a single point), the
    matrix goes to LAPACK instead.
    """
    scale = np.abs(cov).max(axis=(1, 2))
    scale[scale == 0.0] = 1.0
    a = cov / scale[:, None, None]  # entries within +-1: the products below keep precision
    m = np.trace(a, axis1=1, axis2=2) / 3.0
    k = a - m[:, None, None] * np.eye(3)
    p = np.einsum("cij,cij->c", k, k) / 6.0
    q = np.linalg.det(k) / 2.0
    root_p = np.sqrt(p)
    cos3 = np.clip(q / np.where(p > 0.0, root_p**3, 1.0), -1.0, 1.0)
    smallest = m + 2.0 * root_p * np.cos(np.arccos(cos3) / 3.0 + 2.0 * np.pi / 3.0)
    b = a - smallest[:, None, None] * np.eye(3)
    crosses = np.stack([np.cross(b[:, 0], b[:, 1]), np.cross(b[:, 0], b[:, 2]),
                        np.cross(b[:, 1], b[:, 2])], axis=1)  # (C, 3, 3)
    length = np.linalg.norm(crosses, axis=2)
    best = np.argmax(length, axis=1)
    rows = np.arange(len(cov))
    longest = length[rows, best]
    out: F64 = crosses[rows, best] / np.where(longest > 0.0, longest, 1.0)[:, None]
    # |the longest cross product| is about the product of the two gaps between the smallest
    # eigenvalue and the others (of the scaled matrix): too small, and LAPACK decides
    close = np.flatnonzero(longest < _CLOSE_EIGENVALUES)
    if len(close):
        out[close] = np.linalg.eigh(cov[close])[1][:, :, 0]
    return out


def mls_resample(cloud: Cloud, radius: float, *, order: MlsOrder = "plane",
                 min_neighbors: int = 6, quadric_neighbors: int = 64) -> Cloud:
    """The cloud's points moved onto local plane (or quadric) fits within ``radius`` (m).

    Returns a cloud of the same size with the fits' unit normals (oriented like the input
    normals where there were some); link indices are kept.
    """
    if len(cloud) < min_neighbors:
        return cloud
    origin = cloud.points.mean(axis=0)
    pts = cloud.points - origin  # centred: the moment sums keep their precision
    inverse, count, mean, cov = _neighbourhood_moments(pts, 2.0 * radius / 3.0)
    if order == "plane":
        normal = plane_normals(cov)
    else:
        _, vecs = np.linalg.eigh(cov)
        normal = vecs[:, :, 0]
        e1, e2 = vecs[:, :, 2], vecs[:, :, 1]
    good = count >= min_neighbors
    out = pts.copy()
    n_p = normal[inverse]
    c_p = mean[inverse]
    ok = good[inverse]
    if order == "plane":
        height = np.einsum("ij,ij->i", pts - c_p, n_p)
        out[ok] = pts[ok] - height[ok, None] * n_p[ok]
    else:
        from scipy.spatial import cKDTree

        cells = np.flatnonzero(good)
        k = min(quadric_neighbors, len(pts))
        dist, idx = cKDTree(pts).query(mean[cells], k=k, workers=2)
        nb = pts[idx] - mean[cells][:, None, :]  # (C, k, 3)
        u = np.einsum("ckj,cj->ck", nb, e1[cells])
        v = np.einsum("ckj,cj->ck", nb, e2[cells])
        w = np.einsum("ckj,cj->ck", nb, normal[cells])
        weight = np.exp(-(dist / radius) ** 2)
        basis = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=-1)  # (C, k, 6)
        lhs = np.einsum("cki,ck,ckj->cij", basis, weight, basis)
        rhs = np.einsum("cki,ck,ck->ci", basis, weight, w)
        lhs += np.eye(6) * 1e-9 * np.trace(lhs, axis1=1, axis2=2)[:, None, None]
        coef = np.zeros((len(mean), 6))
        coef[cells] = np.linalg.solve(lhs, rhs[..., None])[..., 0]
        sel = np.flatnonzero(ok)
        cell_of = inverse[sel]
        d = pts[sel] - mean[cell_of]
        pu = np.einsum("ij,ij->i", d, e1[cell_of])
        pv = np.einsum("ij,ij->i", d, e2[cell_of])
        a = coef[cell_of]
        fw = a[:, 0] + a[:, 1] * pu + a[:, 2] * pv + a[:, 3] * pu**2 + a[:, 4] * pu * pv \
            + a[:, 5] * pv**2
        out[sel] = mean[cell_of] + pu[:, None] * e1[cell_of] + pv[:, None] * e2[cell_of] \
            + fw[:, None] * normal[cell_of]
    normals = n_p.copy()
    if cloud.normals is not None:
        flip = np.einsum("ij,ij->i", normals, cloud.normals) < 0
        normals[flip] *= -1.0
    return Cloud(out + origin, normals, cloud.link)

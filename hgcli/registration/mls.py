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
    count = np.bincount(inverse, minlength=n_cells).astype(np.float64)
    sums = np.stack([np.bincount(inverse, points[:, i], n_cells) for i in range(3)], axis=1)
    pairs = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
    prods = np.stack([np.bincount(inverse, points[:, a] * points[:, b], n_cells)
                      for a, b in pairs], axis=1)
    # the integer cell of each unique key, to find its neighbours' keys
    first = np.zeros(n_cells, dtype=np.intp)
    first[inverse] = np.arange(len(points))
    cell_ijk = ijk[first]
    n_count = np.zeros(n_cells)
    n_sums = np.zeros((n_cells, 3))
    n_prods = np.zeros((n_cells, 6))
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                nk = _keys(cell_ijk + np.array([dx, dy, dz]))
                pos = np.minimum(np.searchsorted(uniq, nk), n_cells - 1)
                hit = uniq[pos] == nk
                src = pos[hit]
                n_count[hit] += count[src]
                n_sums[hit] += sums[src]
                n_prods[hit] += prods[src]
    mean = n_sums / n_count[:, None]
    cov = np.empty((n_cells, 3, 3))
    for k, (a, b) in enumerate(pairs):
        cov[:, a, b] = n_prods[:, k] / n_count - mean[:, a] * mean[:, b]
        cov[:, b, a] = cov[:, a, b]
    return inverse, n_count, mean, cov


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

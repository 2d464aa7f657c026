"""Nearest-neighbour queries for registration, on small_gicp's KD-tree (nanoflann).

Registration asks one question of a tree: each query point's nearest cloud point, within
a bound or not. scipy's ``cKDTree`` answers it, but importing ``scipy.spatial`` costs a
``hgcli register`` process 0.3-0.5 s (it parses every docstring of scipy.sparse and
scipy.special on the way), and small_gicp, which the coarse ICP level loads anyway, has
an exact KD-tree too. :class:`NearestTree` answers with ``cKDTree.query``'s conventions, so
code written against either reads the same: distances (not squared), ``inf`` and index
``n`` where nothing lies within the bound. tests/registration/test_neighbours.py checks
the answers against scipy's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hgcli.frames import F64


class NearestTree:
    """An exact nearest-neighbour index over ``points`` (N, 3)."""

    def __init__(self, points: ArrayLike) -> None:
        import small_gicp

        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self._cloud: Any = small_gicp.PointCloud(self.points)
        self._tree: Any = small_gicp.KdTree(self._cloud, num_threads=1)
        self._cells: dict[float, NDArray[np.int64]] = {}

    @property
    def n(self) -> int:
        return int(self.points.shape[0])

    def query(self, x: ArrayLike, k: int = 1, *, distance_upper_bound: float = np.inf,
              workers: int = 1) -> tuple[F64, NDArray[np.intp]]:
        """Distance (M,) and index (M,) of each query point's nearest point (``k`` = 1 only);
        past ``distance_upper_bound`` the distance is ``inf`` and the index ``n``.
        ``workers`` is taken for ``cKDTree.query``'s signature; the search uses one."""
        if k != 1:
            raise ValueError("NearestTree answers the nearest neighbour only (k=1)")
        q = np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 3)
        if len(q) == 0 or self.n == 0:
            return np.full(len(q), np.inf), np.full(len(q), self.n, dtype=np.intp)
        bounded = bool(np.isfinite(distance_upper_bound))
        dist = np.full(len(q), np.inf)
        index = np.full(len(q), self.n, dtype=np.intp)
        ask = np.arange(len(q))
        if bounded and len(q) > 4 * self.n:
            # many queries against a small cloud (the scene against the model): the search
            # is unbounded, so first drop the queries no cloud point can be within reach of
            ask = np.flatnonzero(self._reachable(q, float(distance_upper_bound)))
        if len(ask):
            # one thread: two were slower at registration's sizes (a few ms a query batch)
            idx, d2 = self._tree.batch_nearest_neighbor_search(
                q[ask] if len(ask) < len(q) else q, num_threads=1)
            dist[ask] = np.sqrt(np.asarray(d2, dtype=np.float64))
            index[ask] = np.asarray(idx, dtype=np.intp)
        if bounded:
            far = dist >= distance_upper_bound
            dist[far] = np.inf
            index[far] = self.n
        return dist, index

    def _reachable(self, q: F64, bound: float) -> NDArray[np.bool_]:
        """False for queries with no cloud point within ``bound`` for certain: none in the
        3 x 3 x 3 cells of side ``bound`` around them (a superset test, never a miss)."""
        cells = self._cells.get(bound)
        if cells is None:
            ijk = np.floor(self.points / bound).astype(np.int64)
            shifts = np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1]), -1).reshape(-1, 3)
            cells = np.unique(_keys((ijk[:, None, :] + shifts[None]).reshape(-1, 3)))
            self._cells[bound] = cells
        keys = _keys(np.floor(q / bound).astype(np.int64))
        pos = np.minimum(np.searchsorted(cells, keys), len(cells) - 1)
        hit: NDArray[np.bool_] = cells[pos] == keys
        return hit


def _keys(ijk: NDArray[np.int64]) -> NDArray[np.int64]:
    """One int64 per integer cell (N, 3), each coordinate within +-2^20 cells."""
    c = ijk + (1 << 20)
    out: NDArray[np.int64] = (c[:, 0] << 42) | (c[:, 1] << 21) | c[:, 2]
    return out

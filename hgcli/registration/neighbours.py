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

    @property
    def n(self) -> int:
        return int(self.points.shape[0])

    def query(self, x: ArrayLike, k: int = 1, *, distance_upper_bound: float = np.inf,
              workers: int = 1) -> tuple[F64, NDArray[np.intp]]:
        """Distance (M,) and index (M,) of each query point's nearest point (``k`` = 1 only);
        past ``distance_upper_bound`` the distance is ``inf`` and the index ``n``."""
        if k != 1:
            raise ValueError("NearestTree answers the nearest neighbour only (k=1)")
        q = np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 3)
        if len(q) == 0 or self.n == 0:
            return np.full(len(q), np.inf), np.full(len(q), self.n, dtype=np.intp)
        idx, d2 = self._tree.batch_nearest_neighbor_search(q, num_threads=max(1, workers))
        dist = np.sqrt(np.asarray(d2, dtype=np.float64))
        index = np.asarray(idx, dtype=np.intp)
        if np.isfinite(distance_upper_bound):
            far = dist >= distance_upper_bound
            dist[far] = np.inf
            index[far] = self.n
        return dist, index
